"""``gapsim/Tracking-v0``: one closed-loop tracking episode at a time, as a gymnasium Env."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from gapsim._config import OBSERVATION_BOUND, make_raw_env


class TrackingEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """One episode at a time of the tracking environment (``docs/rl-env.md``): a frozen
    planner plans, the policy drives the vehicle model through (acceleration, steering
    rate) normalised to [-1, 1].

    Args:
        suite: a :class:`gapsim.Suite`, a suite file or a suite name
            (:func:`gapsim.resolve_suite`).
        planner: ``log-replay``, ``idm`` or ``pdm-closed``.
        vehicle_model: ``kinematic`` or ``dynamic``.
        reactive_agents: IDM agents instead of log replay.
        config: further ``EnvConfig`` fields (observation, reward, termination, ...).
        render_mode: ``None``, ``"rgb_array"`` (top-down view, ``render_size``
            ``(height, width)`` x 3 uint8) or ``"rerun"``: every reset and step is logged
            to a Rerun recording (``rerun_recording``, default: a new one spawning the
            viewer), so that episodes can be watched during training: the top-down view
            (JPEG) as ``env/view``, and the scalars ``env/reward``, ``env/speed``,
            ``env/action/accel`` and ``env/action/steering_rate``, on the timelines
            ``env_step`` (steps since the env was made) and ``episode`` (its index); needs
            the ``[viewer]`` extra.
        rerun_recording: the ``rerun.RecordingStream`` of ``render_mode="rerun"``.
        suite_seed: seed of a suite given by name.

    Observations are float32 rows of ``observation_space.shape`` (76 values by default),
    rewards floats. ``info`` holds ``scenario`` (the scenario's name) after ``reset``, and
    at the end of an episode ``episode`` (its statistics: return, length, reason, reward
    terms, ...). Calling ``step`` after the end of an episode without ``reset`` starts the
    next episode (the Rust env's next-step autoreset).
    """

    metadata = {"render_modes": ["rgb_array", "rerun"], "render_fps": 10}

    def __init__(
        self,
        suite: Any = "synth-test14-random",
        planner: str = "log-replay",
        vehicle_model: str | None = "kinematic",
        reactive_agents: bool | None = None,
        config: dict[str, Any] | None = None,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (400, 400),
        pixels_per_meter: float = 6.0,
        suite_seed: int = 0,
        rerun_recording: Any = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'rerun', got {render_mode!r}")
        self.render_mode = render_mode
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self.pixels_per_meter = float(pixels_per_meter)
        self._raw = make_raw_env(
            1, suite, planner, vehicle_model, reactive_agents, config, suite_seed
        )
        self._rerun = None
        if render_mode != "rerun" and rerun_recording is not None:
            raise ValueError("rerun_recording needs render_mode='rerun'")
        if render_mode == "rerun":
            from gapsim.recording import EnvLogger

            self._rerun = EnvLogger(
                self._raw, {0: "env"}, rerun_recording, self.render_size, self.pixels_per_meter
            )
        d = self._raw.observation_size
        self.observation_space = spaces.Box(-OBSERVATION_BOUND, OBSERVATION_BOUND, shape=(d,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._action = np.zeros((1, 2), dtype=np.float32)
        self._buffers: dict[str, np.ndarray] | None = None
        self._seeded = False

    @property
    def raw(self) -> Any:
        """The underlying :class:`gapsim.RawVecEnv` (one env)."""
        if self._raw is None:
            raise RuntimeError("the environment is closed")
        return self._raw

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts a new episode; the same seed gives the same episode. Without a seed the
        first reset draws one from gymnasium's ``np_random``, later ones go on with the
        env's generator. No options are defined (``None`` or ``{}``)."""
        super().reset(seed=seed)
        if options:
            raise ValueError(f"TrackingEnv.reset: unknown options {sorted(options)}")
        if seed is None and not self._seeded:
            seed = int(self.np_random.integers(0, 2**63 - 1))
        if seed is not None:
            if seed < 0:
                raise ValueError(f"seed must be non-negative, got {seed}")
            self._seeded = True
        raw = self.raw
        raw.reset(seed=seed)
        if self._buffers is None:
            self._buffers = raw.buffers()
        if self._rerun is not None:
            self._rerun.reset()
        return self._buffers["obs"][0].copy(), {"scenario": raw.scenario_name(0)}

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Applies ``action`` (shape ``(2,)``, clipped to [-1, 1]; ``ValueError`` if it is
        not finite or of another shape)."""
        raw = self.raw
        if self._buffers is None:
            raise RuntimeError("TrackingEnv.step called before reset")
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (2,):
            raise ValueError(f"action: expected shape (2,), got {a.shape}")
        self._action[0] = a
        finished = raw.step(self._action)
        b = self._buffers
        info: dict[str, Any] = {}
        if finished:
            info["episode"] = finished[0]
        if self._rerun is not None:
            self._rerun.step(b["reward"], self._action, b["terminated"] | b["truncated"])
        return (
            b["obs"][0].copy(),
            float(b["reward"][0]),
            bool(b["terminated"][0]),
            bool(b["truncated"][0]),
            info,
        )

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``: the top-down view of the current state
        (``render_size`` x 3 uint8: the simulated ego in red, the logged expert as a grey
        outline, the plan in blue, the agents); ``None`` otherwise (with ``"rerun"`` every
        step is logged as it happens)."""
        if self.render_mode != "rgb_array":
            return None
        if self._buffers is None:
            raise RuntimeError("TrackingEnv.render called before reset")
        h, w = self.render_size
        return self.raw.render(0, width=w, height=h, pixels_per_meter=self.pixels_per_meter)

    def close(self) -> None:
        """Releases the Rust environment."""
        self._raw = None
        self._buffers = None
