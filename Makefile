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

# lerobot 0.4.4 beside that PyTorch, for the LeRobot export check (outside the clone).
LEROBOT_PY ?= $(HOME)/.cache/mumi/lerobot-py

.PHONY: setup build demo test py-readers interop interop-check lint clean-demo bench-policy bench-ingest lerobot-check rerun-screenshots

setup:
	@bash scripts/setup.sh

build: setup
	$(CARGO) build --bin mumi

demo: build
	bash scripts/demo.sh "$(MUMI)" "$(DEMO_DIR)"

# `cargo test` builds the `mumi` binary the end-to-end tests run; the interop check uses that
# one (a plain `cargo build` would resolve dev-dependency features apart and build again).
test: setup py-readers
	$(CARGO) test --workspace --no-fail-fast
	$(MAKE) --no-print-directory interop-check

# The Python deltalake package and Polars read a catalog `mumi ingest` wrote, also after an
# ingest killed with -9 and retried (no orphan frames visible to them).
interop: build
	$(MAKE) --no-print-directory interop-check

# The Python readers (into .deps/py): the interop check, and tests/object_store.rs's read of
# the S3 catalog.
py-readers:
	@[ -f .deps/py/.ready ] || { python3 -m pip install --quiet --target .deps/py $(PY_READERS) && touch .deps/py/.ready; }

interop-check: py-readers
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	  "$(MUMI)" simulate --out "$$tmp/s" --sessions 2 --seconds 4 --width 320 --height 200 >/dev/null && \
	  "$(MUMI)" ingest --catalog "$$tmp/c" "$$tmp/s" >/dev/null && \
	  "$(MUMI)" simulate --out "$$tmp/s2" --sessions 6 --seed 2 --seconds 4 --width 320 --height 200 >/dev/null && \
	  { "$(MUMI)" ingest --catalog "$$tmp/c" "$$tmp/s2" >/dev/null 2>&1 & pid=$$!; sleep 1; kill -9 $$pid 2>/dev/null; wait $$pid 2>/dev/null; echo "interop: an ingest killed with -9 after 1 s, then retried"; } && \
	  "$(MUMI)" ingest --catalog "$$tmp/c" "$$tmp/s2" >/dev/null && \
	  "$(MUMI)" catalog --catalog "$$tmp/c" snapshot create v1 >/dev/null && \
	  "$(MUMI)" label --catalog "$$tmp/c" --snapshot v1 --name chest-v1 --frame chest >/dev/null && \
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

# LeRobot itself loads `mumi export lerobot` output offline: a small simulated catalog,
# labelled and pinned, exported, then read by lerobot's LeRobotDataset and its video decoder
# and compared with the catalog (scripts/lerobot_check.py). Needs PyTorch and lerobot
# (scripts/lerobot_setup.sh installs them once, ~5 GB), so it is not part of `make test`.
lerobot-check: build
	@bash scripts/lerobot_setup.sh "$(TORCH_PY)" "$(LEROBOT_PY)"
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	  "$(MUMI)" simulate --out "$$tmp/s" --sessions 4 --seconds 8 --width 320 --height 200 >/dev/null && \
	  "$(MUMI)" ingest --catalog "$$tmp/c" "$$tmp/s" >/dev/null && \
	  "$(MUMI)" catalog --catalog "$$tmp/c" snapshot create v1 >/dev/null && \
	  "$(MUMI)" label --catalog "$$tmp/c" --snapshot v1 --name chest >/dev/null && \
	  "$(MUMI)" catalog --catalog "$$tmp/c" snapshot create v1-labels >/dev/null && \
	  "$(MUMI)" export lerobot --catalog "$$tmp/c" --snapshot v1-labels --labels chest --out "$$tmp/lerobot" && \
	  PYTHONPATH="$(LEROBOT_PY):$(TORCH_PY)" python3 scripts/lerobot_check.py "$$tmp/lerobot" "$$tmp/c"

# What a person sees: the demo's three recordings in the Rerun 0.36.3 web viewer (headless
# Chromium), with their blueprints, as PNGs in docs/rerun/ (run `make demo` first).
rerun-screenshots:
	@bash scripts/rerun_screenshots.sh docs/rerun $(DEMO_DIR)/ingest.rrd $(DEMO_DIR)/train.rrd $(DEMO_DIR)/deploy.rrd

# Ingest throughput with 1, 2 and 4 concurrent shard workers, a local folder against SeaweedFS
# on loopback, the same sessions, one run (BENCHMARKS.md "Ingest throughput").
BENCH_INGEST_DIR ?= out/bench-ingest
bench-ingest: build
	bash scripts/bench_ingest.sh "$(MUMI)" "$(BENCH_INGEST_DIR)" 16 8 1,2,4
