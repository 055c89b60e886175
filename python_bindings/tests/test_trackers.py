"""Trackers and motion models one step at a time: state + trajectory -> command -> state."""

import gapsim
import numpy as np
import pytest


def straight(speed=10.0, n=81):
    return [
        {"time_us": k * 100_000, "x": speed * k * 0.1, "y": 0.0, "heading": 0.0, "vx": speed}
        for k in range(n)
    ]


@pytest.mark.parametrize("kind", ["lqr", "ilqr"])
def test_track_then_propagate_follows_a_straight_plan(kind):
    tracker = gapsim.Tracker(kind)
    model = gapsim.MotionModel("kinematic")
    plan = straight()
    state = dict(plan[0])
    for _ in range(10):
        command = tracker.track(state, plan)
        assert set(command) == {"accel", "steering_rate"}
        state = model.propagate(state, command)
    assert state["time_us"] == 1_000_000
    assert state["x"] == pytest.approx(10.0, abs=0.2)
    assert abs(state["y"]) < 1e-6 and set(state) == set(gapsim.STATE_FIELDS)


def test_trajectory_as_array_equals_dicts():
    plan = straight()
    array = np.array([[s.get(f, 0.0) for f in gapsim.STATE_FIELDS] for s in plan])
    state = {"time_us": 0, "x": 0.0, "y": 0.5, "heading": 0.05, "vx": 8.0}
    t = gapsim.Tracker("lqr")
    a, b = t.track(state, plan), t.track(state, array)
    assert a == b
    assert a["steering_rate"] < 0  # steers back towards y = 0


def test_motion_models():
    state = {"time_us": 0, "vx": 10.0}
    for name in gapsim.VEHICLE_MODEL_NAMES:
        nxt = gapsim.MotionModel(name).propagate(state, (1.0, 0.0), dt_us=100_000)
        assert nxt["x"] > 0.9 and nxt["time_us"] == 100_000
    assert gapsim.MotionModel().name == "kinematic"


def test_bad_inputs_raise_value_error():
    t, m = gapsim.Tracker("lqr"), gapsim.MotionModel()
    with pytest.raises(ValueError, match="unknown tracker"):
        gapsim.Tracker("perfect")
    with pytest.raises(ValueError, match="unknown vehicle model"):
        gapsim.MotionModel("boat")
    with pytest.raises(ValueError, match="unknown ego state field 'speed'"):
        t.track({"speed": 1.0}, straight())
    with pytest.raises(ValueError, match="not finite"):
        m.propagate({"x": float("nan")}, (0.0, 0.0))
    with pytest.raises(ValueError, match="not finite"):
        m.propagate({}, {"accel": float("inf"), "steering_rate": 0.0})
    with pytest.raises(ValueError, match="columns"):
        t.track({}, np.zeros((5, 3)))
    with pytest.raises(ValueError):
        t.track({}, [])  # an empty trajectory
    with pytest.raises(ValueError):
        t.track({"time_us": 100_000_000}, straight())  # the plan does not cover the time
    with pytest.raises(ValueError, match="dt_us"):
        m.propagate({}, (0.0, 0.0), dt_us=0)
