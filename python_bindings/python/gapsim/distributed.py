"""gapsim on a Ray cluster: ``python -m gapsim.distributed simulate|generate|train-adapter``.

The suite is split into ``shards`` contiguous parts. Each part is one Ray task that runs
``gapsim simulate --shard I/N`` (the Rust simulator, so every planner and tracker the
command line takes works, PlanTF and RL adapters included; the task waits on the process,
so the GIL is free) and returns the shard's ``shard.json``; the driver writes each shard
atomically into ``OUT/shards/`` as it arrives, then ``gapsim merge-shards`` writes
``OUT/scenarios.csv`` and ``OUT/summary.json``, byte for byte what ``gapsim simulate``
writes for the same suite on one machine.

- The suite file and the planner's and tracker's checkpoint files are read once by the
  driver and shipped through Ray's object store: workers need the ``gapsim`` binary
  (``GAPSIM_BIN`` or ``gapsim`` on ``PATH``) and the Python package, not the files.
- A task whose worker dies is retried (``max_retries``); a scenario that fails is an
  error row, as in ``gapsim simulate``; a run restarted with the same ``out`` reuses the
  shards already written.

Scenario generation (``generate``) runs the same way, by seed ranges. Adapter training
(``train-adapter``) keeps one Ray actor per rollout worker, each a ``gapsim adapter-worker``
process with its Rust envs and its copy of the policy; the PPO update runs on the driver in
``gapsim train-adapter --external-rollouts`` (the native tch PPO), and the weights go to the
actors through the object store every update.

Ray is an optional dependency: ``pip install ./python_bindings[ray]``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: Planner and tracker spec prefixes whose path is a file the workers need.
_FILE_SPECS = ("plantf:", "torchscript:", "rl:")


def gapsim_binary(binary: str | os.PathLike[str] | None = None) -> str:
    """The ``gapsim`` command line: ``binary``, else ``$GAPSIM_BIN``, else ``gapsim`` on
    ``PATH``."""
    candidate = binary or os.environ.get("GAPSIM_BIN") or shutil.which("gapsim")
    if not candidate or not Path(candidate).is_file():
        raise FileNotFoundError(
            f"the gapsim binary was not found (got {candidate!r}): build it with "
            "`make build` and set GAPSIM_BIN=target/release/gapsim or put it on PATH"
        )
    return str(candidate)


def _ray() -> Any:
    try:
        import ray
    except ImportError as e:  # pragma: no cover - the project's venv has ray
        raise ImportError(
            "gapsim.distributed needs Ray: pip install ./python_bindings[ray]"
        ) from e
    return ray


def _suite_file(suite: str | os.PathLike[str]) -> Path:
    """The suite argument as an existing file's path."""
    path = Path(suite)
    if not path.is_file():
        raise FileNotFoundError(f"suite {path}: not a file (a suite .bin or a scenario JSON)")
    return path


def _spec_file(spec: str) -> bytes | None:
    """The bytes of the checkpoint file behind a ``plantf:``/``torchscript:``/``rl:``
    spec, for the workers to read a copy; ``None`` for a spec without a file."""
    prefix = next((p for p in _FILE_SPECS if spec.startswith(p)), None)
    if prefix is None:
        return None
    path = Path(spec[len(prefix) :])
    if not path.is_file():
        raise FileNotFoundError(f"{spec}: {path} is not a file")
    return path.read_bytes()


def _materialise(blob: bytes, suffix: str) -> str:
    """Writes ``blob`` once per node (by content hash) and returns its path."""
    digest = hashlib.sha256(blob).hexdigest()[:24]
    folder = Path(tempfile.gettempdir()) / "gapsim-distributed"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{digest}{suffix}"
    if not path.is_file():
        fd, tmp = tempfile.mkstemp(dir=folder)
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    return str(path)


