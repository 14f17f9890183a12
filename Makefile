# Quick start: `make demo` (set up + run the main job) and `make test` (set up + run the tests).
PY ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-fast bench docs clean

$(BIN)/exo-gym: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# torch first, pinned: on the project's machines pip finds a local CPU wheel of 2.13.0, and the project's
	# range then installs nothing more (a bare `torch` requirement would pull a multi-GB CUDA build).
	# Elsewhere, point pip at PyTorch's CPU wheel index for this step.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(BIN)/exo-gym

setup: $(BIN)/exo-gym

demo: setup
	MUJOCO_GL=egl $(BIN)/exo-gym evaluate --out runs/demo

test: setup
	MUJOCO_GL=egl $(BIN)/python -m pytest -q -n 2

test-fast: setup
	MUJOCO_GL=egl $(BIN)/python -m pytest -q -n 2 -m "not slow"

bench: setup
	$(BIN)/exo-gym bench

docs: setup
	$(BIN)/python -m pip install --quiet -e ".[docs]"
	$(BIN)/python -m mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) *.egg-info
