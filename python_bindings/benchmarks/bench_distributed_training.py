"""Env steps per second of adapter training on Ray against one ``gapsim train-adapter``.

    GAPSIM_BIN=target/release/gapsim python python_bindings/benchmarks/bench_distributed_training.py \
        [--suite data/suites/synth-train-seed1-n20.bin] [--planner log-replay] \
        [--num-envs 64] [--updates 4] [--workers 1,2]

Trains ``--updates`` PPO updates (the default preset: 64 steps of every env per update)
once with ``gapsim train-adapter`` (rayon on every core, at nice 15 as Ray's workers run)
and then with ``gapsim.distributed.train_adapter`` on a local Ray cluster for each worker
count (one CPU each), checks that one worker gave the single-process run's log, and prints
for each: env steps/s per update (the learner's clock: collection, transport and the PPO
epochs, the first update left out), env steps/s over the whole call (start-up included),
and the bytes that travel each update (the weights to every worker, a part back from each).
"""

import argparse
import os
import subprocess
import tempfile
import time
from pathlib import Path

import ray
from gapsim import distributed

#: The niceness of Ray's worker processes (Ray's default, `RAY_worker_niceness`).
RAY_WORKER_NICENESS = 15
TIMING = ("rollout_s", "optimise_s", "steps_per_s")


def log(run: Path) -> list[dict[str, str]]:
    rows = (run / "log.csv").read_text().splitlines()
    return [dict(zip(rows[0].split(","), r.split(","))) for r in rows[1:]]


def per_update_rate(run: Path) -> float:
    """Mean env steps/s of the updates after the first (whose time holds start-up work)."""
    rows = log(run)[1:]
    return sum(float(r["steps_per_s"]) for r in rows) / len(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--suite", default="data/suites/synth-train-seed1-n20.bin")
    p.add_argument("--planner", default="log-replay")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--updates", type=int, default=4)
    p.add_argument("--workers", default="1,2")
    a = p.parse_args()
    binary = distributed.gapsim_binary()
    steps = a.updates * a.num_envs * 64
    common = ["--planner", a.planner, "--num-envs", str(a.num_envs), "--steps", str(steps)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        local = Path(tmp) / "local"
        t = time.perf_counter()
        subprocess.run(
            [binary, "train-adapter", "--suite", a.suite, *common, "--out", str(local)],
            check=True,
            capture_output=True,
            preexec_fn=lambda: os.nice(RAY_WORKER_NICENESS - os.nice(0)),
        )
        wall = time.perf_counter() - t
        rows.append(("gapsim train-adapter (one process)", per_update_rate(local), steps / wall, "-"))
        ray.init(num_cpus=max(map(int, a.workers.split(","))), include_dashboard=False, logging_level="warning")
        for workers in map(int, a.workers.split(",")):
            out = Path(tmp) / f"ray-{workers}"
            last = distributed.train_adapter(
                a.suite, out, workers=workers, num_envs=a.num_envs, steps=steps, planner=a.planner
            )
            if workers == 1:
                strip = lambda rs: [{k: v for k, v in r.items() if k not in TIMING} for r in rs]  # noqa: E731
                assert strip(log(out)) == strip(log(local)), "one worker differs from one process"
            weights = (out / "rollout-weights.safetensors").stat().st_size
            parts = [f.stat().st_size for f in sorted((out / "parts").iterdir())]
            shipped = f"{weights / 1e3:.0f} kB out x {workers}, parts {', '.join(f'{b / 1e6:.2f}' for b in parts)} MB back"
            rows.append((f"distributed, {workers} worker(s)", per_update_rate(out), last["env_steps_per_s"], shipped))
        ray.shutdown()
    print(f"{a.suite}, planner {a.planner}, {a.num_envs} envs, {a.updates} updates of {a.num_envs * 64} env steps")
    print("| run | env steps/s per update | env steps/s of the whole call | bytes per update |")
    print("|---|---|---|---|")
    for name, per_update, whole, shipped in rows:
        print(f"| {name} | {per_update:.0f} | {whole:.0f} | {shipped} |")


if __name__ == "__main__":
    main()
