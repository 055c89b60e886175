"""gapsim.distributed against a real local Ray cluster (started here, stopped after): the
merged run equals one ``gapsim simulate`` byte for byte, a killed worker's task is retried
with the same result, and a restarted run reuses the shards already written."""

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import gapsim
import pytest
import ray
from gapsim import distributed

FILES = ("scenarios.csv", "summary.json")


@pytest.fixture(scope="module")
def cluster():
    # a test cluster reports nothing to Ray's usage statistics
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        object_store_memory=100 * 1024 * 1024,
        logging_level="warning",
    )
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def suite_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("suite") / "synth-train-1.bin"
    gapsim.generate_suite("synth-train", seed=0, per_type=1).save(path)
    return path


def local_run(suite: Path, out: Path, *args: str) -> None:
    run = subprocess.run(
        [distributed.gapsim_binary(), "simulate", "--suite", str(suite), "--out", str(out), *args],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr


def same_files(a: Path, b: Path) -> None:
    for name in FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.mark.parametrize("agents", ["log", "idm"])
def test_distributed_simulate_equals_one_run(cluster, suite_file, tmp_path, agents):
    local_run(suite_file, tmp_path / "local", "--tracker", "lqr", "--agents", agents)
    summary = distributed.simulate(
        suite_file, tmp_path / "ray", tracker="lqr", agents=agents, shards=3
    )
    same_files(tmp_path / "local", tmp_path / "ray")
    assert summary["scenarios"] == 14 and summary["failed"] == 0
    assert summary["score_kind"] == ("NR-CLS" if agents == "log" else "R-CLS")
    shards = sorted((tmp_path / "ray" / "shards").iterdir())
    assert [s.name for s in shards] == [f"shard-0000{i}-of-00003" for i in range(3)]


def test_checkpoint_files_reach_the_workers(cluster, suite_file, tmp_path):
    # a small RL adapter: its checkpoint is shipped to the workers, and summary.json records
    # the tracker as given here
    ppo = tmp_path / "ppo.json"
    ppo.write_text('{"num_steps": 64, "num_minibatches": 2, "update_epochs": 1, "hidden": [8]}')
    train = subprocess.run(
        [
            *(distributed.gapsim_binary(), "train-adapter", "--suite", str(suite_file)),
            *("--steps", "512", "--num-envs", "4", "--ppo", str(ppo)),
            *("--out", str(tmp_path / "adapter")),
        ],
        capture_output=True,
        text=True,
    )
    assert train.returncode == 0, train.stderr
    tracker = f"rl:{tmp_path / 'adapter' / 'checkpoint.safetensors'}"
    local_run(suite_file, tmp_path / "local", "--tracker", tracker)
    summary = distributed.simulate(suite_file, tmp_path / "ray", tracker=tracker, shards=2)
    assert summary["config"]["tracker"] == tracker
    same_files(tmp_path / "local", tmp_path / "ray")


def processes(matches) -> list[int]:
    """PIDs of the running processes whose argv (a list of bytes) ``matches``."""
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if matches(argv):
            pids.append(int(proc.name))
    return pids


def shard_processes(tag: str) -> list[int]:
    """PIDs of running ``gapsim simulate`` processes of shard ``tag`` (e.g. "0/2")."""
    return processes(lambda argv: b"simulate" in argv and b"--shard" in argv and tag.encode() in argv)


def parent_of(pid: int) -> int:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat.rsplit(")", 1)[1].split()[1])


def test_a_killed_worker_is_retried_with_the_same_result(cluster, suite_file, tmp_path):
    args = dict(planner="pdm-closed", tracker="lqr")
    local_run(suite_file, tmp_path / "local", "--planner", "pdm-closed", "--tracker", "lqr")
    result: dict = {}
    run = threading.Thread(
        target=lambda: result.update(
            distributed.simulate(suite_file, tmp_path / "ray", shards=2, **args)
        )
    )
    run.start()
    killed = None
    deadline = time.monotonic() + 120
    while killed is None and time.monotonic() < deadline and run.is_alive():
        pids = shard_processes("0/2")
        if pids:
            worker = parent_of(pids[0])
            os.kill(worker, signal.SIGKILL)
            os.kill(pids[0], signal.SIGKILL)
            killed = worker
        time.sleep(0.05)
    run.join(timeout=300)
    assert killed is not None, "shard 0's process was never seen running"
    assert not run.is_alive()
    assert result["scenarios"] == 14
    same_files(tmp_path / "local", tmp_path / "ray")


