#!/usr/bin/env bash
# The small preset's state ablation of docs/plantf.md ("Results: the small preset"):
# trains state3 (x, y, yaw; MLP), state6 (MLP) and state6 + SDE (the preset) for each
# seed given, drives each behind LQR on synth-test14-random and -hard among log agents
# and IDM agents (the SDE run also open loop, behind perfect tracking and behind the RL
# adapter: the log-replay adapter of docs/rl-adapter.md fine-tuned 81,920 env steps on
# its trajectories, out/abl/adapter-sS), and collects
# the runs into docs/results/plantf_closed_loop.csv (planners plantf-small-state3,
# plantf-small-state6, plantf-small) and each training's log into
# docs/results/plantf_ablation_sS_ARM_log.csv.
#
#     bash scripts/plantf_ablation.sh train 0 1 2   # the trainings (three side by side)
#     bash scripts/plantf_ablation.sh eval 0 1 2    # the closed-loop runs, then collect
#
# Finished trainings and runs are skipped, so either step resumes where it stopped.
set -euo pipefail
cd "$(dirname "$0")/.."
GAPSIM=${GAPSIM:-target/release/gapsim}
OUT=out/abl
SUITES=data/suites
step=${1:?usage: plantf_ablation.sh train|eval SEED...}
shift
[ $# -gt 0 ] || { echo "plantf_ablation.sh: give at least one seed" >&2; exit 2; }

flags() {
  case $1 in
    state3) echo "--state-channel 3 --no-sde" ;;
    state6) echo "--no-sde" ;;
    sde) echo "" ;;
  esac
}
label() { [ "$1" = sde ] && echo plantf-small || echo "plantf-small-$1"; }

train() {
  local pids=()
  for s in "$@"; do
    for arm in state3 state6 sde; do
      local dir=$OUT/$arm-s$s
      if [ -f "$dir/checkpoint.safetensors" ] && [ -f "$dir/log.csv" ] \
        && [ "$(($(wc -l < "$dir/log.csv") - 1))" -ge 8 ]; then
        continue
      fi
      local resume=()
      [ -f "$dir/checkpoint.safetensors" ] && resume=(--resume)
      # shellcheck disable=SC2046
      "$GAPSIM" train-planner $(flags $arm) --seed "$s" --torch-threads 1 --out "$dir" \
        "${resume[@]}" > "$OUT/$arm-s$s.log" 2>&1 &
      pids+=($!)
    done
  done
  for p in "${pids[@]}"; do wait "$p"; done
}

drive() { # NAME TRACKER_LABEL ARGS...: one `gapsim simulate` of the current checkpoint
  # (skipped when its summary exists), and its row for the CSV
  local dir=$e-$1 tracker=$2
  shift 2
  [ -f "$dir/summary.json" ] \
    || "$GAPSIM" simulate --planner "plantf:$ckpt" "$@" --torch-threads 1 --out "$dir" > /dev/null
  specs+=("$dir:$(label $arm):$s${tracker:+:$tracker}")
}

train_adapter() { # the log-replay adapter fine-tuned on the current checkpoint
  adapter=$OUT/adapter-s$s
  [ -f "$adapter/done" ] && return 0
  "$GAPSIM" train-adapter --planner "plantf:$ckpt" \
    --init-from out/study/adapter-kinematic/checkpoint.safetensors --steps 81920 \
    --seed "$s" --out "$adapter" > "$adapter.log" 2>&1
  touch "$adapter/done"
}

evaluate() {
  local specs=() s arm ckpt e adapter suite file
  for s in "$@"; do
    for arm in state3 state6 sde; do
      ckpt=$OUT/$arm-s$s/checkpoint.safetensors
      e=$OUT/eval/$arm-s$s
      [ $arm = sde ] && train_adapter
      for suite in random hard; do
        file=$SUITES/synth-test14-$suite-seed0-n20.bin
        drive "lqr-$suite" "" --suite "$file" --tracker lqr
        drive "lqr-$suite-rcls" "" --suite "$file" --tracker lqr --agents idm
        [ $arm = sde ] || continue
        drive "ols-$suite" "" --suite "$file" --mode open
        drive "adapter-$suite" rl:log-replay-finetuned --suite "$file" \
          --tracker "rl:$adapter/checkpoint.safetensors"
        drive "adapter-$suite-rcls" rl:log-replay-finetuned --suite "$file" \
          --tracker "rl:$adapter/checkpoint.safetensors" --agents idm
      done
      [ $arm = sde ] && drive perfect-random "" \
        --suite $SUITES/synth-test14-random-seed0-n20.bin --tracker perfect
      cp "$OUT/$arm-s$s/log.csv" "docs/results/plantf_ablation_s${s}_${arm}_log.csv"
    done
  done
  python3 scripts/collect_closed_loop.py docs/results/plantf_closed_loop.csv "${specs[@]}"
}

case $step in
  train) train "$@" ;;
  eval) evaluate "$@" ;;
  *) echo "plantf_ablation.sh: unknown step '$step' (train or eval)" >&2; exit 2 ;;
esac