def _run_shard(
    binary: str,
    suite: bytes,
    suite_suffix: str,
    files: dict[str, bytes],
    args: list[str],
    shard: int,
    shards: int,
) -> bytes:
    """One shard: ``gapsim simulate --shard shard/shards`` on this node; its shard.json."""
    suite_path = _materialise(suite, suite_suffix)
    local = {spec: _materialise(blob, Path(spec).suffix) for spec, blob in files.items()}
    argv = [binary, "simulate", "--suite", suite_path]
    for flag, value in zip(args[::2], args[1::2]):
        if flag in ("--planner", "--tracker") and value in local:
            prefix = next(p for p in _FILE_SPECS if value.startswith(p))
            value = prefix + local[value]
        argv += [flag, value]
    with tempfile.TemporaryDirectory(prefix="gapsim-shard-") as out:
        argv += ["--shard", f"{shard}/{shards}", "--out", out]
        run = subprocess.run(argv, capture_output=True, text=True, check=False)
        if run.returncode != 0:
            raise RuntimeError(
                f"shard {shard}/{shards}: gapsim simulate failed ({run.returncode}): "
                f"{run.stderr.strip()[-2000:]}"
            )
        return (Path(out) / "shard.json").read_bytes()


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _shard_dir(out: Path, shard: int, shards: int) -> Path:
    return out / "shards" / f"shard-{shard:05d}-of-{shards:05d}"


