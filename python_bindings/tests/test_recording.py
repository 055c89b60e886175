"""gapsim.record: Rerun recordings of simulated runs, read back through Rerun's dataframe
API (a local catalog server over the .rrd): entity paths, frames on the simulation clock
and logged values against the runs' own numbers."""

import json
import math
import subprocess
from pathlib import Path

import gapsim
import numpy as np
import pytest
import rerun as rr
from gapsim import distributed
from gapsim.recording import box_corners
from gapsim.recording import main as recording_main


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Path, list[Path]]:
    """One changing_lane scenario behind perfect tracking and behind LQR, recorded."""
    tmp = tmp_path_factory.mktemp("recording")
    suite = gapsim.generate_suite("synth-train", seed=0, per_type=1)
    suite.subset([suite.scenario_types.index("changing_lane")]).save(tmp / "one.bin")
    replays = []
    for tracker in ("perfect", "lqr"):
        out = tmp / tracker
        done = subprocess.run(
            [
                *(distributed.gapsim_binary(), "simulate", "--suite", str(tmp / "one.bin")),
                *("--tracker", tracker, "--out", str(out), "--record", str(out / "record")),
            ],
            capture_output=True,
            text=True,
        )
        assert done.returncode == 0, done.stderr
        (replay,) = sorted((out / "record").glob("*.json"))
        replays.append(replay)
    return tmp, replays


def read_back(path: Path, index: str = "sim_time"):
    """The recording's component column names and its rows on ``index``, in order, through
    Rerun's dataframe API."""
    with rr.server.Server(datasets={"runs": [str(path)]}) as server:
        dataset = server.client().get_dataset("runs")
        columns = [c.name for c in dataset.schema().component_columns()]
        frame = dataset.reader(index=index).to_pandas()
    return columns, frame.sort_values(index).reset_index(drop=True)


def test_two_trackers_side_by_side_read_back(runs):
    tmp, replays = runs
    rrd = gapsim.record(replays, tmp / "both.rrd")
    columns, frame = read_back(rrd)
    perfect, lqr = (json.loads(p.read_text()) for p in replays)
    for entity in (
        "/map/lanes:LineStrips2D:strips",
        "/map/boundaries:LineStrips2D:strips",
        "/map/drivable:LineStrips2D:strips",
        "/expert/path:LineStrips2D:strips",
        "/expert/box:LineStrips2D:strips",
        "/runs/perfect/ego/box:LineStrips2D:strips",
        "/runs/lqr/ego/box:LineStrips2D:strips",
        "/runs/lqr/plan:LineStrips2D:strips",
        "/runs/lqr/agents/vehicle:LineStrips2D:strips",
        "/runs/lqr/ego/speed:Scalars:scalars",
        "/runs/lqr/tracking_error:Scalars:scalars",
        "/runs/lqr/metrics/ego_progress_along_expert_route:Scalars:scalars",
    ):
        assert entity in columns, entity
    # one row per iteration, 0.1 s apart
    frames = len(lqr["ego"]["x"])
    assert frames == 151
    assert len(frame) == frames
    assert [t.total_seconds() for t in frame["sim_time"][:3]] == pytest.approx([0.0, 0.1, 0.2])
    # logged values are the runs' own
    for k in (0, 37, 150):
        assert frame["/runs/lqr/ego/speed:Scalars:scalars"][k][0] == lqr["ego_speed"][k]
        assert frame["/runs/perfect/ego/speed:Scalars:scalars"][k][0] == perfect["ego_speed"][k]
        (strip,) = frame["/runs/lqr/ego/box:LineStrips2D:strips"][k]
        e = lqr["ego"]
        expected = box_corners(e["x"][k], e["y"][k], e["heading"][k], *lqr["ego_size"])
        assert [c for p in strip for c in p] == pytest.approx([c for p in expected for c in p], abs=1e-4)
    progress = next(m for m in lqr["metrics"] if m["name"] == "ego_progress_along_expert_route")
    column = frame["/runs/lqr/metrics/ego_progress_along_expert_route:Scalars:scalars"]
    assert column[60][0] == pytest.approx(progress["series"][60], rel=1e-12)
    # the plan of iteration 10, every 0.5 s of it
    (plan,) = frame["/runs/lqr/plan:LineStrips2D:strips"][10]
    assert [c for p in plan for c in p] == pytest.approx([c for p in lqr["plans"][10] for c in p], abs=1e-6)
    assert not math.isclose(perfect["score"], 0.0)


def test_the_command_line_writes_one_recording_per_replay(runs, tmp_path):
    _, replays = runs
    assert recording_main(["--dir", str(replays[1].parent), "--out", str(tmp_path / "rrd")]) == 0
    (rrd,) = sorted((tmp_path / "rrd").glob("*.rrd"))
    assert rrd.stem == replays[1].stem
    columns, frame = read_back(rrd)
    assert "/runs/lqr/ego/box:LineStrips2D:strips" in columns and len(frame) == 151


