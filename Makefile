# Quick start: `make demo` and `make test`. Both create .venv when it is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast test-core lint docs docs-check bench bench-quick clean
BENCH := .venv-bench

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# torch first and pinned (the CPU wheel on this disk): anything that asks for torch later
# is then satisfied and no CUDA build is downloaded.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e ".[dev,plot,fast,rl,mujoco,io,dask,minari,neural,docs,ot,dmc]" \
		stable-baselines3==2.9.2 torchrl==0.15.0
	touch $(STAMP)

# The core without the optional extras (no torch, gymnasium, minari, dask): what must still pass.
CORE := .venv-core
test-core:
	test -x $(CORE)/bin/python || $(PYTHON) -m venv $(CORE)
	$(CORE)/bin/python -m pip install --quiet -e ".[dev,plot]"
	$(CORE)/bin/python -m pytest -q

demo: $(STAMP)
	$(BIN)/python -m icp_rl.demo

test: $(STAMP)
	$(BIN)/python -m pytest

test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

# The user documentation with the API reference, built offline into build/site.
docs: $(STAMP)
	$(BIN)/python -m mkdocs build --strict
	@echo "open build/site/index.html"

# The built site opened from disk in headless Chromium (Debian: apt-get install chromium).
docs-check: docs
	$(BIN)/python tools/check_docs_site.py --no-build

lint: $(STAMP)
	$(BIN)/python -m ruff check .

# Benchmarks run in their own venv: causalicp (the comparison) is never a project dependency.
$(BENCH)/.installed: pyproject.toml
	$(PYTHON) -m venv $(BENCH)
	$(BENCH)/bin/python -m pip install --quiet --upgrade pip
	$(BENCH)/bin/python -m pip install --quiet -e ".[plot,fast]" causalicp==0.1.1
	touch $(BENCH)/.installed

bench: $(BENCH)/.installed
	$(BENCH)/bin/python benchmarks/icp_speed.py
	$(BENCH)/bin/python benchmarks/icp_statistics.py

bench-quick: $(BENCH)/.installed
	$(BENCH)/bin/python benchmarks/icp_speed.py --quick
	$(BENCH)/bin/python benchmarks/icp_statistics.py --quick

clean:
	rm -rf $(VENV) $(BENCH) $(CORE) build *.egg-info .pytest_cache .ruff_cache
