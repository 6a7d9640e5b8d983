# The two commands a newcomer needs (see README.md):
#   make demo   set up, build, and run the main job on the embedded defaults
#   make test   set up, build, and pass the tests
# Both install what is missing first (scripts/setup.sh) and are idempotent.

# One fixed target folder outside the checkout, so every clone on a machine builds incrementally.
CARGO_TARGET_DIR ?= $(HOME)/.cache/mumi/target
export CARGO_TARGET_DIR
# Where `make demo` writes everything.
DEMO_DIR ?= out/demo

CARGO ?= cargo
MUMI = $(CARGO_TARGET_DIR)/debug/mumi

# Outside readers of the catalog, for the interop check (pinned, into .deps/py).
PY_READERS = deltalake==1.7.0 polars==2.2.0

# PyTorch 2.13 for the side-by-side inference benchmark (the PyPI wheel with its CUDA
# dependencies, ~4.7 GB; installed once per machine, outside the clone).
TORCH_PY ?= $(HOME)/.cache/mumi/torch-py
BENCH_ITERS ?= 20

.PHONY: setup build demo test interop interop-check lint clean-demo bench-policy

setup:
	@bash scripts/setup.sh

build: setup
	$(CARGO) build --bin mumi

demo: build
	bash scripts/demo.sh "$(MUMI)" "$(DEMO_DIR)"

# `cargo test` builds the `mumi` binary the end-to-end tests run; the interop check uses that
# one (a plain `cargo build` would resolve dev-dependency features apart and build again).
test: setup
	$(CARGO) test --workspace --no-fail-fast
	$(MAKE) --no-print-directory interop-check

# The Python deltalake package and Polars read a catalog `mumi ingest` wrote.
interop: build
	$(MAKE) --no-print-directory interop-check

interop-check:
	@[ -f .deps/py/.ready ] || { python3 -m pip install --quiet --target .deps/py $(PY_READERS) && touch .deps/py/.ready; }
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	  "$(MUMI)" simulate --out "$$tmp/s" --sessions 2 --seconds 4 --width 320 --height 200 >/dev/null && \
	  "$(MUMI)" ingest --catalog "$$tmp/c" "$$tmp/s" >/dev/null && \
	  PYTHONPATH=.deps/py python3 scripts/interop_check.py "$$tmp/c"

# mumi's policy inference beside PyTorch eager on the same network, weights, input and noise,
# in one run: the paper's network and the fast preset, each precision (BENCHMARKS.md).
bench-policy: build
	@[ -f "$(TORCH_PY)/.ready" ] || { python3 -m pip install --quiet --target "$(TORCH_PY)" torch==2.13.0 && touch "$(TORCH_PY)/.ready"; }
	@for preset in paper fast; do for precision in f32 mixed int8; do \
	  "$(MUMI)" bench policy --preset $$preset --precision $$precision --iters $(BENCH_ITERS) \
	    --compare-pytorch --torch-path "$(TORCH_PY)" || exit 1; done; done

lint: setup
	$(CARGO) fmt --all --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings

clean-demo:
	rm -rf "$(DEMO_DIR)"
