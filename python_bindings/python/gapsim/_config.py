"""The environment configuration passed to Rust (``EnvConfig`` as JSON)."""

from __future__ import annotations

import json
from typing import Any

from gapsim._gapsim import RawVecEnv
from gapsim.suites import resolve_suite

#: Bound of the observation space's Box (observations are physical values in the ego's
#: frame: metres within the plan's and the agents' horizon, speeds, angles; far below it).
OBSERVATION_BOUND = 1.0e6


def make_raw_env(
    num_envs: int,
    suite: Any,
    planner: str,
    vehicle_model: str | None,
    reactive_agents: bool | None,
    config: dict[str, Any] | None,
    suite_seed: int,
) -> RawVecEnv:
    """A :class:`RawVecEnv` of ``num_envs`` envs; ``vehicle_model`` and
    ``reactive_agents`` override the same fields of ``config`` (``EnvConfig``'s fields,
    see ``docs/rl-env.md``; missing fields take their defaults)."""
    if config is not None and not isinstance(config, dict):
        raise ValueError(f"config must be a dict of EnvConfig fields, got {type(config).__name__}")
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
    cfg = dict(config or {})
    if vehicle_model is not None:
        cfg["vehicle_model"] = vehicle_model
    if reactive_agents is not None:
        cfg["reactive_agents"] = bool(reactive_agents)
    try:
        config_json = json.dumps(cfg, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"env config is not JSON-serialisable: {e}") from e
    return RawVecEnv(
        resolve_suite(suite, seed=suite_seed), planner, num_envs, config_json
    )
