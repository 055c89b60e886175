#!/usr/bin/env python3
"""Mean and spread over seeds of the rows of a closed-loop CSV (one written by
scripts/collect_closed_loop.py), as a markdown table.

    python scripts/summarize_closed_loop.py docs/results/plantf_closed_loop.csv [PLANNER ...]

One line per (planner, tracker, suite, score_kind): the number of seeds, the mean, the
sample standard deviation (n - 1; "-" for one seed), the lowest and highest score, and the
means of the per-metric columns. Without PLANNER arguments every planner is listed.
"""

import csv
import statistics
import sys
from pathlib import Path

GROUP = ("planner", "tracker", "suite", "score_kind")
SHORT = {
    "no_ego_at_fault_collisions": "collisions",
    "drivable_area_compliance": "drivable",
    "driving_direction_compliance": "direction",
    "ego_is_making_progress": "making progress",
    "ego_progress_along_expert_route": "progress",
    "time_to_collision_within_bound": "TTC",
    "speed_limit_compliance": "speed limit",
    "ego_is_comfortable": "comfort",
}


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    path = Path(sys.argv[1])
    wanted = set(sys.argv[2:])
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if not wanted or r["planner"] in wanted]
    if not rows:
        sys.exit(f"{path}: no rows" + (f" for {', '.join(sorted(wanted))}" if wanted else ""))
    metrics = [c for c in SHORT if c in rows[0]]
    groups: dict = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in GROUP), []).append(r)
    head = ["planner", "tracker", "suite", "score", "seeds", "mean", "std", "min", "max"]
    head += [SHORT[m] for m in metrics]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for key, rs in groups.items():
        scores = [float(r["score"]) for r in rs]
        std = f"{statistics.stdev(scores):.2f}" if len(scores) > 1 else "-"
        cells = list(key) + [
            str(len(scores)),
            f"{statistics.mean(scores):.2f}",
            std,
            f"{min(scores):.2f}",
            f"{max(scores):.2f}",
        ]
        for m in metrics:
            vals = [float(r[m]) for r in rs if r.get(m)]
            cells.append(f"{statistics.mean(vals):.3f}" if vals else "")
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
