#!/usr/bin/env bash
# DAgger with the generator's expert (docs/plantf.md, "DAgger with the generator's
# expert"): trains the streamed small preset with `--dagger` (out/plantf/dagger-sS) for each
# seed given, drives each behind LQR on synth-test14-random and -hard among log agents and
# IDM agents (and behind perfect tracking on -random), and collects the runs into
# docs/results/plantf_closed_loop.csv (planner plantf-small-stream-dagger) and each
# training's log into docs/results/plantf_dagger_sS_log.csv.
#
#     bash scripts/plantf_dagger.sh train 0 1 2   # the trainings (side by side)
#     bash scripts/plantf_dagger.sh eval 0 1 2    # the closed-loop runs, then collect
#
# The streamed runs without DAgger it is compared with are docs/plantf.md's "Results:
# streamed training, 3 seeds" (the same command without --dagger). Finished trainings and
# runs are skipped, so either step resumes where it stopped.
set -euo pipefail
cd "$(dirname "$0")/.."
GAPSIM=${GAPSIM:-target/release/gapsim}
OUT=out/plantf
SUITES=data/suites
LABEL=plantf-small-stream-dagger
step=${1:?usage: plantf_dagger.sh train|eval SEED...}
shift
[ $# -gt 0 ] || { echo "plantf_dagger.sh: give at least one seed" >&2; exit 2; }

train() {
  local pids=() s dir resume
  for s in "$@"; do
    dir=$OUT/dagger-s$s
    if [ -f "$dir/log.csv" ] && [ "$(($(wc -l < "$dir/log.csv") - 1))" -ge 8 ]; then
      continue
    fi
    resume=()
    [ -f "$dir/checkpoint.safetensors" ] && resume=(--resume)
    "$GAPSIM" train-planner --stream --dagger --seed "$s" --torch-threads 1 \
      --stream-threads 1 --out "$dir" "${resume[@]}" >> "$OUT/dagger-s$s.log" 2>&1 &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done
}

evaluate() {
  local specs=() s ckpt e suite file dir
  for s in "$@"; do
    ckpt=$OUT/dagger-s$s/checkpoint.safetensors
    e=$OUT/eval-dagger/s$s
    for run in lqr-random lqr-hard lqr-random-rcls lqr-hard-rcls perfect-random; do
      suite=${run#*-}
      suite=${suite%-rcls}
      file=$SUITES/synth-test14-$suite-seed0-n20.bin
      local args=(--suite "$file" --tracker "${run%%-*}")
      [ "${run%-rcls}" = "$run" ] || args+=(--agents idm)
      dir=$e-$run
      [ -f "$dir/summary.json" ] \
        || "$GAPSIM" simulate --planner "plantf:$ckpt" "${args[@]}" --torch-threads 1 \
          --out "$dir" > /dev/null
      specs+=("$dir:$LABEL:$s")
    done
    cp "$OUT/dagger-s$s/log.csv" "docs/results/plantf_dagger_s${s}_log.csv"
  done
  python3 scripts/collect_closed_loop.py docs/results/plantf_closed_loop.csv "${specs[@]}"
}

case $step in
  train) train "$@" ;;
  eval) evaluate "$@" ;;
  *) echo "plantf_dagger.sh: unknown step '$step' (train or eval)" >&2; exit 2 ;;
esac
