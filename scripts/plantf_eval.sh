# Sourced by scripts/plantf_dagger.sh and scripts/plantf_schedule.sh: streamed PlanTF
# trainings side by side, their closed-loop runs and their collection.
#
#     train_streamed ARM EPOCHS TORCH_THREADS SEED...
#
# Trains `gapsim train-planner --stream "${TRAIN_FLAGS[@]}" --seed S` into out/plantf/ARM-sS
# for each seed at once (log out/plantf/ARM-sS.log), resuming a stopped run and skipping a
# run whose log.csv has EPOCHS epochs.
train_streamed() {
  local arm=$1 epochs=$2 threads=$3
  shift 3
  local pids=() s dir resume
  mkdir -p "$OUT"
  for s in "$@"; do
    dir=$OUT/$arm-s$s
    if [ -f "$dir/log.csv" ] && [ "$(($(wc -l < "$dir/log.csv") - 1))" -ge "$epochs" ]; then
      continue
    fi
    resume=()
    [ -f "$dir/checkpoint.safetensors" ] && resume=(--resume)
    "$GAPSIM" train-planner --stream "${TRAIN_FLAGS[@]}" --seed "$s" --torch-threads "$threads" \
      --stream-threads 1 --out "$dir" "${resume[@]}" >> "$OUT/$arm-s$s.log" 2>&1 &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done
}

#
#     evaluate_streamed ARM LABEL LOG_PREFIX SEED...
#
# For each seed, the checkpoint out/plantf/ARM-sS drives behind LQR on synth-test14-random
# and -hard among log agents and IDM agents, and behind perfect tracking on -random
# (`gapsim simulate` into out/plantf/eval-ARM/sS-RUN, skipped where its summary exists);
# its log.csv is copied to docs/results/LOG_PREFIX_sS_log.csv, and every run goes into
# docs/results/plantf_closed_loop.csv as planner LABEL. Needs GAPSIM, OUT and SUITES.
evaluate_streamed() {
  local arm=$1 label=$2 log_prefix=$3
  shift 3
  local specs=() s ckpt e run suite file dir
  for s in "$@"; do
    ckpt=$OUT/$arm-s$s/checkpoint.safetensors
    e=$OUT/eval-$arm/s$s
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
      specs+=("$dir:$label:$s")
    done
    cp "$OUT/$arm-s$s/log.csv" "docs/results/${log_prefix}_s${s}_log.csv"
  done
  python3 scripts/collect_closed_loop.py docs/results/plantf_closed_loop.csv "${specs[@]}"
}