def test_a_restarted_run_reuses_the_shards_written(cluster, suite_file, tmp_path):
    out = tmp_path / "ray"
    first = distributed.simulate(suite_file, out, tracker="perfect", shards=3)
    shards = sorted((out / "shards").iterdir())
    # an interrupted run: shard 1 never arrived, the merged files were never written
    for f in shards[1].iterdir():
        f.unlink()
    shards[1].rmdir()
    for name in FILES:
        (out / name).unlink()
    kept = {s: (s / "shard.json").stat().st_mtime_ns for s in (shards[0], shards[2])}
    again = distributed.simulate(suite_file, out, tracker="perfect", shards=3)
    assert again == first
    for s, mtime in kept.items():
        assert (s / "shard.json").stat().st_mtime_ns == mtime, f"{s.name} was run again"
    assert (shards[1] / "shard.json").is_file()
    local_run(suite_file, tmp_path / "local", "--tracker", "perfect")
    same_files(tmp_path / "local", out)


def test_bad_arguments_are_named(cluster, suite_file, tmp_path):
    with pytest.raises(FileNotFoundError, match="not a file"):
        distributed.simulate(tmp_path / "missing.bin", tmp_path / "out")
    with pytest.raises(ValueError, match="shards: 15, expected 1 to the suite's 14"):
        distributed.simulate(suite_file, tmp_path / "out", shards=15)
    with pytest.raises(FileNotFoundError, match="rl:nowhere.safetensors"):
        distributed.simulate(suite_file, tmp_path / "out", tracker="rl:nowhere.safetensors")
    with pytest.raises(RuntimeError, match="unknown --planner 'oracle'"):
        distributed.simulate(suite_file, tmp_path / "out", planner="oracle", shards=2)


def test_generation_from_one_or_two_workers_is_identical(cluster, tmp_path):
    one = distributed.generate("synth-train", tmp_path / "one", per_type=2, shards=1)
    two = distributed.generate("synth-train", tmp_path / "two", per_type=2, shards=2)
    assert one.name == two.name == "synth-train-seed0-n2.bin"
    assert one.read_bytes() == two.read_bytes()
    local = subprocess.run(
        [
            *(distributed.gapsim_binary(), "generate", "--suite", "synth-train"),
            *("--per-type", "2", "--out", str(tmp_path / "local")),
        ],
        capture_output=True,
        text=True,
    )
    assert local.returncode == 0, local.stderr
    assert (tmp_path / "local" / one.name).read_bytes() == one.read_bytes()
    assert len(gapsim.load_suite(two)) == 28
    # a restart reuses the parts written
    part = sorted((tmp_path / "two" / "parts").iterdir())[0]
    mtime = part.stat().st_mtime_ns
    assert distributed.generate("synth-train", tmp_path / "two", per_type=2, shards=2) == two
    assert part.stat().st_mtime_ns == mtime


PPO = '{"num_steps": 64, "num_minibatches": 2, "update_epochs": 2, "hidden": [8]}'
#: log.csv's wall-clock columns, the only ones that differ between identical runs
TIMING = ("rollout_s", "optimise_s", "steps_per_s")


def training_log(run: Path) -> list[dict[str, str]]:
    rows = (run / "log.csv").read_text().splitlines()
    header = rows[0].split(",")
    return [
        {k: v for k, v in zip(header, row.split(",")) if k not in TIMING} for row in rows[1:]
    ]


