# Quick start: `make demo` and `make test`. Both create .venv when it is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast test-core test-oldest test-latest lock lint docs docs-check bench \
	bench-quick clean
BENCH := .venv-bench

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Installs come from the committed lock (requirements/README.md), so a fresh clone gets the
# versions the suite last passed with. `make lock` regenerates it; `make test-latest` and
# `make test-oldest` run the suite on the newest and the oldest releases the ranges allow.
LOCK := requirements/test.lock
EXTRAS := dev,plot,fast,rl,mujoco,io,dask,minari,neural,docs,ot,dmc,sac
PIP_QUIET := --quiet --disable-pip-version-check
DEMO_STAMP := $(VENV)/.installed-demo

# The demo needs the core, matplotlib and gymnasium (its linear block MDP) only: a small
# environment, ready in a minute or two.
$(DEMO_STAMP): pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/python -m pip install $(PIP_QUIET) -c $(LOCK) -e ".[plot]" gymnasium
	touch $(DEMO_STAMP)

# The whole suite's environment, exactly the lock. torch first (the CPU wheel on this disk):
# anything that asks for torch later is then satisfied and no CUDA build is downloaded.
$(STAMP): pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/python -m pip install $(PIP_QUIET) -c $(LOCK) torch
	$(BIN)/python -m pip install $(PIP_QUIET) -r $(LOCK)
	$(BIN)/python -m pip install $(PIP_QUIET) --no-deps -e .
	touch $(STAMP) $(DEMO_STAMP)

# The core without the optional extras (no torch, gymnasium, minari, dask): what must still pass.
CORE := .venv-core
test-core:
	test -x $(CORE)/bin/python || $(PYTHON) -m venv $(CORE)
	$(CORE)/bin/python -m pip install $(PIP_QUIET) -c $(LOCK) -e ".[dev,plot]"
	$(CORE)/bin/python -m pytest -q

# The oldest releases the ranges allow, for the core and the test tools, on the core suite.
OLDEST := .venv-oldest
test-oldest:
	rm -rf $(OLDEST) && $(PYTHON) -m venv $(OLDEST)
	$(PYTHON) tools/oldest_constraints.py --extras dev,plot > $(OLDEST)/constraints.txt
	$(OLDEST)/bin/python -m pip install $(PIP_QUIET) --only-binary=:all: \
		-c $(OLDEST)/constraints.txt -e ".[dev,plot]"
	$(OLDEST)/bin/python -m pip list --format=freeze | grep -iE \
		"^(numpy|scipy|pandas|networkx|scikit-learn|tqdm|pytest|hypothesis|statsmodels|matplotlib)="
	$(OLDEST)/bin/python -m pytest -q -p no:cacheprovider

# The newest releases the ranges allow (torch stays the CPU wheel): drift found on purpose.
LATEST := .venv-latest
test-latest:
	rm -rf $(LATEST) && $(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install $(PIP_QUIET) --upgrade pip
	$(LATEST)/bin/python -m pip install $(PIP_QUIET) torch==2.13.0
	$(LATEST)/bin/python -m pip install $(PIP_QUIET) --upgrade --upgrade-strategy eager \
		-e ".[$(EXTRAS)]" stable-baselines3 torchrl torch==2.13.0
	$(LATEST)/bin/python -m pip list --format=freeze > $(LATEST)/versions.txt
	$(LATEST)/bin/python -m pytest -q -p no:cacheprovider

# Regenerate the lock from pyproject.toml's ranges and requirements/pins.in (pip-tools).
LOCKER := .venv-lock
lock:
	test -x $(LOCKER)/bin/pip-compile || { $(PYTHON) -m venv $(LOCKER) && \
		$(LOCKER)/bin/python -m pip install $(PIP_QUIET) "pip-tools>=7.4"; }
	$(LOCKER)/bin/pip-compile --quiet --upgrade --strip-extras --allow-unsafe \
		--no-emit-index-url --no-emit-find-links --extra $(EXTRAS) \
		--output-file $(LOCK) pyproject.toml requirements/pins.in
	@echo "wrote $(LOCK): run make test on it, then commit it"

demo: $(DEMO_STAMP)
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
	rm -rf $(VENV) $(BENCH) $(CORE) $(OLDEST) $(LATEST) $(LOCKER) build *.egg-info .pytest_cache .ruff_cache
