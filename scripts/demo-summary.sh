#!/usr/bin/env bash
# Prints the imitation gap of nuPlan's controllers on the conformance cases: how far the
# closed-loop ego ends up from the logged (reference) pose, per case and controller, on
# nuPlan's kinematic bicycle and on the dynamic bicycle.
set -euo pipefail
gapsim="$1"; dir="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
printf '\n== tracking error against the log (max over the run) ==\n'
printf '%-28s %-9s %-8s %14s %14s\n' case model ctrl "max pos [m]" "final pos [m]"
for case in "$dir"/*.json; do
  case "$case" in *.expected.json) continue;; esac
  name="$(basename "$case" .json)"
  for model in kinematic dynamic; do
    for ctrl in perfect lqr ilqr; do
      "$gapsim" track "$case" --controller "$ctrl" --vehicle-model "$model" --out "$tmp/r.json"
      python3 - "$case" "$tmp/r.json" "$name" "$model" "$ctrl" <<'PY'
import json, math, sys
case, res, name, model, ctrl = sys.argv[1:]
ref = json.load(open(case))["reference"]
st = json.load(open(res))["states"]
errs = [math.hypot(x - ref["x"][k], y - ref["y"][k]) for k, (x, y) in enumerate(zip(st["x"], st["y"]))]
print(f"{name:<28} {model:<9} {ctrl:<8} {max(errs):14.3f} {errs[-1]:14.3f}")
PY
    done
  done
done
