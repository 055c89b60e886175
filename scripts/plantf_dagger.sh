#!/usr/bin/env bash
# DAgger with the generator's expert (docs/plantf.md, "DAgger with the generator's
# expert"): trains the streamed small preset with `--dagger` (out/plantf/dagger-sS) for each
# seed given, drives each behind LQR on synth-test14-random and -hard among log agents and
# IDM agents (and behind perfect tracking on -random), and collects the runs into
# docs/results/plantf_closed_loop.csv (planner plantf-small-stream-dagger) and each
# training's log into docs/results/plantf_dagger_sS_log.csv. The baseline steps do the
# same for the same command without --dagger (out/plantf/nodagger-sS, planner
# plantf-small-stream-nodagger, logs plantf_nodagger_sS_log.csv), so that both arms are
# trained and scored by one version of gapsim.
#
#     bash scripts/plantf_dagger.sh train 0 1 2            # the trainings (side by side)
#     bash scripts/plantf_dagger.sh eval 0 1 2             # the closed-loop runs, then collect
#     bash scripts/plantf_dagger.sh baseline-train 0 1 2   # the same without --dagger
#     bash scripts/plantf_dagger.sh baseline-eval 0 1 2
#
# Finished trainings and runs are skipped, so every step resumes where it stopped.
set -euo pipefail
cd "$(dirname "$0")/.."
GAPSIM=${GAPSIM:-target/release/gapsim}
OUT=out/plantf
SUITES=data/suites
step=${1:?usage: plantf_dagger.sh train|eval|baseline-train|baseline-eval SEED...}
shift
case $step in
  baseline-*) ARM=nodagger; FLAGS=() ;;
  *) ARM=dagger; FLAGS=(--dagger) ;;
esac
LABEL=plantf-small-stream-$ARM
[ $# -gt 0 ] || { echo "plantf_dagger.sh: give at least one seed" >&2; exit 2; }

train() {
  local pids=() s dir resume
  for s in "$@"; do
    dir=$OUT/$ARM-s$s
    if [ -f "$dir/log.csv" ] && [ "$(($(wc -l < "$dir/log.csv") - 1))" -ge 8 ]; then
      continue
    fi
    resume=()
    [ -f "$dir/checkpoint.safetensors" ] && resume=(--resume)
    "$GAPSIM" train-planner --stream "${FLAGS[@]}" --seed "$s" --torch-threads 1 \
      --stream-threads 1 --out "$dir" "${resume[@]}" >> "$OUT/$ARM-s$s.log" 2>&1 &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done
}

evaluate() {
  local specs=() s ckpt e suite file dir
  for s in "$@"; do
    ckpt=$OUT/$ARM-s$s/checkpoint.safetensors
    e=$OUT/eval-$ARM/s$s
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
    cp "$OUT/$ARM-s$s/log.csv" "docs/results/plantf_${ARM}_s${s}_log.csv"
  done
  python3 scripts/collect_closed_loop.py docs/results/plantf_closed_loop.csv "${specs[@]}"
}

case $step in
  train | baseline-train) train "$@" ;;
  eval | baseline-eval) evaluate "$@" ;;
  *) echo "plantf_dagger.sh: unknown step '$step' (train, eval, baseline-train or baseline-eval)" >&2; exit 2 ;;
esac
