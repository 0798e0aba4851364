# Everyday commands. `make run` and `make test` do all the set-up they need (scripts/setup.sh).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
CARGO_FLAGS := --release --locked

.PHONY: setup setup-run build run test test-rust test-py lint fmt bench python figures docs clean

## Everything `make test` and `make python` need (apt as root, chromium, the Python venv).
setup:
	@scripts/setup.sh

## Only what the Rust build needs (OpenCV, clang, libudev): `make run` installs no Python.
setup-run:
	@scripts/setup.sh run

build: setup-run
	cargo build $(CARGO_FLAGS) -p quadd-daemon

## The main job: quadd --sim on its default scenario.
run: build
	./target/release/quadd --sim

## Every test: formatting, lints, the Rust suites and the Python suite.
test: setup lint test-rust python test-py

lint:
	cargo fmt --all -- --check
	cargo clippy $(CARGO_FLAGS) --workspace --all-targets -- -D warnings

test-rust:
	cargo test $(CARGO_FLAGS)

python: setup
	$(VENV)/bin/maturin develop --release --locked -m py/Cargo.toml -q

test-py: python
	$(PY) -m pytest py/tests -q

bench:
	cargo bench -p quadd-dynamics -p quadd-controller -p quadd-vision -p quadd-link -p quadd-daemon

figures: python
	$(PY) -m quadrs.figures --out figures

## The generated reference pages of docs/ (cli, configuration, log topics, shared memory),
## from the code; a test fails when the committed pages differ.
docs:
	cargo run $(CARGO_FLAGS) -q -p quadd-daemon --bin quadd-main -- docs --out docs

fmt:
	cargo fmt --all

clean:
	cargo clean
	rm -rf $(VENV)
