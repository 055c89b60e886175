"""The PPO example runs end to end at a tiny budget."""

import os
import subprocess
import sys
from pathlib import Path

# a hard dependency (requirements-nodeps.txt): a broken install fails here, never skips
import stable_baselines3  # noqa: F401

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "train_ppo.py"


def test_train_ppo_example_runs(tmp_path):
    out = subprocess.run(
        [sys.executable, str(EXAMPLE), "--timesteps", "512", "--num-envs", "4",
         "--n-steps", "64", "--per-type", "1"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
        env={**os.environ, "GAPSIM_DATA": str(tmp_path)},
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "mean episode return" in out.stdout
