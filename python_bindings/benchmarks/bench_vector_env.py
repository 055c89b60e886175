"""Steps per second of gapsim's vector env from Python at num_envs = 1, 64, 1024, beside
the Rust figure (``gapsim bench env --json``) and highway-env's (``highway-fast-v0``)
measured in the same run.

    python python_bindings/benchmarks/bench_vector_env.py [--gapsim target/release/gapsim]

The policy is the Rust bench's: fixed pseudo-random actions in [-0.2, 0.2] (episodes end
by deviation or at their end, so resets are measured), over synth-test14-random (seed 0),
log-replay planner, kinematic bicycle. Python figures are given with ``copy=False``
(zero-copy views) and with the default ``copy=True``. highway-env is a single Python env
(one sub-env of gymnasium's SyncVectorEnv would not be faster).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import time
from pathlib import Path

import gapsim
import numpy as np


def python_figure(suite, n: int, steps: int, copy: bool, repeat: int) -> float:
    env = gapsim.TrackingVectorEnv(num_envs=n, suite=suite, copy=copy)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    batches = max(1, -(-steps // n))
    actions = rng.uniform(-0.2, 0.2, (n, 2)).astype(np.float32)
    for _ in range(min(batches, 400)):  # warm-up, as the Rust bench
        env.step(actions)
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(batches):
            env.step(actions)
        best = min(best, time.perf_counter() - t)
        actions = rng.uniform(-0.2, 0.2, (n, 2)).astype(np.float32)
    env.close()
    return batches * n / best


def rust_figures(binary: Path, suite_file: Path | None, sizes, steps: int) -> dict[int, float]:
    if not binary.is_file():
        return {}
    cmd = [str(binary), "bench", "env", "--json", "--num-envs", ",".join(map(str, sizes)),
           "--steps", str(steps)]
    if suite_file is not None:
        cmd += ["--suite", str(suite_file)]
    # the gapsim binary links libtorch (the adapter): point the loader at the torch wheel's
    env = dict(os.environ)
    spec = importlib.util.find_spec("torch")
    if spec is not None and spec.submodule_search_locations:
        lib = Path(list(spec.submodule_search_locations)[0]) / "lib"
        env["LD_LIBRARY_PATH"] = ":".join(filter(None, [str(lib), env.get("LD_LIBRARY_PATH")]))
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if out.returncode != 0:
        print(f"rust bench failed ({out.returncode}): {out.stderr.strip()[-500:]}")
        return {}
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("{"))
    return {r["num_envs"]: r["steps_per_second"] for r in json.loads(line)["results"]}


def highway_figure(steps: int) -> float | None:
    try:
        import gymnasium
        import highway_env  # noqa: F401
    except ImportError:
        return None
    env = gymnasium.make("highway-fast-v0")
    env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gapsim", type=Path, default=Path("target/release/gapsim"))
    p.add_argument("--suite", default="synth-test14-random",
                   help="suite name or file (also passed to the Rust bench when a file)")
    p.add_argument("--sizes", default="1,64,1024")
    p.add_argument("--steps", type=int, default=200_000, help="env-steps per measurement")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--highway-steps", type=int, default=300)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    suite = gapsim.resolve_suite(args.suite)
    suite_file = Path(args.suite) if Path(args.suite).is_file() else None
    rows = []
    for n in sizes:
        steps = args.steps if n > 1 else min(args.steps, 50_000)
        rows.append({
            "num_envs": n,
            "python_zero_copy": python_figure(suite, n, steps, False, args.repeat),
            "python_copy": python_figure(suite, n, steps, True, args.repeat),
        })
    rust = rust_figures(args.gapsim, suite_file, sizes, args.steps)
    for r in rows:
        r["rust"] = rust.get(r["num_envs"])
    highway = highway_figure(args.highway_steps)
    if args.json:
        print(json.dumps({"suite": suite.name, "scenarios": len(suite), "results": rows,
                          "highway_env_fast_v0": highway}))
        return
    print(f"suite {suite.name} ({len(suite)} scenarios), env-steps per second")
    print(f"{'num_envs':>8} {'python (zero-copy)':>19} {'python (copy)':>14} {'rust':>12}")
    for r in rows:
        rs = f"{r['rust']:12.0f}" if r["rust"] else f"{'n/a':>12}"
        print(f"{r['num_envs']:>8} {r['python_zero_copy']:19.0f} {r['python_copy']:14.0f} {rs}")
    if highway is None:
        print("highway-env: not installed (pip install highway-env==1.12.1), skipped")
    else:
        print(f"highway-env highway-fast-v0 (one Python env): {highway:.0f} steps/s")


if __name__ == "__main__":
    main()
