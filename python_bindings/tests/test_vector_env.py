"""The vector environment: gymnasium 1.4 has no vector-env checker, so these are the
equivalent checks (spaces, shapes, dtypes, autoreset, reset_mask, episode statistics,
determinism, zero-copy buffers, errors)."""

import time

import gapsim
import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

N = 6


def actions(rng, n=N, scale=0.3):
    return rng.uniform(-scale, scale, (n, 2)).astype(np.float32)


def test_make_vec_and_spaces(suite):
    env = gymnasium.make_vec("gapsim/Tracking-v0", num_envs=N, suite=suite)
    assert isinstance(env, gapsim.TrackingVectorEnv) and isinstance(env, VectorEnv)
    assert env.num_envs == N
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert env.single_observation_space.shape == (76,)
    assert env.observation_space.shape == (N, 76)
    assert env.observation_space.dtype == np.float32
    assert env.single_action_space.shape == (2,)
    assert env.action_space.shape == (N, 2)
    obs, infos = env.reset(seed=0)
    assert obs.shape == (N, 76) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert infos == {}
    rng = np.random.default_rng(0)
    a = env.action_space.sample()
    assert a.shape == (N, 2)
    obs, rew, term, trunc, infos = env.step(actions(rng))
    assert obs.shape == (N, 76) and obs.dtype == np.float32
    assert rew.shape == (N,) and rew.dtype == np.float32
    assert term.shape == (N,) and term.dtype == np.bool_
    assert trunc.shape == (N,) and trunc.dtype == np.bool_
    assert env.observation_space.contains(obs)
    env.close()
    assert env.closed


def test_next_step_autoreset_and_episode_statistics(suite):
    env = gapsim.TrackingVectorEnv(num_envs=N, suite=suite)
    started = time.perf_counter()
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    returns, lengths = np.zeros(N), np.zeros(N, dtype=int)
    prev_done = np.zeros(N, dtype=bool)
    checked = 0
    for _ in range(400):
        obs, rew, term, trunc, infos = env.step(actions(rng, scale=0.6))
        # envs done at the previous step were reset: reward 0, flags false, new episode
        assert np.all(rew[prev_done] == 0)
        assert not np.any((term | trunc)[prev_done])
        returns[prev_done], lengths[prev_done] = 0, 0
        returns[~prev_done] += rew[~prev_done]
        lengths[~prev_done] += 1
        done = term | trunc
        if done.any():
            assert np.array_equal(infos["_episode"], done)
            ep = infos["episode"]
            np.testing.assert_allclose(ep["r"][done], returns[done], rtol=1e-4)
            assert np.array_equal(ep["l"][done], lengths[done])
            assert np.all(ep["l"][~done] == 0) and np.all(ep["r"][~done] == 0)
            # wall-clock seconds of each episode: positive (every episode took a step) and
            # no longer than the test has run
            elapsed = time.perf_counter() - started
            assert np.all((ep["t"][done] > 0) & (ep["t"][done] <= elapsed + 1e-6)), ep["t"]
            assert set(ep["reason"][done]) <= {"deviation", "collision", "end_of_scenario",
                                               "off_road", "failure"}
            # NEXT_STEP: the final observation is the returned one
            final = env.raw.buffers()["final_obs"]
            np.testing.assert_array_equal(final[done], obs[done])
            checked += done.sum()
        else:
            assert "episode" not in infos
        prev_done = done
    assert checked >= N  # episodes ended and were checked


def test_record_episode_statistics_agrees(suite):
    ours = gapsim.TrackingVectorEnv(num_envs=N, suite=suite)
    theirs = gymnasium.wrappers.vector.RecordEpisodeStatistics(
        gapsim.TrackingVectorEnv(num_envs=N, suite=suite, episode_statistics=False))
    ours.reset(seed=2)
    theirs.reset(seed=2)
    rng = np.random.default_rng(2)
    seen = 0
    for _ in range(300):
        a = actions(rng, scale=0.6)
        *_, i1 = ours.step(a)
        *_, i2 = theirs.step(a)
        assert ("episode" in i1) == ("episode" in i2)
        if "episode" in i1:
            assert np.array_equal(i1["_episode"], i2["_episode"])
            np.testing.assert_allclose(i1["episode"]["r"], i2["episode"]["r"], rtol=1e-4)
            assert np.array_equal(i1["episode"]["l"], i2["episode"]["l"])
            seen += 1
    assert seen > 0


