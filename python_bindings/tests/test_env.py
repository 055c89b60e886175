"""The single environment: gymnasium's checker, determinism, errors, rendering."""

import subprocess
import sys
import warnings

import gapsim
import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env


def rollout(env, seed, steps=80):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(rng.uniform(-0.3, 0.3, 2).astype(np.float32))
        out.append(np.concatenate([obs, [r, term, trunc]]))
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return out


def test_check_env_passes_without_warnings(suite):
    env = gymnasium.make("gapsim/Tracking-v0", suite=suite, render_mode="rgb_array")
    assert isinstance(env.unwrapped, gapsim.TrackingEnv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=False)
    assert [str(w.message) for w in caught] == []


def test_spaces(suite):
    env = gapsim.TrackingEnv(suite=suite)
    assert env.observation_space.shape == (76,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (2,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == (76,)
    assert info["scenario"] in suite.scenario_names


def test_same_seed_same_rollout(suite):
    a = rollout(gapsim.TrackingEnv(suite=suite), seed=7)
    b = rollout(gapsim.TrackingEnv(suite=suite), seed=7)
    assert len(a) == len(b)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    c = rollout(gapsim.TrackingEnv(suite=suite), seed=8)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_episode_ends_with_statistics(suite):
    env = gapsim.TrackingEnv(suite=suite)
    env.reset(seed=0)
    total, steps = 0.0, 0
    while True:
        _, r, term, trunc, info = env.step(np.array([0.0, 0.0], np.float32))
        total += r
        steps += 1
        if term or trunc:
            break
    ep = info["episode"]
    assert ep["length"] == steps
    assert ep["return"] == pytest.approx(total, rel=1e-4)
    assert ep["terminated"] == term
    assert set(ep["terms"]) == set(gapsim.REWARD_TERM_NAMES)


def test_nan_action_raises_value_error(suite):
    env = gapsim.TrackingEnv(suite=suite)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="component 1 \\(steering_rate\\) is not finite"):
        env.step(np.array([0.0, np.nan], np.float32))
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([np.inf, 0.0]))
    env.step(np.zeros(2, np.float32))  # still usable


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((1, 2)), np.zeros(()), [0.0]])
def test_wrong_shape_raises_value_error(suite, bad):
    env = gapsim.TrackingEnv(suite=suite)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="expected shape \\(2,\\)"):
        env.step(bad)


def test_render_returns_rgb_array(suite):
    env = gapsim.TrackingEnv(suite=suite, render_mode="rgb_array", render_size=(120, 160))
    env.reset(seed=1)
    env.step(np.zeros(2, np.float32))
    img = env.render()
    assert isinstance(img, np.ndarray)
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    assert img.min() < img.max()  # something is drawn
    # the ego (red-ish box) is at the centre of the view
    centre = img[50:70, 70:90].reshape(-1, 3).astype(int)
    assert np.any((centre[:, 0] > 150) & (centre[:, 1] < 120))
    assert gapsim.TrackingEnv(suite=suite).render() is None


def test_bad_arguments_raise_value_error(suite):
    with pytest.raises(ValueError, match="unknown planner 'nope'"):
        gapsim.TrackingEnv(suite=suite, planner="nope")
    with pytest.raises(ValueError, match="vehicle_model"):
        gapsim.TrackingEnv(suite=suite, vehicle_model="boat")
    with pytest.raises(ValueError, match="unknown field `nope`"):
        gapsim.TrackingEnv(suite=suite, config={"nope": 1})
    with pytest.raises(ValueError, match="action.accel_scale"):
        gapsim.TrackingEnv(suite=suite, config={"action": {"accel_scale": -1.0}})
    with pytest.raises(ValueError, match="neither a file nor a suite name"):
        gapsim.TrackingEnv(suite="no-such-suite")
    with pytest.raises(RuntimeError, match="before reset"):
        gapsim.TrackingEnv(suite=suite).step(np.zeros(2, np.float32))


def test_dynamic_model_and_reactive_agents(suite):
    env = gapsim.TrackingEnv(suite=suite, vehicle_model="dynamic", reactive_agents=True,
                             planner="idm")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(2, np.float32))
    assert '"vehicle_model":"dynamic"' in env.raw.config_json


@pytest.mark.parametrize("first", ["import torch", "pass"])
def test_imports_with_or_without_torch(first):
    code = f"{first}\nimport gapsim\nprint(gapsim.TrackingEnv.__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "TrackingEnv" in out.stdout