def test_bad_replays_are_named(runs, tmp_path):
    _, replays = runs
    bad = tmp_path / "not-a-replay.json"
    bad.write_text('{"format": "gapsim-simulate-shard/1"}')
    with pytest.raises(ValueError, match="not-a-replay.json: format 'gapsim-simulate-shard/1'"):
        gapsim.record([bad], tmp_path / "x.rrd")
    other = json.loads(replays[0].read_text())
    other["scenario"] = "another"
    with pytest.raises(ValueError, match="one scenario per recording"):
        gapsim.record([replays[0], other], tmp_path / "x.rrd")
    with pytest.raises(ValueError, match="2 labels for 1 replays"):
        gapsim.record([replays[0]], tmp_path / "x.rrd", labels=["a", "b"])


def test_replays_from_the_bindings_are_recorded(tmp_path):
    suite = gapsim.generate_suite("synth-train", seed=0, per_type=1)
    one = suite.subset([suite.scenario_types.index("starting_left_turn")])
    runs = [gapsim.simulate(one, tracker=t, replays=True)[0] for t in ("perfect", "ilqr")]
    assert [r["replay"]["labels"]["tracker"] for r in runs] == ["perfect", "ilqr"]
    assert runs[1]["replay"]["score"] == runs[1]["score"]
    rrd = gapsim.record([r["replay"] for r in runs], tmp_path / "turn.rrd", labels=["perfect", "ilqr"])
    columns, frame = read_back(rrd)
    assert "/runs/ilqr/ego/box:LineStrips2D:strips" in columns
    assert len(frame) == len(runs[0]["replay"]["ego"]["x"])
    assert "replay" not in gapsim.simulate(one, tracker="lqr")[0]
    with pytest.raises(ValueError, match="replays=True needs a closed-loop run"):
        gapsim.simulate(one, mode="open", replays=True)


def test_a_gymnasium_env_logs_its_episodes_to_rerun(tmp_path):
    rec = rr.RecordingStream("gapsim-env-test", recording_id="env")
    rec.save(str(tmp_path / "env.rrd"))
    suite = gapsim.generate_suite("synth-train", seed=0, per_type=1).subset([0])
    env = gapsim.TrackingEnv(suite=suite, render_mode="rerun", rerun_recording=rec, render_size=(64, 64))
    env.reset(seed=3)
    rewards = [env.step([0.1, 0.0])[1] for _ in range(5)]
    env.close()
    rec.flush()
    del rec
    columns, frame = read_back(tmp_path / "env.rrd", index="env_step")
    for entity in ("/env/view", "/env/reward", "/env/speed", "/env/action/accel"):
        assert any(c.startswith(entity + ":") for c in columns), entity
    # the reset and 5 steps
    assert list(frame["env_step"]) == list(range(6))
    logged = [v[0] for v in frame["/env/reward:Scalars:scalars"][1:]]
    assert logged == pytest.approx(rewards, rel=1e-6)
    assert frame["/env/action/accel:Scalars:scalars"][1][0] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="render_mode must be None, 'rgb_array' or 'rerun'"):
        gapsim.TrackingEnv(suite=suite, render_mode="human")
    with pytest.raises(ValueError, match="rerun_recording needs render_mode='rerun'"):
        gapsim.TrackingEnv(suite=suite, rerun_recording=object())



def test_a_vector_env_logs_the_chosen_envs_to_rerun(tmp_path):
    rec = rr.RecordingStream("gapsim-vector-env-test", recording_id="vector-env")
    rec.save(str(tmp_path / "venv.rrd"))
    suite = gapsim.generate_suite("synth-train", seed=0, per_type=1).subset([0, 1, 2])
    env = gapsim.TrackingVectorEnv(
        num_envs=3, suite=suite, render_mode="rerun", rerun_recording=rec, rerun_envs=[0, 2],
        render_size=(48, 48),
    )
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    rewards, dones = [], []
    for _ in range(60):  # large random actions: every env leaves its path within 60 steps
        _, reward, terminated, truncated, _ = env.step(rng.uniform(-0.8, 0.8, (3, 2)).astype(np.float32))
        rewards.append(reward.copy())
        dones.append(terminated | truncated)
    env.close()
    rec.flush()
    del rec
    columns, _ = read_back(tmp_path / "venv.rrd", index="env_step")
    assert not any(c.startswith("/env/1/") for c in columns)
    with rr.server.Server(datasets={"runs": [str(tmp_path / "venv.rrd")]}) as server:
        dataset = server.client().get_dataset("runs")
        for i in (0, 2):
            frame = dataset.filter_contents([f"/env/{i}/**"]).reader(index="env_step").to_pandas()
            frame = frame.sort_values("env_step").reset_index(drop=True)
            assert list(frame["env_step"]) == list(range(61))
            logged = [v[0] for v in frame[f"/env/{i}/reward:Scalars:scalars"][1:]]
            assert logged == pytest.approx([r[i] for r in rewards], rel=1e-6)
            # next-step autoreset: the episode index goes up at the step after the end
            first_end = next(k for k, d in enumerate(dones) if d[i]) + 1  # its env_step
            episode = list(frame["episode"])
            assert episode[: first_end + 1] == [0] * (first_end + 1)
            assert episode[first_end + 1] == 1
    with pytest.raises(ValueError, match=r"rerun_envs: 3 is not an env index in \[0, 3\)"):
        gapsim.TrackingVectorEnv(num_envs=3, suite=suite, render_mode="rerun", rerun_envs=[3])
    with pytest.raises(ValueError, match="rerun_envs and rerun_recording need render_mode='rerun'"):
        gapsim.TrackingVectorEnv(num_envs=3, suite=suite, rerun_envs=[0])
