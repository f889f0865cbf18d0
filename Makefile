# Every target that needs the environment creates it first when .venv is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
SCENARIO ?= scenarios/paper_triangle.toml
ALGORITHM ?= reconfigurable
ARGS ?=
# pytest-xdist workers of `make test` (0: one process). Three suit this 2-core machine: a live
# test mostly waits on the fleet's wall clock, so two CPU-bound ones run beside it
# (the README, "Development", has the measurements).
JOBS ?= 3

.PHONY: install test test-long lint bench compare fleet sim clean

$(BIN)/fleet: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(BIN)/fleet

install: $(BIN)/fleet

test: $(BIN)/fleet
	$(BIN)/python -m pytest -m "not long" -n $(JOBS) --dist loadgroup $(ARGS)

test-long: $(BIN)/fleet
	$(BIN)/python -m pytest -m long $(ARGS)

lint: $(BIN)/fleet
	$(BIN)/ruff check agents bus orchestrator tests bench examples
	$(BIN)/ruff format --check agents bus orchestrator tests bench examples
	$(BIN)/mypy
	$(BIN)/python -m tests.layers

bench: $(BIN)/fleet
	$(BIN)/python -m bench

compare: $(BIN)/fleet
	$(BIN)/fleet compare $(SCENARIO)

sim: $(BIN)/fleet
	$(BIN)/fleet sim $(SCENARIO) --algorithm $(ALGORITHM)

fleet: $(BIN)/fleet
	$(BIN)/fleet live $(SCENARIO) --algorithm $(ALGORITHM) $(ARGS)

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache .hypothesis
