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
. scripts/plantf_eval.sh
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
  TRAIN_FLAGS=("${FLAGS[@]}")
  train_streamed "$ARM" 8 1 "$@"
}

evaluate() {
  evaluate_streamed "$ARM" "$LABEL" "plantf_$ARM" "$@"
}

case $step in
  train | baseline-train) train "$@" ;;
  eval | baseline-eval) evaluate "$@" ;;
  *) echo "plantf_dagger.sh: unknown step '$step' (train, eval, baseline-train or baseline-eval)" >&2; exit 2 ;;
esac
