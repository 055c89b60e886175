# gapsim: the two commands of the README.
#   make demo   the main job: conformance, suites, closed loop, the RL adapter and the imitation gap
#   make test   every test, after formatting and lint checks
# Both bootstrap the project's Python environment (.venv/, pinned in requirements.txt)
# and point tch/torch-sys at the libtorch that the torch wheel carries.

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c

VENV := $(CURDIR)/.venv
SHARED ?= $(abspath $(CURDIR)/../shared)
GAPSIM := $(CURDIR)/target/release/gapsim

# libtorch from the venv's torch wheel (used by the tch crates; harmless for the others).
# (a shell lookup, not $(wildcard): make caches directory listings, and the venv may be
# created by this very run)
TORCH_LIB = $(shell ls -d $(VENV)/lib/python3*/site-packages/torch/lib 2>/dev/null | head -n 1)
export LIBTORCH_USE_PYTORCH := 1
export PATH := $(VENV)/bin:$(PATH)
ORIG_LD_LIBRARY_PATH := $(LD_LIBRARY_PATH)
export LD_LIBRARY_PATH = $(TORCH_LIB)$(if $(ORIG_LD_LIBRARY_PATH),:$(ORIG_LD_LIBRARY_PATH))
export GAPSIM_SHARED := $(SHARED)

.PHONY: all venv build demo test python-test lint bench fuzz clean-venv

all: build

venv:
	@bash scripts/bootstrap-venv.sh
	@$(VENV)/bin/python -c "import torch, numpy, gymnasium; print(f'venv: torch {torch.__version__}, numpy {numpy.__version__}, gymnasium {gymnasium.__version__}')"

build: venv
	cargo build --release --workspace --locked

DEMO_OUT := $(CURDIR)/out/demo
SUITE := $(CURDIR)/data/suites/synth-test14-random-seed0-n20.bin
ADAPTER := $(DEMO_OUT)/adapter
PLANTF := $(DEMO_OUT)/plantf-stream
# PlanTF's training: the small network on fresh scenarios every epoch, 16 epochs, a closed-loop
# validation every 4 (docs/plantf.md "Results: a longer schedule": 69.22 +- 5.36 NR-CLS behind
# LQR over 3 seeds, against 57.46 +- 1.00 for 8 epochs; about an hour on 2 cores)
PLANTF_TRAIN := --stream --epochs 16 --eval-every 4 --stream-threads 1

