#!/usr/bin/env python3
"""How far a planner's first plan (made at iteration 0, from the logged history) lies from
the expert, per scenario type: the open-loop part of a closed-loop failure, which no
tracker can repair.

    python scripts/first_plan_errors.py RECORD_DIR [RECORD_DIR ...]

RECORD_DIR is a `gapsim simulate --record DIR` folder (one replay JSON per scenario; the
replay keeps every plan at 0.5 s spacing). For each scenario the plan's poses at 0.5, 1
and 2 s are compared with the logged expert at the same times, in the expert's frame at
that time: the lateral error (positive to the left) and the along-track error. The table
gives per scenario type the mean absolute lateral error at each horizon and the mean
absolute along-track error at 2 s [m]; with several folders, one block per folder.
"""

import glob
import json
import math
import os
import sys
from collections import defaultdict

HORIZONS_S = (0.5, 1.0, 2.0)


def first_plan_errors(replay):
    """(lateral errors at HORIZONS_S, along-track error at the last) of plan 0, or None."""
    plans = replay.get("plans") or []
    expert = replay["expert"]
    if not plans:
        return None
    plan = plans[0]
    dt = replay["dt_s"]
    frames = len(expert["x"])
    lateral = []
    along = None
    for h in HORIZONS_S:
        j = round(h / 0.5)
        k = round(h / dt)
        if j >= len(plan) or k >= frames:
            return None
        x, y = plan[j][0], plan[j][1]
        ex, ey, eh = expert["x"][k], expert["y"][k], expert["heading"][k]
        dx, dy = x - ex, y - ey
        lateral.append(-math.sin(eh) * dx + math.cos(eh) * dy)
        along = math.cos(eh) * dx + math.sin(eh) * dy
    return lateral, along


def table(folder):
    """Rows (type, count, mean |lateral| per horizon, mean |along| at the last horizon)."""
    files = sorted(glob.glob(os.path.join(folder, "*.json")))
    if not files:
        sys.exit(f"first_plan_errors.py: no replay JSON in '{folder}' (a simulate --record folder)")
    per_type = defaultdict(list)
    for f in files:
        with open(f) as fh:
            replay = json.load(fh)
        if replay.get("format") != "gapsim-replay/1":
            sys.exit(f"first_plan_errors.py: '{f}' is not a gapsim replay (format gapsim-replay/1)")
        e = first_plan_errors(replay)
        if e is not None:
            per_type[replay["scenario_type"]].append(e)
    rows = []
    for t, es in sorted(per_type.items()):
        n = len(es)
        lat = [sum(abs(e[0][i]) for e in es) / n for i in range(len(HORIZONS_S))]
        rows.append((t, n, lat, sum(abs(e[1]) for e in es) / n))
    return rows


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for folder in sys.argv[1:]:
        rows = table(folder)
        print(f"{folder}: the first plan against the expert, mean absolute error [m]")
        head = " | ".join(f"lateral {h:g} s" for h in HORIZONS_S)
        print(f"| scenario type | n | {head} | along {HORIZONS_S[-1]:g} s |")
        print("|---|---|" + "---|" * (len(HORIZONS_S) + 1))
        all_lat = [0.0] * len(HORIZONS_S)
        total = 0
        for t, n, lat, along in sorted(rows, key=lambda r: -r[2][0]):
            cells = " | ".join(f"{v:.2f}" for v in lat)
            print(f"| {t} | {n} | {cells} | {along:.2f} |")
            total += n
            for i, v in enumerate(lat):
                all_lat[i] += v * n
        cells = " | ".join(f"{v / total:.2f}" for v in all_lat)
        print(f"| all | {total} | {cells} | |")
        print()


if __name__ == "__main__":
    main()
