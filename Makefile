# gapsim: the two commands of the README.
#   make demo   the main job (today: nuPlan tracker conformance through all controllers)
#   make test   every test, after formatting and lint checks
# Both bootstrap the project's Python environment (.venv/, pinned in requirements.txt)
# and point tch/torch-sys at the libtorch that the torch wheel carries.

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c

VENV := $(CURDIR)/.venv
SHARED ?= $(abspath $(CURDIR)/../shared)
GAPSIM := $(CURDIR)/target/release/gapsim

# libtorch from the venv's torch wheel (used by the tch crates; harmless for the others).
TORCH_LIB = $(firstword $(wildcard $(VENV)/lib/python3*/site-packages/torch/lib))
export LIBTORCH_USE_PYTORCH := 1
export PATH := $(VENV)/bin:$(PATH)
ORIG_LD_LIBRARY_PATH := $(LD_LIBRARY_PATH)
export LD_LIBRARY_PATH = $(TORCH_LIB)$(if $(ORIG_LD_LIBRARY_PATH),:$(ORIG_LD_LIBRARY_PATH))
export GAPSIM_SHARED := $(SHARED)

.PHONY: all venv build demo test lint bench clean-venv

all: build

venv:
	@bash scripts/bootstrap-venv.sh
	@$(VENV)/bin/python -c "import torch, numpy, gymnasium; print(f'venv: torch {torch.__version__}, numpy {numpy.__version__}, gymnasium {gymnasium.__version__}')"

build: venv
	cargo build --release --workspace --locked

demo: build
	@echo "== gapsim demo: nuPlan tracker conformance ($(SHARED)/conformance) =="
	$(GAPSIM) conformance $(SHARED)/conformance
	@bash scripts/demo-summary.sh $(GAPSIM) $(SHARED)/conformance

lint:
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets --locked -- -D warnings

test: venv lint
	@log=$$(mktemp); cargo test --workspace --locked 2>&1 | tee $$log; \
	awk '/^test result:/ {p += $$4; f += $$6} END {printf "tests: %d passed, %d failed\n", p, f}' $$log; \
	rm -f $$log

bench:
	cargo bench -p gapsim-env --bench trackers

clean-venv:
	rm -rf $(VENV)