demo: build
	@echo "== gapsim demo 1/8: nuPlan tracker conformance ($(SHARED)/conformance) =="
	$(GAPSIM) conformance $(SHARED)/conformance
	@bash scripts/demo-summary.sh $(GAPSIM) $(SHARED)/conformance
	@echo "== gapsim demo 2/8: the synth-test14-random suite (cached in data/suites) =="
	$(GAPSIM) generate --suite synth-test14-random --out $(CURDIR)/data/suites
	$(GAPSIM) scenario stats $(SUITE)
	@mkdir -p $(DEMO_OUT)
	@for t in starting_straight_traffic_light_intersection_traversal high_lateral_acceleration \
	  changing_lane high_magnitude_speed low_magnitude_speed starting_left_turn starting_right_turn \
	  stopping_with_lead following_lane_with_lead near_multiple_vehicles traversing_pickup_dropoff \
	  behind_long_vehicle waiting_for_pedestrian_to_cross stationary_in_traffic; do \
	  $(GAPSIM) render $(SUITE) --type $$t --t 3.0 --size 500 --scale 6 --out $(DEMO_OUT)/$$t.png; done
	@echo "== gapsim demo 3/8: a real Waymo Open Motion scenario =="
	$(GAPSIM) import-womd $(SHARED)/womd_dev/test.json --out $(DEMO_OUT)
	$(GAPSIM) scenario info $(DEMO_OUT)/womd_1c365f15b70ebdbf.json
	$(GAPSIM) render $(DEMO_OUT)/womd_1c365f15b70ebdbf.json --out $(DEMO_OUT)/womd.png
	@echo "== gapsim demo 4/8: the imitation gap, log replay + perfect tracking vs LQR (NR-CLS) =="
	$(GAPSIM) simulate --suite $(SUITE) --tracker perfect --out $(DEMO_OUT)/nr-cls-perfect
	$(GAPSIM) simulate --suite $(SUITE) --tracker lqr --out $(DEMO_OUT)/nr-cls-lqr
	@echo "== gapsim demo 5/8: train the RL adapter (PPO, 10M env steps; resumes if interrupted) =="
	$(GAPSIM) generate --suite synth-test14-hard --out $(CURDIR)/data/suites
	@if [ -f $(ADAPTER)/checkpoint.safetensors ]; then \
	  $(GAPSIM) train-adapter --out $(ADAPTER) --resume; \
	else $(GAPSIM) train-adapter --out $(ADAPTER); fi
	@echo "== gapsim demo 6/8: the imitation-gap table (log replay + perfect / LQR / iLQR / RL adapter) =="
	$(GAPSIM) imitation-gap --suites synth-test14-random,synth-test14-hard \
	  --adapter $(ADAPTER)/checkpoint.safetensors --no-dynamic --out $(DEMO_OUT)/imitation-gap
	@echo "== gapsim demo 7/8: PlanTF in tch: conformance with the original network, imitation training (small network, 16 epochs of streamed scenarios; resumes) =="
	$(GAPSIM) plantf-conformance $(SHARED)/plantf_conformance | tail -n 3
	@if [ -f $(PLANTF)/checkpoint.safetensors ]; then \
	  $(GAPSIM) train-planner $(PLANTF_TRAIN) --out $(PLANTF) --resume; \
	else $(GAPSIM) train-planner $(PLANTF_TRAIN) --out $(PLANTF); fi
	@echo "== gapsim demo 8/8: PlanTF in closed loop behind LQR (synth-test14-random, NR-CLS) =="
	$(GAPSIM) simulate --suite $(SUITE) --planner plantf:$(PLANTF)/checkpoint.safetensors --tracker lqr \
	  --out $(DEMO_OUT)/nr-cls-plantf-lqr
	@echo "pictures, score tables, the adapter's learning curve, the imitation-gap chart and PlanTF's loss curve in $(DEMO_OUT)"

lint:
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets --locked -- -D warnings
	cargo clippy -p gapsim-experiments --locked --features count-allocations -- -D warnings

test: venv lint
	@log=$$(mktemp); trap 'rm -f $$log' EXIT; \
	cargo test --workspace --locked 2>&1 | tee $$log; \
	$(MAKE) --no-print-directory python-test 2>&1 | tee -a $$log; \
	awk '/^test result:/ {p += $$4; f += $$6} \
	  / in [0-9.]+s/ && /passed|failed/ {for (i = 2; i <= NF; i++) { if ($$i ~ /^passed/) p += $$(i-1); if ($$i ~ /^failed/) f += $$(i-1) }} \
	  END {printf "tests: %d passed, %d failed (Rust and Python)\n", p, f}' $$log

# The Python bindings (python_bindings/): built into .venv, then their pytest suite.
python-test: venv
	VIRTUAL_ENV=$(VENV) maturin develop --release --locked -m python_bindings/Cargo.toml
	# gapsim.distributed's tests run the command line: the dev build of `make test`'s cargo
	# test (the same command, so nothing is rebuilt after it)
	cargo test --workspace --locked --no-run
	@bash scripts/ensure-chromium.sh
	GAPSIM_BIN=$(CURDIR)/target/debug/gapsim $(VENV)/bin/python -m pytest -q python_bindings/tests

# The fuzz tests (env/tests/fuzz.rs, adapter/tests/fuzz.rs, planner/tests/fuzz.rs) with many
# cases each; `make test` runs them with 32.
FUZZ_CASES ?= 5000
fuzz: venv
	GAPSIM_FUZZ_CASES=$(FUZZ_CASES) cargo test --workspace --locked --release --test fuzz

bench: build
	cargo bench -p gapsim-env --bench trackers --bench map --bench planners
	$(GAPSIM) bench train
	$(GAPSIM) bench planner
	# bench env counts allocations with the counting allocator, which the shipped binary
	# leaves out; then the shipped binary back in target/release
	cargo run --release --locked -p gapsim-experiments --features count-allocations -- bench env
	cargo build --release --locked -p gapsim-experiments

clean-venv:
	rm -rf $(VENV)