def test_reset_mask_resets_only_masked_envs(suite):
    env = gapsim.TrackingVectorEnv(num_envs=N, suite=suite)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(5):
        obs, *_ = env.step(actions(rng, scale=0.05))
    iters = [env.raw.iteration(i) for i in range(N)]
    mask = np.zeros(N, dtype=bool)
    mask[[0, 2]] = True
    obs2, _ = env.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(obs2[~mask], obs[~mask])
    assert [env.raw.iteration(i) for i in range(N)] == [
        0 if m else k for m, k in zip(mask, iters)]
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.ones(N + 1, dtype=bool)})
    with pytest.raises(ValueError, match="unknown options"):
        env.reset(options={"nope": 1})


def test_same_seed_same_rollouts(suite):
    def run(seed):
        env = gapsim.TrackingVectorEnv(num_envs=N, suite=suite)
        out = [env.reset(seed=seed)[0]]
        rng = np.random.default_rng(0)
        for _ in range(200):
            o, r, te, tr, _ = env.step(actions(rng, scale=0.6))
            out += [o, r, te, tr]
        return out
    a, b, c = run(5), run(5), run(6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_vector_env_of_one_matches_single_env(suite):
    single = gapsim.TrackingEnv(suite=suite)
    vec = gapsim.TrackingVectorEnv(num_envs=1, suite=suite)
    o1, _ = single.reset(seed=11)
    o2, _ = vec.reset(seed=11)
    np.testing.assert_array_equal(o1, o2[0])
    rng = np.random.default_rng(11)
    for _ in range(60):
        a = actions(rng, n=1)
        s = single.step(a[0])
        v = vec.step(a)
        np.testing.assert_array_equal(s[0], v[0][0])
        assert s[1] == v[1][0] and s[2] == v[2][0] and s[3] == v[3][0]
        if s[2] or s[3]:
            break


def test_zero_copy_views(suite):
    env = gapsim.TrackingVectorEnv(num_envs=N, suite=suite, copy=False)
    obs0, _ = env.reset(seed=0)
    assert not obs0.flags.writeable
    obs1, rew1, *_ = env.step(np.zeros((N, 2), np.float32))
    assert np.shares_memory(obs0, obs1)  # the same Rust buffer, no copy
    assert np.shares_memory(obs1, env.raw.buffers()["obs"])
    with pytest.raises(ValueError):
        obs1[0, 0] = 1.0
    copying = gapsim.TrackingVectorEnv(num_envs=N, suite=suite)
    c0, _ = copying.reset(seed=0)
    c1, *_ = copying.step(np.zeros((N, 2), np.float32))
    assert not np.shares_memory(c0, c1) and c1.flags.writeable
    np.testing.assert_array_equal(c1, obs1)
    env.close()
    assert obs1.shape == (N, 76) and np.isfinite(obs1).all()  # views outlive close()


def test_errors(suite):
    env = gapsim.TrackingVectorEnv(num_envs=N, suite=suite)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros((N, 2), np.float32))
    env.reset(seed=0)
    a = np.zeros((N, 2), np.float32)
    a[3, 0] = np.nan
    with pytest.raises(ValueError, match="action of env 3, component 0 \\(acceleration\\)"):
        env.step(a)
    for bad in (np.zeros((N, 3)), np.zeros((N + 1, 2)), np.zeros(2 * N)):
        with pytest.raises(ValueError, match="expected shape"):
            env.step(bad)
    with pytest.raises(ValueError, match="seed must be one int"):
        env.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="num_envs"):
        gapsim.TrackingVectorEnv(num_envs=0, suite=suite)
    # float64 and non-contiguous actions are accepted
    env.step(np.zeros((N, 4))[:, ::2])


def test_render_one_frame_per_env(suite):
    env = gapsim.TrackingVectorEnv(num_envs=2, suite=suite, render_mode="rgb_array",
                                   render_size=(64, 80))
    env.reset(seed=0)
    frames = env.render()
    assert len(frames) == 2
    assert all(f.shape == (64, 80, 3) and f.dtype == np.uint8 for f in frames)


@pytest.mark.parametrize("size", [(200000, 200000), (8, 80)])
def test_render_size_out_of_bounds_raises_value_error(suite, size):
    # 200000 x 200000 used to abort the process (a 160 GB allocation)
    env = gapsim.TrackingVectorEnv(num_envs=1, suite=suite, render_mode="rgb_array",
                                   render_size=size)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="(width|height) .* px: expected 16 to 8192 px"):
        env.render()


def test_same_step_mode_declared(suite):
    env = gapsim.TrackingVectorEnv(num_envs=2, suite=suite, config={"autoreset": "same_step"})
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert gapsim.TrackingVectorEnv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