def same_training(a: Path, b: Path) -> None:
    """The same log (but for timings) and the same checkpoint tensors, bit for bit."""
    from safetensors.numpy import load_file

    assert training_log(a) == training_log(b)
    ta = load_file(str(a / "checkpoint.safetensors"))
    tb = load_file(str(b / "checkpoint.safetensors"))
    assert sorted(ta) == sorted(tb)
    for name in ta:
        assert (ta[name] == tb[name]).all(), name


def adapter_processes(worker: int) -> list[int]:
    """PIDs of running ``gapsim adapter-worker --worker WORKER`` processes."""
    return processes(
        lambda argv: b"adapter-worker" in argv and argv[argv.index(b"--worker") + 1] == str(worker).encode()
    )


def test_training_with_one_worker_equals_train_adapter(cluster, suite_file, tmp_path):
    (tmp_path / "ppo.json").write_text(PPO)
    args = ["--num-envs", "4", "--steps", "1024", "--ppo", str(tmp_path / "ppo.json")]
    local = subprocess.run(
        [
            *(distributed.gapsim_binary(), "train-adapter", "--suite", str(suite_file)),
            *args,
            *("--out", str(tmp_path / "local")),
        ],
        capture_output=True,
        text=True,
    )
    assert local.returncode == 0, local.stderr
    last = distributed.train_adapter(
        suite_file, tmp_path / "ray", workers=1, num_envs=4, steps=1024, ppo=tmp_path / "ppo.json"
    )
    same_training(tmp_path / "local", tmp_path / "ray")
    assert last["update"] == "3" and last["global_step"] == "1024"
    assert last["env_steps_per_s"] > 0


def test_two_workers_train_deterministically_through_a_killed_worker(cluster, suite_file, tmp_path):
    (tmp_path / "ppo.json").write_text(PPO)
    # 8 updates: the kill after the first leaves the run 7 requests to the new process
    kwargs = dict(workers=2, num_envs=6, steps=8 * 384, ppo=tmp_path / "ppo.json")
    distributed.train_adapter(suite_file, tmp_path / "a", **kwargs)
    # the same run, and worker 1's process killed once it has answered a request: the actor
    # starts a new one and asks again
    result: dict = {}
    run = threading.Thread(
        target=lambda: result.update(distributed.train_adapter(suite_file, tmp_path / "b", **kwargs))
    )
    run.start()
    killed = None
    deadline = time.monotonic() + 120
    while killed is None and time.monotonic() < deadline and run.is_alive():
        pids = adapter_processes(1)
        if pids and (tmp_path / "b" / "parts" / "part-001.bin").is_file():
            os.kill(pids[0], signal.SIGKILL)
            killed = pids[0]
        time.sleep(0.02)
    run.join(timeout=300)
    assert killed is not None, "worker 1's process was never seen running"
    assert result["global_step"] == str(8 * 384)
    same_training(tmp_path / "a", tmp_path / "b")
    # a run stopped after one update and resumed equals the run done in one go
    distributed.train_adapter(suite_file, tmp_path / "c", stop_after=1, **kwargs)
    assert len(training_log(tmp_path / "c")) == 1
    distributed.train_adapter(suite_file, tmp_path / "c", resume=True, **kwargs)
    same_training(tmp_path / "a", tmp_path / "c")
    # and two workers are not one: each draws from its own part of the random stream
    distributed.train_adapter(suite_file, tmp_path / "one", **dict(kwargs, workers=1))
    assert training_log(tmp_path / "one") != training_log(tmp_path / "b")


def test_training_errors_are_named(cluster, suite_file, tmp_path):
    with pytest.raises(ValueError, match="workers: 5, expected 1 to min"):
        distributed.train_adapter(suite_file, tmp_path / "out", workers=5, num_envs=4)
    with pytest.raises(FileNotFoundError, match="plantf:nowhere.safetensors"):
        distributed.train_adapter(suite_file, tmp_path / "out", planner="plantf:nowhere.safetensors")
    with pytest.raises(RuntimeError, match="unknown --preset 'fast'"):
        distributed.train_adapter(suite_file, tmp_path / "out", workers=1, num_envs=4, preset="fast")
