"""The overhead of gapsim.distributed against one ``gapsim simulate`` on this machine.

    GAPSIM_BIN=target/release/gapsim python python_bindings/benchmarks/bench_distributed.py \
        [--suite data/suites/synth-test14-random-seed0-n20.bin] [--tracker ilqr] [--agents idm]

Runs the suite once with ``gapsim simulate`` (rayon on every core; at nice 15, the
niceness Ray gives its workers, so that other jobs on the machine weigh on both alike) and
then with
gapsim.distributed on a local Ray cluster of ``--workers`` CPUs at each ``--shards`` count,
checks that every run wrote the same scenarios.csv and summary.json, and prints wall time
and scenarios/s of each, with the bytes shipped per task and per shard.
"""

import argparse
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import ray
from gapsim import distributed


#: The niceness of Ray's worker processes (Ray's default, `RAY_worker_niceness`).
RAY_WORKER_NICENESS = 15


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--suite", default="data/suites/synth-test14-random-seed0-n20.bin")
    p.add_argument("--planner", default="log-replay")
    p.add_argument("--tracker", default="ilqr")
    p.add_argument("--agents", default="idm")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--shards", default="2,8,28")
    a = p.parse_args()
    binary = distributed.gapsim_binary()
    suite = Path(a.suite)
    args = ["--planner", a.planner, "--tracker", a.tracker, "--agents", a.agents]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        local = Path(tmp) / "local"
        t = time.perf_counter()
        subprocess.run(
            [binary, "simulate", "--suite", str(suite), "--out", str(local), *args],
            check=True,
            capture_output=True,
            preexec_fn=lambda: os.nice(RAY_WORKER_NICENESS - os.nice(0)),
        )
        wall = time.perf_counter() - t
        n = json.loads((local / "summary.json").read_text())["scenarios"]
        rows.append(("gapsim simulate (rayon, every core, nice 15)", wall, n))
        t = time.perf_counter()
        ray.init(num_cpus=a.workers, include_dashboard=False, logging_level="warning")
        start = time.perf_counter() - t
        for shards in map(int, a.shards.split(",")):
            out = Path(tmp) / f"ray-{shards}"
            t = time.perf_counter()
            distributed.simulate(
                suite, out, planner=a.planner, tracker=a.tracker, agents=a.agents, shards=shards
            )
            wall = time.perf_counter() - t
            for name in ("scenarios.csv", "summary.json"):
                assert (out / name).read_bytes() == (local / name).read_bytes(), name
            shard_bytes = [f.stat().st_size for f in (out / "shards").glob("*/shard.json")]
            rows.append(
                (
                    f"distributed, {a.workers} workers, {shards} shards "
                    f"(shard.json {min(shard_bytes) / 1e3:.0f}-{max(shard_bytes) / 1e3:.0f} kB)",
                    wall,
                    n,
                )
            )
        ray.shutdown()
    print(
        f"{suite} ({n} scenarios), planner {a.planner}, tracker {a.tracker}, agents {a.agents}; "
        f"suite file {suite.stat().st_size / 1e6:.1f} MB (shipped once per node); "
        f"local Ray start {start:.1f} s (not counted); {os.cpu_count()} cores"
    )
    base = rows[0][1]
    for label, wall, count in rows:
        print(f"  {label:<62} {wall:7.2f} s  {count / wall:7.1f} scenarios/s  x{wall / base:.2f}")


if __name__ == "__main__":
    main()
