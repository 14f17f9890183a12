# Quick start: `make demo` (set up + run the main job) and `make test` (set up + run the tests).
PY ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
LOCK := requirements/lock.txt

.PHONY: setup demo test test-slow test-all test-newest lint docs bench lock clean

# The set-up installs the lock file (every package pinned, with hashes): a reproducible install. torch is the CPU
# build 2.13.0+cpu; on the project's machines pip finds it in a local wheel folder, elsewhere add PyTorch's CPU
# index (PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu). The project itself goes in without deps.
$(BIN)/exo-gym: pyproject.toml $(LOCK)
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --require-hashes -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(BIN)/exo-gym

setup: $(BIN)/exo-gym

demo: setup
	$(BIN)/exo-gym evaluate --patients 5 --out runs/demo

# The fast tier: at most 5 minutes on 2 cores (README, "Tests").
test: setup
	$(BIN)/python -m pytest -q -n 2 -m "not slow" --durations=20

# The slow end-to-end tier alone (CI runs it after `make test`).
test-slow: setup
	$(BIN)/python -m pytest -q -n 2 -m slow --durations=20

# Everything: both tiers in one run.
test-all: setup
	$(BIN)/python -m pytest -q -n 2 --durations=20

# The newest versions the pyproject ranges allow, in a venv of their own: a smoke test of the ranges.
test-newest:
	rm -rf .venv-newest
	$(PY) -m venv .venv-newest
	.venv-newest/bin/python -m pip install --quiet --upgrade pip
	.venv-newest/bin/python -m pip install --quiet torch==2.13.0
	.venv-newest/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -c requirements/torch-cpu.in -e ".[test]"
	.venv-newest/bin/python -m pip list --format=freeze | grep -iE '^(mujoco|numpy|scipy|numba|gymnasium|stable.baselines3|torch|rerun.sdk|myo.sim)=='
	.venv-newest/bin/python -m pytest -q -n 2 -m smoke -p no:cacheprovider

lint: setup
	$(BIN)/python -m ruff check .
	$(BIN)/python -m ruff format --check .

bench: setup
	$(BIN)/exo-gym bench

# The docs site (docs/, mkdocs.yml) built offline into site/; a warning fails the build (tests/test_docs.py too).
docs: setup
	$(BIN)/python -m mkdocs build --strict --site-dir site

# Re-resolve the lock from pyproject's ranges (newest allowed versions; torch pinned to the CPU build).
lock:  # in a venv of its own: a broken lock must not stop its own repair
	$(PY) -m venv .venv-lock
	.venv-lock/bin/python -m pip install --quiet pip-tools
	.venv-lock/bin/python -m piptools compile --quiet --allow-unsafe --extra=test --extra=docs --generate-hashes --no-emit-index-url \
	  --no-emit-find-links --strip-extras -o $(LOCK) pyproject.toml requirements/torch-cpu.in

clean:
	rm -rf $(VENV) .venv-newest .venv-lock *.egg-info
