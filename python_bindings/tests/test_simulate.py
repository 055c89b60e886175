"""The simulator and suites from Python: per-scenario metrics as plain dicts."""

import gapsim
import numpy as np
import pandas as pd
import pytest

CLS_METRICS = {
    "no_ego_at_fault_collisions", "drivable_area_compliance", "driving_direction_compliance",
    "ego_is_making_progress", "ego_progress_along_expert_route",
    "time_to_collision_within_bound", "speed_limit_compliance", "ego_is_comfortable",
}


def test_simulate_rows_are_plain_dicts(suite):
    rows = gapsim.simulate(suite, planner="log-replay", tracker="lqr")
    assert len(rows) == len(suite)
    assert [r["scenario"] for r in rows] == suite.scenario_names
    for r in rows:
        assert r["error"] is None
        assert 0.0 <= r["score"] <= 1.0
        assert CLS_METRICS <= set(r)
        assert (r["planner"], r["tracker"], r["vehicle_model"], r["agents"], r["mode"]) == (
            "log-replay", "lqr", "kinematic", "log", "closed")
    df = pd.DataFrame(rows)
    assert df["score"].mean() > 0.8  # log replay + LQR tracks the expert closely


def test_simulate_modes_and_trackers(suite):
    small = suite.subset([0, 3])
    perfect = gapsim.simulate(small, tracker="perfect")
    assert all(r["score"] is not None for r in perfect)
    ols = gapsim.simulate(small, mode="open")
    assert {"ade", "fde", "ahe", "fhe", "miss"} <= set(ols[0])
    reactive = gapsim.simulate(small, planner="idm", tracker="ilqr", vehicle_model="dynamic",
                               agents="idm")
    assert len(reactive) == 2 and all(r["agents"] == "idm" for r in reactive)
    again = gapsim.simulate(small, planner="idm", tracker="ilqr", vehicle_model="dynamic",
                            agents="idm")
    assert reactive == again  # deterministic


@pytest.mark.parametrize("kwargs, match", [
    ({"planner": "x"}, "unknown planner 'x'"),
    ({"tracker": "x"}, "unknown tracker 'x'"),
    ({"tracker": "rl:/tmp/model"}, "libtorch"),
    ({"vehicle_model": "x"}, "unknown vehicle model 'x'"),
    ({"agents": "x"}, "unknown agents 'x'"),
    ({"mode": "x"}, "unknown mode 'x'"),
    ({"mode": "open", "agents": "idm"}, "needs mode 'closed'"),
])
def test_simulate_bad_names_raise_value_error(suite, kwargs, match):
    with pytest.raises(ValueError, match=match):
        gapsim.simulate(suite.subset([0]), **kwargs)


def test_suites(suite, tmp_path):
    assert len(gapsim.scenario_type_names()) == 14
    assert sorted(set(suite.scenario_types)) == sorted(gapsim.scenario_type_names())
    path = tmp_path / "s.bin"
    suite.save(str(path))
    back = gapsim.load_suite(str(path))
    assert back.scenario_names == suite.scenario_names and back.name == suite.name
    assert gapsim.resolve_suite(str(path)).scenario_names == suite.scenario_names
    assert gapsim.resolve_suite(suite) is suite
    one = gapsim.generate_scenario("changing_lane", 5)
    assert len(one) == 1 and one.scenario_types == ["changing_lane"]
    with pytest.raises(ValueError, match="unknown scenario type"):
        gapsim.generate_scenario("flying", 0)
    with pytest.raises(ValueError, match="out of range"):
        suite.subset([99])
    with pytest.raises(ValueError):
        gapsim.load_suite(str(tmp_path / "missing.bin"))
    with pytest.raises(ValueError):
        gapsim.generate_suite("no-such-suite")
    (tmp_path / "junk.bin").write_bytes(b"not a suite")
    with pytest.raises(ValueError):
        gapsim.load_suite(str(tmp_path / "junk.bin"))


def test_generated_suite_is_deterministic():
    a = gapsim.generate_suite("synth-val14", seed=4, per_type=1)
    b = gapsim.generate_suite("synth-val14", seed=4, per_type=1)
    assert a.scenario_names == b.scenario_names
    assert np.all([x == y for x, y in zip(a.scenario_types, b.scenario_types)])
