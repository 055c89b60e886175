"""gapsim from Python: closed-loop driving simulation for the imitation-gap study.

* ``gymnasium.make("gapsim/Tracking-v0", suite=..., planner=..., vehicle_model=...)``: one
  episode at a time (:class:`gapsim.TrackingEnv`);
* :class:`gapsim.TrackingVectorEnv` (also ``gymnasium.make_vec("gapsim/Tracking-v0",
  num_envs=...)``): the Rust ``VecEnv`` behind gymnasium's ``VectorEnv`` API, its buffers
  shared with numpy;
* :func:`gapsim.simulate`: a suite x planner x tracker x vehicle model run scored with
  nuPlan's closed-loop (CLS) or open-loop (OLS) score, one dict per scenario;
* :class:`gapsim.Tracker` and :class:`gapsim.MotionModel`: state + trajectory -> command ->
  next state, one step at a time;
* suites: :func:`gapsim.load_suite`, :func:`gapsim.generate_suite`,
  :func:`gapsim.generate_scenario`, :func:`gapsim.resolve_suite`,
  :func:`gapsim.import_scenarionet` (ScenarioNet datasets);
* :func:`gapsim.record`: Rerun recordings of runs (``gapsim simulate --record`` replays),
  several trackers of a scenario side by side (needs the ``[viewer]`` extra).

The extension depends only on gapsim's torch-free core, so it loads whether or not torch
was imported first. Rust errors arrive as Python exceptions with the Rust message
(``ValueError`` for bad arguments, ``RuntimeError`` otherwise).
"""

from __future__ import annotations

import json

import gymnasium

from gapsim._gapsim import (
    AGENT_NAMES,
    MODE_NAMES,
    OBSERVATION_VERSION,
    PLANNER_NAMES,
    REWARD_TERM_NAMES,
    STATE_FIELDS,
    TRACKER_NAMES,
    VEHICLE_MODEL_NAMES,
    MotionModel,
    RawVecEnv,
    Suite,
    Tracker,
    generate_scenario,
    generate_suite,
    import_scenarionet,
    load_suite,
    scenario_type_names,
)
from gapsim._gapsim import simulate as _simulate
from gapsim.env import TrackingEnv
from gapsim.suites import SUITE_NAMES, resolve_suite
from gapsim.vector_env import TrackingVectorEnv

#: The gymnasium id of the tracking environment.
ENV_ID = "gapsim/Tracking-v0"


def simulate(
    suite: Suite | str = "synth-test14-random",
    planner: str = "log-replay",
    tracker: str = "lqr",
    vehicle_model: str = "kinematic",
    agents: str = "log",
    mode: str = "closed",
    suite_seed: int = 0,
    replays: bool = False,
) -> list[dict]:
    """Simulates every scenario of ``suite`` (a :class:`Suite`, a suite file, or a suite
    name, see :func:`resolve_suite`) in parallel and scores it.

    ``planner``: log-replay, idm, pdm-closed; ``tracker``: perfect, lqr, ilqr;
    ``vehicle_model``: kinematic, dynamic; ``agents``: log (NR-CLS) or idm (R-CLS);
    ``mode``: closed (CLS) or open (OLS, the ego follows its log).

    Returns one dict per scenario in suite order (``pandas.DataFrame(rows)`` makes a
    table): ``scenario``, ``scenario_type``, the run's names, ``score`` (``None`` if the
    scenario failed), ``error`` (``None`` if it ran) and every metric by name. With
    ``replays=True`` (closed loop) each row also holds ``replay``, the run as a dict
    (``gapsim-replay/1``, what ``gapsim simulate --record`` writes), for
    :func:`gapsim.record`.
    """
    rows = _simulate(
        resolve_suite(suite, seed=suite_seed),
        planner=planner,
        tracker=tracker,
        vehicle_model=vehicle_model,
        agents=agents,
        mode=mode,
        replays=replays,
    )
    for row in rows:
        if "replay" in row:
            row["replay"] = json.loads(row["replay"])
    return rows


def _register_envs() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="gapsim.env:TrackingEnv",
            vector_entry_point="gapsim.vector_env:TrackingVectorEnv",
            disable_env_checker=False,
        )


def record(replays, path, labels=None):  # noqa: ANN001, ANN201 - gapsim.recording.record's
    """Writes one Rerun recording of one scenario's runs side by side: see
    :func:`gapsim.recording.record` (imported on first use, so that ``import gapsim`` needs
    no Rerun)."""
    from gapsim.recording import record as _record

    return _record(replays, path, labels)


_register_envs()

__all__ = [
    "AGENT_NAMES",
    "ENV_ID",
    "MODE_NAMES",
    "OBSERVATION_VERSION",
    "PLANNER_NAMES",
    "REWARD_TERM_NAMES",
    "STATE_FIELDS",
    "SUITE_NAMES",
    "TRACKER_NAMES",
    "VEHICLE_MODEL_NAMES",
    "MotionModel",
    "RawVecEnv",
    "Suite",
    "Tracker",
    "TrackingEnv",
    "TrackingVectorEnv",
    "generate_scenario",
    "generate_suite",
    "import_scenarionet",
    "load_suite",
    "record",
    "resolve_suite",
    "scenario_type_names",
    "simulate",
]
