# The two commands of the README: `make demo` (the main job, on the emulated board) and
# `make test` (the whole suite). Both do all set-up first and are quick when it is done.
PY := .venv/bin/python
KAPPA := .venv/bin/kappa
PYTEST_ARGS ?=

.PHONY: setup demo test test-fast bench generate firmware clean

setup:
	@bash scripts/setup.sh

demo: setup
	$(KAPPA) demo

test: setup
	$(PY) -m pytest -n 2 -q $(PYTEST_ARGS)

# the inner loop: everything but the tests that need the AVR toolchain or run a whole scenario
test-fast: setup
	$(PY) -m pytest -n 2 -q -m "not avr and not slow" $(PYTEST_ARGS)

bench: setup
	$(KAPPA) bench

generate: setup
	$(KAPPA) generate

firmware: setup
	$(MAKE) -C firmware

clean:
	rm -rf build report .pytest_cache
