# ddc — one command per job. Every target creates .venv on first use.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
export JAX_COMPILATION_CACHE_DIR ?= $(CURDIR)/.jax_cache
export MUJOCO_GL ?= egl
export PYTHONUNBUFFERED := 1

.PHONY: install test test-all test-slow demo bench reproduce reproduce-rddp gallery clean

$(STAMP): pyproject.toml
	test -d $(VENV) || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadgroup -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadgroup -q -m "not gpu"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadgroup -q -m "slow"

demo: $(STAMP)
	$(BIN)/python -m ddc.cli demo

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run_all

reproduce: $(STAMP)
	$(BIN)/python -m experiments.run_all

reproduce-rddp: $(STAMP)
	$(BIN)/python -m experiments.run_all --only rddp

gallery: $(STAMP)
	$(BIN)/python -m experiments.gallery

clean:
	rm -rf $(VENV) .jax_cache .pytest_cache
