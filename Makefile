# Two entry points, both self-contained on a fresh machine with Python 3.11:
#   make run   - create .venv, install, serve the HTTP API on 127.0.0.1:8000 (SQLite file);
#                make run PORT=8080 HOST=0.0.0.0 serves elsewhere
#   make test  - create .venv, install with test extras, lint, type-check, run the tests
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
BIN    := $(VENV)/bin
HOST   ?= 127.0.0.1
PORT   ?= 8000

.PHONY: run test lint typecheck pytest bench clean

$(BIN)/activate: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(BIN)/activate

run: $(BIN)/activate
	$(BIN)/roadheader serve --host $(HOST) --port $(PORT)

lint: $(BIN)/activate
	$(BIN)/ruff check planner api client tests bench
	$(BIN)/ruff format --check planner api client tests bench

typecheck: $(BIN)/activate
	$(BIN)/mypy

# Two test processes (pytest-xdist), each test file on one of them (its module fixtures, a
# server, a cluster, are started once): the suite waits on servers and solver builds about a
# third of the time, so two processes share two cores well.
pytest: $(BIN)/activate
	$(BIN)/pytest -q -n 2 --dist loadfile

test: lint typecheck pytest

bench: $(BIN)/activate
	$(BIN)/python bench/plan_bench.py
	$(BIN)/python bench/tracking_bench.py
	$(BIN)/python bench/service_bench.py

clean:
	rm -rf $(VENV) .mypy_cache .pytest_cache .ruff_cache .hypothesis
