# Quick start: `make demo` and `make test`. Both create .venv when it is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint bench bench-quick clean
BENCH := .venv-bench

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev,plot,rl,io,minari]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m icp_rl.demo

test: $(STAMP)
	$(BIN)/python -m pytest

test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

lint: $(STAMP)
	$(BIN)/python -m ruff check .

# Benchmarks run in their own venv: causalicp (the comparison) is never a project dependency.
$(BENCH)/.installed: pyproject.toml
	$(PYTHON) -m venv $(BENCH)
	$(BENCH)/bin/python -m pip install --quiet --upgrade pip
	$(BENCH)/bin/python -m pip install --quiet -e ".[plot]" causalicp==0.1.1
	touch $(BENCH)/.installed

bench: $(BENCH)/.installed
	$(BENCH)/bin/python benchmarks/icp_speed.py
	$(BENCH)/bin/python benchmarks/icp_statistics.py

bench-quick: $(BENCH)/.installed
	$(BENCH)/bin/python benchmarks/icp_speed.py --quick
	$(BENCH)/bin/python benchmarks/icp_statistics.py --quick

clean:
	rm -rf $(VENV) $(BENCH) build *.egg-info .pytest_cache .ruff_cache
