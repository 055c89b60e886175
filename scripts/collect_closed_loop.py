#!/usr/bin/env python3
"""Collects `gapsim simulate --out DIR` runs into one CSV row per run.

    python scripts/collect_closed_loop.py OUT.csv DIR:PLANNER:SEED[:TRACKER] [...]

Each DIR holds a run's summary.json and scenarios.csv; PLANNER is the row's planner label
(e.g. plantf-small-old-code) and SEED its training seed (`-` for a rule-based planner);
TRACKER, when given, replaces the run's --tracker as the row's tracker label (e.g.
rl:consistent for an adapter checkpoint, whose path names no variant).
Columns: planner, tracker, suite, score_kind, seed, score, failed, then the mean of each
metric over the scenarios that ran (from scenarios.csv). Rows already in OUT.csv for the
same (planner, tracker, suite, score_kind, seed) are replaced, others kept.
"""

import csv
import json
import sys
from pathlib import Path

KEY = ("planner", "tracker", "suite", "score_kind", "seed")


def run_row(directory: Path, planner: str, seed: str, tracker: str | None = None) -> dict:
    summary = json.loads((directory / "summary.json").read_text())
    with open(directory / "scenarios.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    ran = [r for r in rows if not r["error"]]
    metrics = [c for c in (rows[0].keys() if rows else []) if c not in ("scenario", "scenario_type", "score", "error")]
    cfg = summary["config"]
    suite = Path(cfg["suite"]).name.split("-seed")[0]
    row = {
        "planner": planner,
        "tracker": tracker or cfg["tracker"],
        "suite": suite,
        "score_kind": summary["score_kind"],
        "seed": seed,
        "score": f"{summary['final_score']:.4f}",
        "failed": summary["failed"],
    }
    for m in metrics:
        row[m] = f"{sum(float(r[m]) for r in ran) / max(len(ran), 1):.4f}"
    return row


def main() -> None:
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    out = Path(sys.argv[1])
    new = []
    for spec in sys.argv[2:]:
        parts = spec.split(":", 3)
        if len(parts) not in (3, 4):
            sys.exit(f"{spec}: expected DIR:PLANNER:SEED or DIR:PLANNER:SEED:TRACKER")
        new.append(run_row(Path(parts[0]), *parts[1:]))
    old = []
    if out.exists():
        with open(out, newline="") as f:
            old = list(csv.DictReader(f))
    keys = {tuple(r[k] for k in KEY) for r in new}
    rows = [r for r in old if tuple(r[k] for k in KEY) not in keys] + new
    columns = list(KEY[:4]) + ["seed", "score", "failed"]
    for r in rows:
        for c in r:
            if c not in columns:
                columns.append(c)
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, restval="")
        w.writeheader()
        w.writerows(rows)
    print(f"{out}: {len(rows)} rows")


if __name__ == "__main__":
    main()
