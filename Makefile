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

# The quick tier: no DDS (tests marked graph) and no long runs (marked slow), spread over one
# worker process per core (nothing in it shares a port, a file or a ROS domain); see README.
test-fast: venv
	$(BIN)/python -m pytest -q -n auto -m "not graph and not slow"

# Three simulated hours (three dives) of the Port Susan day through the whole node graph
# (lbl field-day): bags/demo/bag/ (MCAP), bags/demo/glider/ (the glider's dive files, written
# at each surfacing),
# bags/demo/report/report.html, bags/demo/summary.json; it prints the live estimate (ranges
# only: the glider is silent under water) and the post-dive track (bag + glider files). Then
# the day post-processed as a field team would: the three laptops' bags (ranges and
# diagnostics only), given together to lbl smooth and lbl report with the glider's files.
DEMO := bags/demo
FIELD_TEAM := bags/demo_field_team
LAPTOP_BAGS := $(FIELD_TEAM)/laptops/laptop_1 $(FIELD_TEAM)/laptops/laptop_2 $(FIELD_TEAM)/laptops/laptop_3
demo: venv
	$(BIN)/lbl field-day --hours 3 --seed 0 --out $(DEMO) --force
	rm -rf $(FIELD_TEAM)
	$(BIN)/python -m lbl_nodes.bagfiles.laptops $(DEMO)/bag --out $(FIELD_TEAM)/laptops
	$(BIN)/lbl smooth $(LAPTOP_BAGS) --glider $(DEMO)/glider --config $(DEMO)/config/estimator_config.yaml --out $(FIELD_TEAM)/post_dive
	$(BIN)/lbl report $(LAPTOP_BAGS) --glider $(DEMO)/glider --config $(DEMO)/config/estimator_config.yaml --out $(FIELD_TEAM)/post_dive

bench: venv
	for script in bench/*.py; do $(BIN)/python $$script || exit 1; done

clean:
	rm -rf $(VENV) build out .pytest_cache .ruff_cache .mypy_cache
