#!/usr/bin/env bash
# The runs of docs/rl-adapter.md "Behind the frozen PlanTF" behind one PlanTF checkpoint
# (PLANTF, default out/plantf/stream-e16-s1/checkpoint.safetensors, the best one trained
# here: docs/plantf.md "Results: a longer schedule").
#
#     bash scripts/adapter_behind_plantf.sh baselines            # LQR / iLQR / ilqr-lqr / perfect
#     bash scripts/adapter_behind_plantf.sh train residual S...  # behind log replay
#     bash scripts/adapter_behind_plantf.sh finetune VARIANT S...  # e.g. rexpert[-scratch], behind PlanTF
#     bash scripts/adapter_behind_plantf.sh eval VARIANT S...    # both suites, NR and R; log replay
#     VEHICLE=dynamic bash scripts/adapter_behind_plantf.sh eval|baselines ...  # dynamic bicycle
#
# VARIANT's env config is configs/adapter/VARIANT.json (without a -scratch suffix). `train`
# runs 3M env steps behind log replay into out/adapter17/VARIANT-sS; `finetune` runs behind
# PlanTF at replan interval 5 into out/adapter17/VARIANT-NAME-sS (NAME = the checkpoint's
# folder name): 250K steps from residual-sS, or with a -scratch suffix 500K steps from a
# fresh policy (a residual policy's mean action starts near 0: LQR's driving). Every
# closed-loop run goes to out/plantf/eval17-NAME/RUN; finished trainings and runs are
# skipped, so each step resumes where it stopped (a resumed fine-tune passes the same
# --init-from, which train-adapter's run.json records). `bash
# scripts/collect_adapter_behind_plantf.sh` then collects them.
set -euo pipefail
cd "$(dirname "$0")/.."
GAPSIM=${GAPSIM:-target/release/gapsim}
PLANTF=${PLANTF:-out/plantf/stream-e16-s1/checkpoint.safetensors}
NAME=$(basename "$(dirname "$PLANTF")")
EVAL=out/plantf/eval17-$NAME
ADAPTERS=out/adapter17
SUITES=data/suites
# the vehicle model of every closed-loop run (a training's is its env config's); runs on the
# dynamic bicycle are named RUN-dynamic
VEHICLE=${VEHICLE:-kinematic}
step=${1:?usage: adapter_behind_plantf.sh baselines|train|finetune|eval ...}
shift

# simulate RUN TRACKER SUITE [FLAGS...]: one closed-loop run behind PlanTF, skipped when done.
simulate() {
  local run=$1 tracker=$2 suite=$3
  shift 3
  [ -f "$EVAL/$run/summary.json" ] && return 0
  "$GAPSIM" simulate --suite "$SUITES/synth-test14-$suite-seed0-n20.bin" \
    --planner "plantf:$PLANTF" --tracker "$tracker" --vehicle-model "$VEHICLE" \
    --torch-threads 1 "$@" --out "$EVAL/$run" > /dev/null
}

# log_replay RUN TRACKER SUITE: one closed-loop run behind log replay (the paper's
# experiment, where an adapter must stay within 1 NR-CLS of perfect tracking).
log_replay() {
  [ -f "$EVAL/$1/summary.json" ] && return 0
  "$GAPSIM" simulate --suite "$SUITES/synth-test14-$3-seed0-n20.bin" --tracker "$2" \
    --vehicle-model "$VEHICLE" --torch-threads 1 --out "$EVAL/$1" > /dev/null
}

# all_runs PREFIX TRACKER: among log agents and IDM agents on both suites.
all_runs() {
  local prefix=$1 tracker=$2 suite
  [ "$VEHICLE" = kinematic ] || prefix=$prefix-$VEHICLE
  for suite in random hard; do
    simulate "$prefix-$suite" "$tracker" "$suite"
    simulate "$prefix-$suite-rcls" "$tracker" "$suite" --agents idm
  done
}

# checkpoint VARIANT SEED: where the variant's training writes.
checkpoint() {
  case $1 in
    residual) echo "$ADAPTERS/$1-s$2" ;;
    *) echo "$ADAPTERS/$1-$NAME-s$2" ;;
  esac
}

# finished DIR STEPS: the training in DIR has its checkpoint after STEPS env steps (log.csv's
# second column).
finished() {
  [ -f "$1/checkpoint.safetensors" ] && [ -f "$1/log.csv" ] \
    && [ "$(tail -n 1 "$1/log.csv" | cut -d, -f2)" -ge "$2" ] 2> /dev/null
}

case $step in
  baselines)
    all_runs lqr lqr
    all_runs ilqr ilqr
    all_runs ilqr-lqr ilqr-lqr
    if [ "$VEHICLE" = kinematic ]; then
      simulate perfect-random perfect random
      simulate perfect-hard perfect hard
    fi
    ;;
  train | finetune | eval)
    variant=${1:?usage: adapter_behind_plantf.sh $step VARIANT SEED...}
    shift
    config=configs/adapter/${variant%-scratch}.json
    [ -f "$config" ] || { echo "no $config" >&2; exit 2; }
    for s in "$@"; do
      dir=$(checkpoint "$variant" "$s")
      if [ "$step" = eval ]; then
        all_runs "$variant-s$s" "rl:$dir/checkpoint.safetensors"
        if [ "$VEHICLE" = kinematic ]; then
          for suite in random hard; do
            log_replay "$variant-s$s-logreplay-$suite" "rl:$dir/checkpoint.safetensors" "$suite"
          done
        fi
        continue
      fi
      steps=3000000
      init=()
      if [ "$step" = finetune ]; then
        steps=500000
        if [ "${variant%-scratch}" = "$variant" ]; then
          steps=250000
          init=(--init-from "$(checkpoint residual "$s")/checkpoint.safetensors")
        fi
      fi
      finished "$dir" "$steps" && continue
      resume=()
      [ -f "$dir/checkpoint.safetensors" ] && resume=(--resume)
      if [ "$step" = train ]; then
        "$GAPSIM" train-adapter --seed "$s" --env "$config" --steps "$steps" \
          --out "$dir" "${resume[@]}"
      else
        "$GAPSIM" train-adapter --planner "plantf:$PLANTF" --replan-interval 5 \
          --env "$config" "${init[@]}" \
          --num-envs 64 --steps "$steps" --seed "$s" --out "$dir" "${resume[@]}"
      fi
    done
    ;;
  *) echo "adapter_behind_plantf.sh: unknown step '$step'" >&2; exit 2 ;;
esac