def simulate(
    suite: str | os.PathLike[str],
    out: str | os.PathLike[str],
    planner: str = "log-replay",
    tracker: str = "lqr",
    vehicle_model: str = "kinematic",
    agents: str = "log",
    mode: str = "closed",
    replan_interval: int = 1,
    torch_threads: int | None = None,
    shards: int | None = None,
    address: str | None = None,
    max_retries: int = 3,
    binary: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Runs ``gapsim simulate`` of the suite file ``suite`` as ``shards`` Ray tasks
    (default: the cluster's CPUs, at most the suite's scenarios) and writes the merged
    scenarios.csv, summary.json and timing.json into ``out``; returns the summary.

    ``address``: the Ray cluster (``"auto"``, ``"HOST:PORT"``); ``None`` uses the Ray
    session already started in this process, else starts a local one. The other
    arguments are ``gapsim simulate``'s.
    """
    ray = _ray()
    binary = gapsim_binary(binary)
    suite_path = _suite_file(suite)
    out = Path(out)
    # the workers read copies of the files: record the names given here, as one local
    # `gapsim simulate` of the same arguments records them
    args = [
        *("--recorded-suite", str(suite)),
        *("--recorded-planner", planner),
        *("--recorded-tracker", tracker),
        *("--planner", planner),
        *("--tracker", tracker),
        *("--vehicle-model", vehicle_model),
        *("--agents", agents),
        *("--mode", mode),
        *("--replan-interval", str(replan_interval)),
    ]
    if torch_threads is not None:
        args += ["--torch-threads", str(torch_threads)]
    files = {spec: blob for spec in (planner, tracker) if (blob := _spec_file(spec)) is not None}

    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, logging_level="warning")
    if shards is None:
        shards = max(1, int(ray.cluster_resources().get("CPU", 1)))
    count = _count_scenarios(suite_path)
    if not 1 <= shards <= count:
        raise ValueError(f"shards: {shards}, expected 1 to the suite's {count} scenarios")

    todo = [i for i in range(shards) if not (_shard_dir(out, i, shards) / "shard.json").is_file()]
    if todo:
        suite_ref = ray.put(suite_path.read_bytes())
        files_ref = ray.put(files)
        task = ray.remote(num_cpus=1, max_retries=max_retries)(_run_shard)
        pending = {
            task.remote(binary, suite_ref, suite_path.suffix, files_ref, args, i, shards): i
            for i in todo
        }
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            i = pending.pop(done[0])
            _write_atomic(_shard_dir(out, i, shards) / "shard.json", ray.get(done[0]))
    dirs = [str(_shard_dir(out, i, shards)) for i in range(shards)]
    merge = subprocess.run(
        [binary, "merge-shards", *dirs, "--out", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    if merge.returncode != 0:
        raise RuntimeError(f"gapsim merge-shards failed: {merge.stderr.strip()}")
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return summary


def _generate_part(
    binary: str, name: str, seed: int, per_type: int | None, shard: int, shards: int
) -> tuple[str, bytes]:
    """One part: ``gapsim generate --shard shard/shards`` on this node; (file name, bytes)."""
    with tempfile.TemporaryDirectory(prefix="gapsim-part-") as out:
        argv = [binary, "generate", "--suite", name, "--seed", str(seed), "--out", out]
        if per_type is not None:
            argv += ["--per-type", str(per_type)]
        argv += ["--shard", f"{shard}/{shards}"]
        run = subprocess.run(argv, capture_output=True, text=True, check=False)
        if run.returncode != 0:
            raise RuntimeError(
                f"part {shard}/{shards}: gapsim generate failed ({run.returncode}): "
                f"{run.stderr.strip()[-2000:]}"
            )
        (part,) = Path(out).glob("*.bin")
        return part.name, part.read_bytes()


def generate(
    name: str,
    out: str | os.PathLike[str],
    per_type: int | None = None,
    seed: int = 0,
    shards: int | None = None,
    address: str | None = None,
    max_retries: int = 3,
    binary: str | os.PathLike[str] | None = None,
) -> Path:
    """Generates the suite ``name`` (``per_type`` sizes synth-train) as ``shards`` Ray
    tasks, each a contiguous part (``gapsim generate --shard I/N``), written into
    ``out/parts/`` as they arrive (a restart reuses them) and joined by ``gapsim
    merge-suites`` into ``out/NAME-seedS-nP.bin``: the file one ``gapsim generate``
    writes, byte for byte, whatever the number of shards. Returns its path."""
    ray = _ray()
    binary = gapsim_binary(binary)
    out = Path(out)
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, logging_level="warning")
    if shards is None:
        shards = max(1, int(ray.cluster_resources().get("CPU", 1)))
    if shards < 1:
        raise ValueError(f"shards: {shards}, expected at least 1")
    parts_dir = out / "parts"
    suffix = f".shard-{{}}-of-{shards}.bin"
    done = {p.name for p in parts_dir.glob(f"*.shard-*-of-{shards}.bin")} if parts_dir.is_dir() else set()
    todo = [i for i in range(shards) if not any(n.endswith(suffix.format(i)) for n in done)]
    task = ray.remote(num_cpus=1, max_retries=max_retries)(_generate_part)
    pending = {task.remote(binary, name, seed, per_type, i, shards): i for i in todo}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        pending.pop(ready[0])
        part_name, blob = ray.get(ready[0])
        _write_atomic(parts_dir / part_name, blob)
    parts = sorted(parts_dir.glob(f"*.shard-*-of-{shards}.bin"))
    stems = {p.name.rsplit(".shard-", 1)[0] for p in parts}
    if len(stems) != 1 or len(parts) != shards:
        raise RuntimeError(f"{parts_dir}: expected the {shards} parts of one suite, found {[p.name for p in parts]}")
    target = out / f"{stems.pop()}.bin"
    merge = subprocess.run(
        [binary, "merge-suites", *map(str, parts), "--out", str(target)],
        capture_output=True,
        text=True,
        check=False,
    )
    if merge.returncode != 0:
        raise RuntimeError(f"gapsim merge-suites failed: {merge.stderr.strip()}")
    return target


class _RolloutWorker:
    """A Ray actor's body: one ``gapsim adapter-worker`` process with its envs, kept for
    the whole run, that answers one request per update. A process killed by a signal is
    started again and asked again (its part depends only on the weights and the worker)."""

    def __init__(
        self,
        binary: str,
        run_json: bytes,
        suite: bytes,
        suite_suffix: str,
        planner: str,
        planner_file: bytes | None,
        worker: int,
        num_envs: int,
    ) -> None:
        self._dir = Path(tempfile.mkdtemp(prefix=f"gapsim-worker-{worker}-"))
        self._argv = [
            *(binary, "adapter-worker", "--run", _materialise(run_json, ".json")),
            *("--suite", _materialise(suite, suite_suffix)),
            *("--worker", str(worker), "--num-envs", str(num_envs)),
        ]
        if planner_file is not None:
            prefix = next(p for p in _FILE_SPECS if planner.startswith(p))
            self._argv += ["--planner", prefix + _materialise(planner_file, Path(planner).suffix)]
        self._worker = worker
        self._start()

    def _start(self) -> None:
        self._log = open(self._dir / "stderr.log", "w+b")  # noqa: SIM115 - the process's stderr
        # one thread per process: the actor holds one CPU of the cluster
        env = dict(os.environ, RAYON_NUM_THREADS=os.environ.get("RAYON_NUM_THREADS", "1"))
        self._process = subprocess.Popen(
            self._argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, env=env, text=True
        )

    def _ask(self, request: dict[str, str]) -> dict[str, Any] | None:
        """The process's reply, or None when it has exited."""
        assert self._process.stdin is not None and self._process.stdout is not None
        try:
            self._process.stdin.write(json.dumps(request) + "\n")
            self._process.stdin.flush()
        except BrokenPipeError:
            return None
        line = self._process.stdout.readline()
        return json.loads(line) if line else None

    def rollout(self, weights: bytes) -> bytes:
        """The worker's part of the update whose state ``weights`` holds (bytes)."""
        weights_path = self._dir / "weights.safetensors"
        part_path = self._dir / "part.bin"
        _write_atomic(weights_path, weights)
        request = {"weights": str(weights_path), "out": str(part_path)}
        reply = self._ask(request)
        if reply is None and self._process.wait() < 0:
            self._start()
            reply = self._ask(request)
        if reply is None:
            self._log.seek(0)
            tail = self._log.read().decode(errors="replace").strip()[-2000:]
            raise RuntimeError(
                f"rollout worker {self._worker}: gapsim adapter-worker exited ({self._process.wait()}): {tail}"
            )
        if "error" in reply:
            raise RuntimeError(reply["error"])
        return part_path.read_bytes()


def train_adapter(
    suite: str | os.PathLike[str],
    out: str | os.PathLike[str],
    workers: int | None = None,
    num_envs: int = 128,
    planner: str = "log-replay",
    replan_interval: int = 1,
    vehicle_model: str = "kinematic",
    agents: str = "log",
    preset: str = "default",
    steps: int | None = None,
    seed: int = 1,
    ppo: str | os.PathLike[str] | None = None,
    env: str | os.PathLike[str] | None = None,
    init_from: str | os.PathLike[str] | None = None,
    checkpoint_every: int = 10,
    resume: bool = False,
    stop_after: int | None = None,
    address: str | None = None,
    max_restarts: int = 3,
    binary: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Trains the RL adapter with PPO whose rollouts ``workers`` Ray actors collect
    (default: the cluster's CPUs), ``num_envs`` envs split among them.

    Each actor keeps one ``gapsim adapter-worker`` process (the Rust envs, the frozen
    planner and its copy of the policy) for the whole run; the update runs on the driver in
    ``gapsim train-adapter --external-rollouts`` (the native tch PPO), which writes ``out``
    as ``gapsim train-adapter`` does (checkpoint, log.csv, run.json; ``resume`` continues
    it, ``stop_after`` stops after that many updates with a checkpoint). Every update the run's state is broadcast through the object store and each
    worker returns its part. A run is a function of the seed and of how the envs are split
    among the workers; one worker gives exactly ``gapsim train-adapter``'s run. An actor
    that dies is restarted and its part collected again, with the same result.

    Returns the run's last log.csv row as a dict (strings), with ``env_steps_per_s``: the
    env steps of this call over its wall-clock time on the driver (start-up included).
    """
    ray = _ray()
    binary = gapsim_binary(binary)
    suite_path = _suite_file(suite)
    out = Path(out)
    planner_file = _spec_file(planner)
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, logging_level="warning")
    if workers is None:
        workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
    if not 1 <= workers <= min(256, num_envs):
        raise ValueError(f"workers: {workers}, expected 1 to min(256, num_envs = {num_envs})")
    split = [num_envs // workers + (i < num_envs % workers) for i in range(workers)]

    argv = [
        *(binary, "train-adapter", "--suite", str(suite_path), "--planner", planner),
        *("--replan-interval", str(replan_interval), "--vehicle-model", vehicle_model),
        *("--agents", agents, "--preset", preset, "--seed", str(seed)),
        *("--num-envs", str(num_envs), "--checkpoint-every", str(checkpoint_every)),
        *("--out", str(out), "--external-rollouts"),
    ]
    optional = {"--steps": steps, "--ppo": ppo, "--env": env, "--init-from": init_from, "--stop-after": stop_after}
    for flag, value in optional.items():
        if value is not None:
            argv += [flag, str(value)]
    if resume:
        argv.append("--resume")
    start = time.monotonic()
    learner = subprocess.Popen(
        argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert learner.stdin is not None and learner.stdout is not None
    # the learner's stderr (its progress and messages) goes on to ours; its tail names a failure
    tail: list[str] = []

    def forward(stream: Any) -> None:
        for text in stream:
            sys.stderr.write(text)
            tail.append(text)
            del tail[:-20]

    forwarder = threading.Thread(target=forward, args=(learner.stderr,), daemon=True)
    forwarder.start()
    actors: list[Any] = []
    served = 0
    try:
        for line in learner.stdout:
            request = json.loads(line)
            if not actors:
                actor = ray.remote(num_cpus=1, max_restarts=max_restarts, max_task_retries=max_restarts)(
                    _RolloutWorker
                )
                run_json = ray.put((out / "run.json").read_bytes())
                suite_ref = ray.put(suite_path.read_bytes())
                actors = [
                    actor.remote(binary, run_json, suite_ref, suite_path.suffix, planner, planner_file, i, n)
                    for i, n in enumerate(split)
                ]
            weights = ray.put(Path(request["weights"]).read_bytes())
            parts = ray.get([a.rollout.remote(weights) for a in actors])
            paths = []
            for i, part in enumerate(parts):
                path = out / "parts" / f"part-{i:03d}.bin"
                _write_atomic(path, part)
                paths.append(str(path))
            served += 1
            learner.stdin.write(json.dumps({"parts": paths}) + "\n")
            learner.stdin.flush()
    finally:
        # closing stdin stops the learner with a checkpoint if it is still waiting
        learner.stdin.close()
        code = learner.wait()
        forwarder.join(timeout=10)
        for a in actors:
            ray.kill(a)
    if code != 0:
        raise RuntimeError(f"gapsim train-adapter --external-rollouts failed ({code}): {''.join(tail).strip()}")
    rows = (out / "log.csv").read_text().splitlines()
    last = dict(zip(rows[0].split(","), rows[-1].split(",")))
    num_steps = json.loads((out / "run.json").read_text())["ppo"]["num_steps"]
    last["env_steps_per_s"] = served * num_envs * num_steps / (time.monotonic() - start)
    return last


def _count_scenarios(suite: Path) -> int:
    """The number of scenarios in a suite file (a scenario JSON holds one)."""
    with open(suite, "rb") as f:
        if f.read(8) != b"GAPSUITE":
            return 1
    from gapsim import load_suite

    return len(load_suite(suite))


def _cluster_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every ``python -m gapsim.distributed`` command takes."""
    parser.add_argument("--shards", type=int, help="default: the cluster's CPUs")
    parser.add_argument("--address", help="Ray cluster address (auto, HOST:PORT); default: a local one")
    parser.add_argument("--max-retries", type=int, default=3)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gapsim.distributed simulate|generate|train-adapter ...``."""
    parser = argparse.ArgumentParser(prog="python -m gapsim.distributed", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run a suite as shards on Ray and merge them")
    sim.add_argument("--suite", required=True, help="suite file (.bin) or scenario JSON")
    sim.add_argument("--out", required=True, help="output folder (reused shards are kept)")
    sim.add_argument("--planner", default="log-replay")
    sim.add_argument("--tracker", default="lqr")
    sim.add_argument("--vehicle-model", default="kinematic")
    sim.add_argument("--agents", default="log")
    sim.add_argument("--mode", default="closed")
    sim.add_argument("--replan-interval", type=int, default=1)
    sim.add_argument("--torch-threads", type=int)
    _cluster_arguments(sim)
    gen = sub.add_parser("generate", help="generate a suite in parts on Ray and join them")
    gen.add_argument("--suite", required=True, help="synth-train, synth-val14, synth-test14-random")
    gen.add_argument("--out", required=True, help="output folder (reused parts are kept)")
    gen.add_argument("--per-type", type=int, help="scenarios per type for synth-train")
    gen.add_argument("--seed", type=int, default=0)
    _cluster_arguments(gen)
    tr = sub.add_parser("train-adapter", help="PPO for the RL adapter with rollouts collected by Ray actors")
    tr.add_argument("--suite", required=True, help="training suite file (.bin)")
    tr.add_argument("--out", required=True, help="output folder, as gapsim train-adapter's")
    tr.add_argument("--workers", type=int, help="rollout actors; default: the cluster's CPUs")
    tr.add_argument("--num-envs", type=int, default=128, help="envs of all workers together")
    tr.add_argument("--planner", default="log-replay")
    tr.add_argument("--replan-interval", type=int, default=1)
    tr.add_argument("--vehicle-model", default="kinematic")
    tr.add_argument("--agents", default="log")
    tr.add_argument("--preset", default="default")
    tr.add_argument("--steps", type=int)
    tr.add_argument("--seed", type=int, default=1)
    tr.add_argument("--ppo", help="PPO config JSON, as gapsim train-adapter --ppo")
    tr.add_argument("--env", help="env config JSON, as gapsim train-adapter --env")
    tr.add_argument("--init-from", help="adapter checkpoint to fine-tune")
    tr.add_argument("--checkpoint-every", type=int, default=10)
    tr.add_argument("--resume", action="store_true")
    tr.add_argument("--stop-after", type=int)
    tr.add_argument("--address", help="Ray cluster address (auto, HOST:PORT); default: a local one")
    tr.add_argument("--max-restarts", type=int, default=3)
    a = parser.parse_args(argv)
    if a.command == "train-adapter":
        # the options are named as train_adapter's parameters
        last = train_adapter(**{k: v for k, v in vars(a).items() if k != "command"})
        print(
            f"update {last['update']}: {last['global_step']} env steps, "
            f"{last['env_steps_per_s']:.0f} env steps/s over this run; wrote {a.out}"
        )
        return 0
    if a.command == "generate":
        path = generate(
            a.suite,
            a.out,
            per_type=a.per_type,
            seed=a.seed,
            shards=a.shards,
            address=a.address,
            max_retries=a.max_retries,
        )
        print(f"wrote {path}")
        return 0
    summary = simulate(
        a.suite,
        a.out,
        planner=a.planner,
        tracker=a.tracker,
        vehicle_model=a.vehicle_model,
        agents=a.agents,
        mode=a.mode,
        replan_interval=a.replan_interval,
        torch_threads=a.torch_threads,
        shards=a.shards,
        address=a.address,
        max_retries=a.max_retries,
    )
    print(
        f"{summary['config']['suite']}: {summary['scenarios']} scenarios, "
        f"{summary['score_kind']} {summary['final_score']:.2f} ({summary['failed']} failed); "
        f"wrote {a.out}/scenarios.csv and summary.json"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
