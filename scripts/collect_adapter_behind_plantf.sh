#!/usr/bin/env bash
# Collects the runs of docs/rl-adapter.md "Behind the frozen PlanTF" into
# docs/results/adapter_behind_plantf.csv (one row per run; runs not yet there are skipped).
# The runs: `gapsim simulate --suite data/suites/synth-test14-random-seed0-n20.bin
# [--planner plantf:out/plantf/refine20-s2/checkpoint.safetensors] --tracker T
# [--agents idm] --torch-threads 1 --out out/plantf/eval17/NAME`; the hard-* runs on
# data/suites/synth-test14-hard-seed0-n20.bin. The runs behind the later checkpoint
# out/plantf/stream-e16-s1 come from scripts/adapter_behind_plantf.sh (at the end).
set -euo pipefail
cd "$(dirname "$0")/.."
E=out/plantf/eval17
P=plantf-small-refine20-s2
specs=()
add() { [ -f "$1/summary.json" ] && specs+=("$1:$2:$3:$4") || echo "skipped $1 (not run)"; }
add out/plantf/eval-refine/s2-lqr-random "$P" - lqr
add out/plantf/eval-refine/s2-perfect-random "$P" - perfect
add $E/s2-ilqr "$P" - ilqr
add $E/s2-lqr-rcls "$P" - lqr
add $E/s2-ilqr-rcls "$P" - ilqr
add $E/s2-lqr-ri5 "$P-replan5" - lqr
add $E/s2-perfect-ri5 "$P-replan5" - perfect
add $E/s2-adapterlr "$P" 1 rl:paper
for s in 2 3; do add $E/s2-paper-s$s "$P" $s rl:paper; done
for t in perfect lqr ilqr; do add $E/lr-$t log-replay - $t; done
for s in 1 2 3; do add $E/lr-paper-s$s log-replay $s rl:paper; done
for s in 1 2 3; do add $E/s2-consistent-s$s-rcls "$P" $s rl:consistent; done
for v in consistent safe denoise; do
  for s in 1 2 3; do
    add $E/s2-$v-s$s "$P" $s rl:$v
    add $E/lr-$v-s$s log-replay $s rl:$v
  done
done
for v in residual rexpert rexpert-idm; do
  for s in 1 2 3; do
    add $E/s2-$v-s$s "$P" $s rl:$v
    add $E/lr-$v-s$s log-replay $s rl:$v
    add $E/s2-$v-s$s-rcls "$P" $s rl:$v
    add $E/hard-s2-$v-s$s "$P" $s rl:$v
    add $E/hard-s2-$v-s$s-rcls "$P" $s rl:$v
  done
done
# synth-test14-hard (`--suite data/suites/synth-test14-hard-seed0-n20.bin`)
for t in lqr ilqr perfect; do
  add $E/hard-s2-$t "$P" - $t
  add $E/hard-lr-$t log-replay - $t
done
add $E/hard-s2-lqr-rcls "$P" - lqr
add $E/hard-s2-ilqr-rcls "$P" - ilqr
# the dynamic bicycle (`--vehicle-model dynamic`; the planner label says so)
add $E/dyn-s2-lqr "$P-dynamic" - lqr
add $E/dyn-s2-ilqr "$P-dynamic" - ilqr
add $E/dyn-s2-paper-s1 "$P-dynamic" 1 rl:paper
for s in 1 2 3; do add $E/dyn-s2-rexpert-dyn-s$s "$P-dynamic" $s rl:rexpert-dyn; done
# the dynamic bicycle on synth-test14-hard
add $E/dyn-hard-s2-lqr "$P-dynamic" - lqr
add $E/dyn-hard-s2-ilqr "$P-dynamic" - ilqr
for s in 1 2 3; do add $E/dyn-hard-s2-rexpert-dyn-s$s "$P-dynamic" $s rl:rexpert-dyn; done
# behind out/plantf/stream-e16-s1 (`bash scripts/adapter_behind_plantf.sh`, which names
# every run; among IDM agents the runs end in -rcls)
N=out/plantf/eval17-stream-e16-s1
Q=plantf-small-stream-e16-s1
V="residual rexpert rexpert-scratch rsafe-scratch rsafe-wide-scratch rilqr-scratch rsplit-scratch"
for suite in random hard; do
  for r in "" -rcls; do
    for t in lqr ilqr ilqr-lqr; do
      add $N/$t-$suite$r "$Q" - $t
      add $N/$t-dynamic-$suite$r "$Q-dynamic" - $t
    done
    for v in $V; do
      for s in 1 2 3 4 5; do
        add $N/$v-s$s-$suite$r "$Q" $s rl:$v
        add $N/$v-s$s-dynamic-$suite$r "$Q-dynamic" $s rl:$v
      done
    done
  done
  add $N/perfect-$suite "$Q" - perfect
  # the same adapters behind log replay (planner label: log replay, the adapters trained
  # for stream-e16-s1)
  for v in $V; do
    for s in 1 2 3 4 5; do add $N/$v-s$s-logreplay-$suite log-replay-e16s1 $s rl:$v; done
  done
done
python3 scripts/collect_closed_loop.py docs/results/adapter_behind_plantf.csv "${specs[@]}"
