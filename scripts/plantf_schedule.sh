#!/usr/bin/env bash
# A longer schedule for the streamed small preset (docs/plantf.md, "A longer schedule"):
# trains `gapsim train-planner --stream --epochs E` (out/plantf/stream-eE-sS) for each seed
# given, drives each behind LQR on synth-test14-random and -hard among log agents and IDM
# agents (and behind perfect tracking on -random), and collects the runs into
# docs/results/plantf_closed_loop.csv (planner plantf-small-stream-eE) and each training's
# log into docs/results/plantf_stream_eE_sS_log.csv. E comes from EPOCHS (default 16);
# the 8-epoch runs of "Results: streamed training" are the comparison.
#
#     EPOCHS=16 bash scripts/plantf_schedule.sh train 0   # the training(s), side by side
#     EPOCHS=16 bash scripts/plantf_schedule.sh eval 0    # the closed-loop runs, then collect
#
# TORCH_THREADS (default 1) sets --torch-threads of each training: 2 for one run alone on
# this 2-core machine. STATE picks the arm of the paper's state ablation on this schedule:
# sde (default: state6 + SDE, the preset), state6 (`--no-sde`, out/plantf/stream-eE-state6-sS,
# planner plantf-small-stream-eE-state6) or state3 (`--state-channel 3 --no-sde`).
# Finished trainings and runs are skipped, so every step resumes where it stopped.
#
#     STATE=state6 TORCH_THREADS=2 EPOCHS=16 bash scripts/plantf_schedule.sh train 0
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/plantf_eval.sh
GAPSIM=${GAPSIM:-target/release/gapsim}
EPOCHS=${EPOCHS:-16}
TORCH_THREADS=${TORCH_THREADS:-1}
OUT=out/plantf
SUITES=data/suites
STATE=${STATE:-sde}
case $STATE in
  sde) ARM=stream-e$EPOCHS STATE_FLAGS=() ;;
  state6) ARM=stream-e$EPOCHS-state6 STATE_FLAGS=(--no-sde) ;;
  state3) ARM=stream-e$EPOCHS-state3 STATE_FLAGS=(--state-channel 3 --no-sde) ;;
  *) echo "plantf_schedule.sh: unknown STATE '$STATE' (sde, state6 or state3)" >&2; exit 2 ;;
esac
LABEL=plantf-small-$ARM
LOG_PREFIX=plantf_${ARM//-/_}
step=${1:?usage: plantf_schedule.sh train|eval SEED...}
shift
[ $# -gt 0 ] || { echo "plantf_schedule.sh: give at least one seed" >&2; exit 2; }

train() {
  TRAIN_FLAGS=(--epochs "$EPOCHS" --eval-every 4 "${STATE_FLAGS[@]}")
  train_streamed "$ARM" "$EPOCHS" "$TORCH_THREADS" "$@"
}

evaluate() {
  evaluate_streamed "$ARM" "$LABEL" "$LOG_PREFIX" "$@"
}

case $step in
  train) train "$@" ;;
  eval) evaluate "$@" ;;
  *) echo "plantf_schedule.sh: unknown step '$step' (train or eval)" >&2; exit 2 ;;
esac
