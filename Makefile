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

.PHONY: setup build demo test lint bench clean-demo

setup:
	@bash scripts/setup.sh

build: setup
	$(CARGO) build --bin mumi

demo: build
	bash scripts/demo.sh "$(MUMI)" "$(DEMO_DIR)"

test: setup
	$(CARGO) test --workspace --no-fail-fast

lint: setup
	$(CARGO) fmt --all --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings

clean-demo:
	rm -rf "$(DEMO_DIR)"
