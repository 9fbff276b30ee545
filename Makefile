# lff: set-up, tests and the main job. See docs/install.md.
#   make setup               venv + ROS 2 Jazzy wheels + lff_interfaces + `pip install -e .`
#   make setup ROS=system    same against an apt-installed Jazzy (/opt/ros/jazzy)
#   make test PYTEST_ARGS='-k interfaces -x'

SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV        ?= .venv
BUILD_DIR   ?= build
ROS         ?=
PYTHON      ?=
PYTEST_ARGS ?=
RESULTS     ?= results/experiment
# each main-job run records into its own directory (a bag directory is never overwritten); RUN_DIR=... to choose
RUN_DIR     ?=
RUN_ARGS    ?=

# Empty ROS/PYTHON let scripts/setup_env.sh choose (ROS: the venv's mode, else wheels).
export VENV BUILD_DIR ROS PYTHON
# Never hand a child python another venv's bootstrap guard (docs/install.md).
unexport _ROS_WHEELS_BOOTSTRAP_COMPLETE

RUN := scripts/venv_exec.sh

.PHONY: help setup test run experiment bench clean distclean

help:
	@sed -n '2,4p' Makefile | sed 's/^# *//'
	@echo "  make run | make experiment | make bench | make clean | make distclean"

setup:
	@scripts/setup_env.sh

test: setup
	@scripts/run_tests.sh $(PYTEST_ARGS)

# The main job: the bundled simulation, proposed method (logistic alpha + TDPA), whole paper trajectory at
# 1 kHz, recorded as a rosbag2 bag; summary printed and written to $(RUN_DIR)/summary.json.
run: setup
	@d="$(RUN_DIR)"; d="$${d:-results/run-$$(date +%Y%m%d-%H%M%S)}"; \
	$(RUN) lff-bringup --record "$$d" $(RUN_ARGS) && \
	$(RUN) lff-analyze "$$d" --out "$$d/analysis" && echo "figures and metrics from the bag: $$d/analysis" && \
	echo "open the console on this bag: $(RUN) lff-console --bag $$d"

# The deterministic offline reproduction of the paper's experiments (results.json, CSV, figures, claims).
experiment: setup
	@$(RUN) lff-experiment --out $(RESULTS)

bench: setup
	@$(RUN) python benchmarks/run_all.py

# Build tree and caches; keeps .venv and results/.
clean:
	rm -rf $(BUILD_DIR) .pytest_cache .hypothesis "$${XDG_CACHE_HOME:-$$HOME/.cache}/lff"
	find src test benchmarks -name __pycache__ -type d -prune -exec rm -rf {} + 2>/dev/null || true

distclean: clean
	rm -rf $(VENV)
