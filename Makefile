# The two commands of the README: `make demo` (the main job, on the emulated board) and
# `make test` (the whole suite). Both do all set-up first and are quick when it is done.
PY := .venv/bin/python
KAPPA := .venv/bin/kappa
PYTEST_ARGS ?=

.PHONY: setup demo test test-fast bench generate firmware fuzz clean

setup:
	@bash scripts/setup.sh

demo: setup
	$(KAPPA) demo

test: setup
	$(PY) -m pytest -n 2 --dist loadgroup -q $(PYTEST_ARGS)

# the inner loop: everything but the tests that need the AVR toolchain or run a whole scenario
test-fast: setup
	$(PY) -m pytest -n 2 -q -m "not avr and not slow" $(PYTEST_ARGS)

bench: setup
	$(KAPPA) bench

generate: setup
	$(KAPPA) generate

firmware: setup
	$(MAKE) -C firmware

# libFuzzer (clang, ASan, UBSan) on the firmware's frame parser: FUZZ_RUNS inputs, 10^7 by default
# (some minutes); not part of `make test`, whose fuzz test runs 10^6
FUZZ_RUNS ?= 10000000
fuzz:
	$(MAKE) -C firmware/fuzz run RUNS=$(FUZZ_RUNS)

clean:
	rm -rf build report .pytest_cache
