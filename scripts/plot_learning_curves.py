#!/usr/bin/env python3
"""Validation minADE and closed-loop NR-CLS against training samples for several
`gapsim train-planner` runs (their log.csv files), one line per run, in one PNG.

    python scripts/plot_learning_curves.py OUT.png LABEL=RUN_DIR [LABEL=RUN_DIR ...]

RUN_DIR holds the run's log.csv (columns samples, val_min_ade, val_nr_cls; epochs without
a closed-loop evaluation leave val_nr_cls empty); a CSV file in its place is read as that
log (the copies in docs/results/, so a committed figure can be redrawn without the run).
The closed-loop panel is drawn only when some run has a closed-loop evaluation
(`train-planner --eval-every N`).
"""

import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(run: Path):
    log = run if run.is_file() else run / "log.csv"
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    ade = [(int(r["samples"]), float(r["val_min_ade"])) for r in rows if r.get("val_min_ade")]
    cls = [(int(r["samples"]), float(r["val_nr_cls"])) for r in rows if r.get("val_nr_cls")]
    return ade, cls


def main() -> None:
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    out = Path(sys.argv[1])
    runs = []
    for spec in sys.argv[2:]:
        label, sep, run = spec.partition("=")
        if not sep:
            sys.exit(f"{spec}: expected LABEL=RUN_DIR")
        runs.append((label, *read(Path(run))))
    closed_loop = any(cls for _, _, cls in runs)
    fig, axes = plt.subplots(1, 2 if closed_loop else 1, figsize=(11 if closed_loop else 6, 4),
                             squeeze=False)
    axes = axes[0]
    a = axes[0]
    for label, ade, _ in runs:
        a.plot([s for s, _ in ade], [v for _, v in ade], marker="o", label=label)
    a.set(xlabel="training samples seen", ylabel="validation minADE [m]", yscale="log",
          title="open loop: validation minADE")
    if closed_loop:
        b = axes[1]
        for label, _, cls in runs:
            b.plot([s for s, _ in cls], [v for _, v in cls], marker="o", label=label)
        b.set(xlabel="training samples seen", ylabel="NR-CLS behind LQR",
              title="closed loop: NR-CLS on validation scenarios", ylim=(0, 100))
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
