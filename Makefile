# workcell — the two commands: `make run` and `make test`.
CARGO ?= cargo
BIND ?= 127.0.0.1:8080
CELL ?= calibration/cells/demo.toml

.PHONY: deps build run test bench lint fmt

deps:
	@./scripts/install-deps.sh

build: deps
	$(CARGO) build --release

run: build
	./target/release/workcell serve --cell $(CELL) --bind $(BIND)

test: deps
	$(CARGO) test --all-targets
	@# The binary the integration tests built (a plain `cargo build` would resolve other features and
	@# rebuild the OpenCV bindings).
	./scripts/schemathesis.sh target/debug/workcell

bench: deps
	$(CARGO) bench

lint: deps
	$(CARGO) fmt --check
	$(CARGO) clippy --all-targets -- -D warnings

fmt:
	$(CARGO) fmt
