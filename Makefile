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

# Empty ROS/PYTHON let scripts/setup_env.sh choose (ROS: the venv's mode, else wheels).
export VENV BUILD_DIR ROS PYTHON
# Never hand a child python another venv's bootstrap guard (docs/install.md).
unexport _ROS_WHEELS_BOOTSTRAP_COMPLETE

RUN := scripts/venv_exec.sh

.PHONY: help setup test run bench clean distclean

help:
	@sed -n '2,4p' Makefile | sed 's/^# *//'
	@echo "  make run | make bench | make clean | make distclean"

setup:
	@scripts/setup_env.sh

test: setup
	@scripts/run_tests.sh $(PYTEST_ARGS)

run: setup
	@test -x $(VENV)/bin/lff-experiment || { echo "lff-experiment is not installed in $(VENV) (src/lff_bringup/experiment.py missing?)" >&2; exit 1; }
	@$(RUN) lff-experiment --out $(RESULTS)

bench: setup
	@$(RUN) python benchmarks/run_all.py

# Build tree and caches; keeps .venv and results/.
clean:
	rm -rf $(BUILD_DIR) .pytest_cache .hypothesis
	find src test benchmarks -name __pycache__ -type d -prune -exec rm -rf {} + 2>/dev/null || true

distclean: clean
	rm -rf $(VENV)
