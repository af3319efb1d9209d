# ftrm_ros: two commands on a fresh clone, `make run` and `make test` (README.md).
# Both create .venv on first use (ROS 2 Jazzy from PyPI wheels plus the pinned Python stack).

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.ftrm_ros-installed
PREFIX := $(abspath $(VENV))

# The ROS wheels do not set AMENT_PREFIX_PATH; without it the ament index (package lookup) fails.
export AMENT_PREFIX_PATH := $(PREFIX)$(if $(AMENT_PREFIX_PATH),:$(AMENT_PREFIX_PATH))
# Never talk to other ROS graphs on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

RUN_DIR ?= runs

.PHONY: setup run test lint bench figures report clean

setup: $(STAMP)

$(STAMP): requirements.txt constraints.txt setup.py setup.cfg package.xml $(wildcard config/*.yaml)
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else "ftrm_ros needs Python 3.11 (the ROS 2 Jazzy wheels are cp311); set PYTHON=python3.11")'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt -c constraints.txt
	$(PY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(PY) -m ftrm_ros._ament_install
	@touch $@

# The default scenario: the paper's a = 0.1 m/s^2, gamma = 1 mm, epsilon = 15 rad/s case,
# 10 s of simulated time in real time, recorded to $(RUN_DIR)/, then a short summary.
run: setup
	@mkdir -p $(RUN_DIR)
	$(VENV)/lib/ftrm_ros/sim --ros-args --params-file config/ftrm.yaml \
	    -p sim.duration:=10.0 -p record.path:=$(RUN_DIR)/

# The suite in two pytest-xdist workers, an idle one taking queued tests from the other
# (worksteal); the tests with rclpy nodes in the test process run first, alone (test/conftest.py).
# Two, not -n auto: each worker holds up to 16 of the 101 ROS domain ids (ftrm_ros.testing).
test: setup
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q -n 2 --dist worksteal

lint: setup
	$(VENV)/bin/ruff check .

# Speed and latency targets (each script's --check exits 1 when one is missed); figures in BENCHMARKS.md.
bench: setup
	$(PY) bench/bench_core.py
	$(PY) bench/bench_pipeline.py --check
	$(PY) bench/bench_cdr.py --check
	$(PY) bench/bench_recorder.py --check
	$(PY) bench/bench_node.py
	$(PY) bench/bench_node_rates.py --check
	$(PY) bench/bench_tools.py --check
	$(PY) bench/bench_faults.py --check

figures: setup
	$(VENV)/lib/ftrm_ros/figures --out figures/

# The report of RUN (default: the newest recording in $(RUN_DIR)/).
RUN ?= $(lastword $(sort $(wildcard $(RUN_DIR)/*.mcap)))
report: setup
	$(VENV)/lib/ftrm_ros/report $(RUN) --out $(RUN_DIR)/report/

clean:
	rm -rf $(VENV) build install log .pytest_cache .hypothesis
