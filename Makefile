# workcell — the two commands: `make run` and `make test`.
CARGO ?= cargo
BIND ?= 127.0.0.1:8080
CELL ?= calibration/cells/demo.toml

.PHONY: deps build run test bench bench-python lint fmt fmt-check

deps:
	@./scripts/install-deps.sh

build: deps
	$(CARGO) build --release

run: build
	./target/release/workcell serve --cell $(CELL) --bind $(BIND)

# `make test` builds with clippy's driver as the workspace's compiler (it is rustc plus clippy's lints,
# what `cargo clippy` runs), so the suite's one build also lints every target with -D warnings and
# the dependencies are built once instead of once more in check mode for a separate clippy run.
# Without clippy-driver the suite builds with plain rustc (and `make lint` still lints).
# `--tests --benches`, not `--all-targets`: the latter also builds the library's and the binary's
# unit-test harnesses, which Cargo.toml turns off (their tests live in tests/); the library and the
# binary are still built, and linted, as what the tests use.
CLIPPY_DRIVER ?= $(shell command -v clippy-driver 2>/dev/null)
LINTED_BUILD = $(if $(CLIPPY_DRIVER),RUSTC_WORKSPACE_WRAPPER=$(CLIPPY_DRIVER) CLIPPY_ARGS=-Dwarnings__CLIPPY_HACKERY__,)

test: deps
	$(LINTED_BUILD) $(CARGO) test --tests --benches
	@# The binary the integration tests built (a plain `cargo build` would resolve other features and
	@# rebuild the OpenCV bindings).
	./scripts/schemathesis.sh target/debug/workcell

bench: deps
	$(CARGO) bench

# workcell against a Python pipeline and the bare AprilTag detector (benches/vs_python/compare.py):
# a venv with the pinned PyPI packages, then one run of alternating rounds on loopback.
PYBENCH_VENV ?= target/vs-python-venv
bench-python: deps
	$(CARGO) build --release
	test -x $(PYBENCH_VENV)/bin/python || python3 -m venv $(PYBENCH_VENV)
	$(PYBENCH_VENV)/bin/pip install -q -r benches/vs_python/requirements.txt
	$(PYBENCH_VENV)/bin/python benches/vs_python/compare.py

lint: deps
	$(CARGO) fmt --check
	$(CARGO) clippy --all-targets -- -D warnings

fmt-check:
	$(CARGO) fmt --check

fmt:
	$(CARGO) fmt
