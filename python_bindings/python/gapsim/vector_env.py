"""``TrackingVectorEnv``: the Rust ``VecEnv`` behind gymnasium's ``VectorEnv`` API."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from gapsim._config import OBSERVATION_BOUND, make_raw_env


class TrackingVectorEnv(VectorEnv):
    """``num_envs`` tracking episodes stepped together by the Rust ``VecEnv`` (in parallel
    on rayon's threads, without the Python lock), not a loop over single envs.

    Arguments as :class:`gapsim.TrackingEnv`, plus:

    Args:
        num_envs: number of envs.
        copy: return copies of the observation, reward and flag arrays (the default, as
            gymnasium's ``SyncVectorEnv``); with ``copy=False`` they are read-only numpy
            views of the Rust buffers, no copy at all, overwritten by the next ``step``.
        episode_statistics: add ``infos["episode"]`` / ``infos["_episode"]`` as
            gymnasium's ``RecordEpisodeStatistics`` does (do not wrap it in that wrapper
            as well).
        render_mode: ``None``, ``"rgb_array"`` or ``"rerun"``: every reset and step of
            the envs ``rerun_envs`` (default: all) is logged to the Rerun recording
            ``rerun_recording`` (default: a new one spawning the viewer), env ``i`` under
            ``env/i`` (``env/i/view``, ``env/i/reward``, ``env/i/speed``,
            ``env/i/action/accel``, ``env/i/action/steering_rate``) on the timelines
            ``env_step`` and ``episode`` (env ``i``'s episode index), as
            :class:`gapsim.TrackingEnv` logs its one env. Rendering costs about as much
            as a step: log a few envs of a large batch.
        rerun_envs: the env indices that ``render_mode="rerun"`` logs.

    Autoreset is ``AutoresetMode.NEXT_STEP`` (``metadata["autoreset_mode"]``; the Rust
    env's default): the step after an episode ended ignores that env's action and returns
    the first observation of a new episode with reward 0. ``reset(seed=s)`` seeds env ``i``
    from ``(s, i)``; ``reset(options={"reset_mask": mask})`` resets only the envs of the
    boolean mask. ``infos["episode"]`` has ``r``, ``l``, ``t`` (float64, int64, float64
    arrays, 0 where no episode ended) and the gapsim extras ``reason`` (str), ``cls``
    (float, NaN unless ``config["episode_metrics"]``) and ``scenario`` (suite index, -1),
    with the ``_episode`` mask.
    """

    metadata = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": ["rgb_array", "rerun"],
        "render_fps": 10,
    }

    def __init__(
        self,
        num_envs: int = 1,
        suite: Any = "synth-test14-random",
        planner: str = "log-replay",
        vehicle_model: str | None = "kinematic",
        reactive_agents: bool | None = None,
        config: dict[str, Any] | None = None,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (400, 400),
        pixels_per_meter: float = 6.0,
        suite_seed: int = 0,
        copy: bool = True,
        episode_statistics: bool = True,
        rerun_recording: Any = None,
        rerun_envs: Sequence[int] | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in type(self).metadata["render_modes"]:
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'rerun', got {render_mode!r}")
        self._raw = make_raw_env(
            num_envs, suite, planner, vehicle_model, reactive_agents, config, suite_seed
        )
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self.pixels_per_meter = float(pixels_per_meter)
        self.copy = bool(copy)
        self.episode_statistics = bool(episode_statistics)
        self.metadata = dict(type(self).metadata)
        self.metadata["autoreset_mode"] = AutoresetMode(self._raw.autoreset_mode)
        d = self._raw.observation_size
        self.single_observation_space = spaces.Box(
            -OBSERVATION_BOUND, OBSERVATION_BOUND, shape=(d,), dtype=np.float32
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._buffers: dict[str, np.ndarray] | None = None
        self._start_times = np.zeros(num_envs)
        self._prev_dones = np.zeros(num_envs, dtype=bool)
        self._rerun = None
        if render_mode == "rerun":
            from gapsim.recording import EnvLogger

            envs = range(num_envs) if rerun_envs is None else list(rerun_envs)
            for i in envs:
                if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < num_envs:
                    raise ValueError(f"rerun_envs: {i!r} is not an env index in [0, {num_envs})")
            self._rerun = EnvLogger(
                self._raw,
                {int(i): f"env/{int(i)}" for i in envs},
                rerun_recording,
                self.render_size,
                self.pixels_per_meter,
            )
        elif rerun_envs is not None or rerun_recording is not None:
            raise ValueError("rerun_envs and rerun_recording need render_mode='rerun'")

    @property
    def raw(self) -> Any:
        """The underlying :class:`gapsim.RawVecEnv`."""
        if self._raw is None:
            raise RuntimeError("the environment is closed")
        return self._raw

    def _out(self, name: str) -> np.ndarray:
        a = self._buffers[name]  # type: ignore[index]
        return a.copy() if self.copy else a

    def reset(
        self,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets every env (or those of ``options["reset_mask"]``); with ``seed`` (one
        int) env ``i``'s generator restarts from ``(seed, i)``."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise ValueError(
                f"seed must be one int (env i is seeded from (seed, i)), got {seed!r}"
            )
        if seed is not None and seed < 0:
            raise ValueError(f"seed must be non-negative, got {seed}")
        super().reset(seed=None if seed is None else int(seed))
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"TrackingVectorEnv.reset: unknown options {sorted(options)}")
        if mask is not None:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise ValueError(
                    f"reset_mask must be a bool array of shape ({self.num_envs},), "
                    f"got {mask.dtype} {mask.shape}"
                )
            mask = np.ascontiguousarray(mask)
        raw = self.raw
        raw.reset(seed=None if seed is None else int(seed), mask=mask)
        if self._buffers is None:
            self._buffers = raw.buffers()
        now = time.perf_counter()
        if mask is None:
            self._start_times[:] = now
            self._prev_dones[:] = False
        else:
            self._start_times[mask] = now
            self._prev_dones[mask] = False
        if self._rerun is not None:
            self._rerun.reset(mask)
        return self._out("obs"), {}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Applies one action row per env (``(num_envs, 2)``, clipped to [-1, 1];
        ``ValueError`` if non-finite or of another shape; float32 C-contiguous arrays are
        passed to Rust without a copy)."""
        raw = self.raw
        if self._buffers is None:
            raise RuntimeError("TrackingVectorEnv.step called before reset")
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions: expected shape ({self.num_envs}, 2), got {a.shape}")
        if not a.flags.c_contiguous:
            a = np.ascontiguousarray(a)
        finished = raw.step(a)
        now = time.perf_counter()
        if self._prev_dones.any():
            self._start_times[self._prev_dones] = now
        b = self._buffers
        self._prev_dones = b["terminated"] | b["truncated"]
        if self._rerun is not None:
            self._rerun.step(b["reward"], a, self._prev_dones)
        infos: dict[str, Any] = {}
        if finished and self.episode_statistics:
            n = self.num_envs
            mask = np.zeros(n, dtype=bool)
            r = np.zeros(n)
            length = np.zeros(n, dtype=np.int64)
            t = np.zeros(n)
            cls = np.full(n, np.nan)
            scenario = np.full(n, -1, dtype=np.int64)
            reason = np.full(n, "", dtype=object)
            for s in finished:
                i = s["env"]
                mask[i] = True
                r[i] = s["return"]
                length[i] = s["length"]
                t[i] = round(now - self._start_times[i], 6)
                scenario[i] = s["scenario"]
                reason[i] = s["reason"]
                if s["cls"] is not None:
                    cls[i] = s["cls"]
            infos["episode"] = {
                "r": r,
                "l": length,
                "t": t,
                "reason": reason,
                "cls": cls,
                "scenario": scenario,
            }
            infos["_episode"] = mask
        return (
            self._out("obs"),
            self._out("reward"),
            self._out("terminated"),
            self._out("truncated"),
            infos,
        )

    def render(self) -> tuple[np.ndarray, ...] | None:
        """With ``render_mode="rgb_array"``: one top-down view per env (``render_size`` x 3
        uint8), as gymnasium's vector envs return; ``None`` otherwise."""
        if self.render_mode != "rgb_array":
            return None
        if self._buffers is None:
            raise RuntimeError("TrackingVectorEnv.render called before reset")
        h, w = self.render_size
        return tuple(
            self.raw.render(i, width=w, height=h, pixels_per_meter=self.pixels_per_meter)
            for i in range(self.num_envs)
        )

    def close_extras(self, **kwargs: Any) -> None:
        """Releases the Rust environment (views handed out with ``copy=False`` stay
        valid: they keep it alive)."""
        self._raw = None
        self._buffers = None
