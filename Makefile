# Every target creates (once) and reuses a local virtual environment, so on a fresh clone
# `make smoke-test` or `make test` is the only command to type.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# CPU runs: keep XLA from grabbing all cores for its own thread pool and from preallocating.
export XLA_PYTHON_CLIENT_PREALLOCATE := false
export PYTHONUNBUFFERED := 1

.PHONY: install test test-slow smoke-test lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

# Unit tests and the CPU end-to-end smoke run (tests/test_smoke.py: train -> orbax checkpoint ->
# reload -> evaluate), side by side on two workers. The slow tier is `make test-slow`.
test: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not slow" tests

# The tools and end-to-end runs, each compiling a family of programs of its own: every paper
# experiment in --quick mode, the complexity table, the depth benchmark, the temporal policy's
# train -> evaluate -> load, and 1-vs-2-device training. .ci/run runs it after `make test`.
test-slow: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadfile -m slow tests

smoke-test: $(STAMP)
	$(PY) -m mjx_quad.train --env rugged --model ssd_mamba2 --preset smoke --run-dir runs/smoke --overwrite
	$(PY) -m mjx_quad.evaluate --checkpoint runs/smoke --env rugged --episodes 4

lint: $(STAMP)
	$(PY) -m ruff check mjx_quad tests experiments

bench: $(STAMP)
	$(PY) -m mjx_quad.bench all --quick

clean:
	rm -rf runs .pytest_cache
