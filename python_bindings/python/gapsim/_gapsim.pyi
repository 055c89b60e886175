"""Type stubs of gapsim's Rust extension (``gapsim._gapsim``)."""

from os import PathLike
from typing import Any, Sequence, TypedDict

import numpy as np
import numpy.typing as npt

STATE_FIELDS: list[str]
PLANNER_NAMES: list[str]
TRACKER_NAMES: list[str]
AGENT_NAMES: list[str]
MODE_NAMES: list[str]
VEHICLE_MODEL_NAMES: list[str]
REWARD_TERM_NAMES: list[str]
OBSERVATION_VERSION: str

EpisodeStats = TypedDict(
    "EpisodeStats",
    {
        "env": int,
        "scenario": int,
        "scenario_name": str,
        "return": float,
        "length": int,
        "reason": str,  # end_of_scenario, deviation, collision, off_road, failure
        "terminated": bool,
        "error": str | None,
        "cls": float | None,
        "terms": dict[str, float],
    },
)
"""A finished episode (``RawVecEnv.step``'s list; ``info["episode"]`` of TrackingEnv)."""

class Suite:
    """An immutable list of scenarios, shared by environments and ``simulate``."""

    @property
    def name(self) -> str: ...
    @property
    def seed(self) -> int: ...
    @property
    def scenario_names(self) -> list[str]: ...
    @property
    def scenario_types(self) -> list[str]: ...
    def __len__(self) -> int: ...
    def subset(self, indices: Sequence[int]) -> Suite:
        """The suite of the scenarios at ``indices`` (ValueError if out of range)."""
    def save(self, path: str | PathLike[str]) -> None:
        """Writes a binary suite file."""

def load_suite(path: str | PathLike[str]) -> Suite:
    """Loads a binary suite file (``.bin``) or one scenario JSON (``.json``); ValueError
    with the Rust message if it cannot."""

def generate_suite(name: str, seed: int = 0, per_type: int | None = None) -> Suite:
    """Generates ``synth-test14-random``, ``synth-val14`` or ``synth-train`` with
    ``per_type`` scenarios of each of the 14 types (the suite's size by default)."""

def generate_scenario(scenario_type: str, seed: int) -> Suite:
    """One generated scenario of a type, as a suite of one."""

def import_scenarionet(
    path: str | PathLike[str], out_dir: str | PathLike[str] | None = None
) -> list[str]:
    """Imports a ScenarioNet dataset folder or scenario file with the safe pickle reader,
    writes one scenario JSON each into ``out_dir`` (default ``scenarios``) and returns
    their paths (each loads with :func:`load_suite`); ValueError naming the file and the
    field otherwise."""

def scenario_type_names() -> list[str]:
    """The 14 scenario types' nuPlan names."""

def simulate(
    suite: Suite,
    planner: str = "log-replay",
    tracker: str = "lqr",
    vehicle_model: str = "kinematic",
    agents: str = "log",
    mode: str = "closed",
    replays: bool = False,
) -> list[dict[str, Any]]:
    """One dict per scenario: names, ``score``, ``error``, each metric by name, and with
    ``replays`` the run's replay (JSON)."""

class RawVecEnv:
    """The Rust ``VecEnv``; its outputs are read-only numpy views of its buffers."""

    def __init__(
        self,
        suite: Suite,
        planner: str = "log-replay",
        num_envs: int = 1,
        config_json: str | None = None,
    ) -> None: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def observation_size(self) -> int: ...
    @property
    def action_size(self) -> int: ...
    @property
    def planner(self) -> str: ...
    @property
    def config_json(self) -> str: ...
    @property
    def autoreset_mode(self) -> str:
        """``NextStep`` or ``SameStep`` (gymnasium's ``AutoresetMode`` values)."""
    @property
    def observation_layout(self) -> str: ...
    @property
    def reward_term_names(self) -> list[str]: ...
    def reset(
        self, seed: int | None = None, mask: npt.NDArray[np.bool_] | None = None
    ) -> list[EpisodeStats]: ...
    def step(self, actions: npt.NDArray[np.float32]) -> list[EpisodeStats]:
        """``actions``: ``(num_envs, 2)`` float32 C-contiguous; returns the episodes that
        ended."""
    def buffers(self) -> dict[str, np.ndarray]:
        """``obs``, ``final_obs`` (N x D float32), ``reward`` (N float32), ``terminated``,
        ``truncated`` (N bool), ``reward_terms`` (N x 8 float32): read-only views of the
        Rust memory, overwritten by every ``reset``/``step`` (after the first reset)."""
    def render(
        self, env: int = 0, width: int = 400, height: int = 400, pixels_per_meter: float = 6.0
    ) -> npt.NDArray[np.uint8]:
        """``height x width x 3`` RGB top-down view of env ``env``."""
    def scenario_index(self, env: int) -> int: ...
    def scenario_name(self, env: int) -> str: ...
    def iteration(self, env: int) -> int: ...
    def ego_state(self, env: int) -> dict[str, float]: ...

class Tracker:
    """nuPlan's ``lqr`` or ``ilqr`` tracker with default parameters."""

    def __init__(self, kind: str = "lqr") -> None: ...
    @property
    def kind(self) -> str: ...
    def reset(self) -> None: ...
    def track(
        self,
        state: dict[str, float],
        trajectory: Sequence[dict[str, float]] | npt.NDArray[np.float64],
        current_us: int | None = None,
        next_us: int | None = None,
    ) -> dict[str, float]:
        """The command ``{"accel", "steering_rate"}`` following ``trajectory`` (state
        dicts, or a ``(T, 12)`` float64 array with columns ``STATE_FIELDS``)."""

class MotionModel:
    """The ``kinematic`` or ``dynamic`` bicycle (Pacifica parameters)."""

    def __init__(self, name: str = "kinematic") -> None: ...
    @property
    def name(self) -> str: ...
    def propagate(
        self,
        state: dict[str, float],
        command: dict[str, float] | tuple[float, float],
        dt_us: int = 100_000,
    ) -> dict[str, float]:
        """The state ``dt_us`` later under ``command``."""
