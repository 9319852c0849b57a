# Quick start: `make demo` runs the main job, `make test` runs the suite.
# Both create .venv on first use and install the project (and its ROS interfaces) into it.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# DDS stays on this machine (docs/ros2-from-wheels.md).
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv test test-fast lint demo bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml $(wildcard lbl_msgs_py/pyproject.toml lbl_msgs_py/CMakeLists.txt lbl_msgs_py/package.xml lbl_msgs_py/msg/*.msg lbl_msgs_py/src/*.py)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	if [ -f lbl_msgs_py/pyproject.toml ]; then $(BIN)/python -m pip install --quiet ./lbl_msgs_py; fi
	touch $(STAMP)

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

test: lint
	$(BIN)/python -m pytest

# The quick tier: no DDS (tests marked graph) and no long runs (marked slow); see README.
test-fast: venv
	$(BIN)/python -m pytest -q -m "not graph and not slow"

# One simulated hour of the Port Susan day through the whole node graph (lbl field-day):
# bags/demo/bag/ (MCAP), bags/demo/report/report.html, bags/demo/summary.json.
demo: venv
	$(BIN)/lbl field-day --hours 1 --seed 0 --out bags/demo --force

bench: venv
	for script in bench/*.py; do $(BIN)/python $$script || exit 1; done

clean:
	rm -rf $(VENV) build out .pytest_cache .ruff_cache .mypy_cache
