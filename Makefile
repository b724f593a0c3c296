# rl_attack_control: developer and CI entry points.
#   make setup  - .venv with the pinned requirements and the package (editable)
#   make test   - the test suite (test/unit and test/integration), on a ROS domain of its own,
#                 localhost discovery only
#   make test-unit - test/unit alone: no ROS processes (about 3 minutes on 2 vCPUs)
#   make demo   - the paper's scenario through the ROS node suite, then its report
#   make bench  - the benchmark scripts in benchmarks/
#   make clean  - build and run products (make distclean also removes .venv)

SHELL := /bin/bash
.DEFAULT_GOAL := test

VENV := .venv
VPY := $(VENV)/bin/python
VPIP := $(VPY) -m pip
STAMP := $(VENV)/.stamp
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)

# Each run gets its own DDS domain unless the caller chose one: one of 1..101 that no run
# holds and no DDS participant on this machine uses (docs/cli.md, DDS domains), so that
# parallel runs and other programs never see each other's topics. Stdlib only: no venv yet.
ifeq ($(strip $(ROS_DOMAIN_ID)),)
ROS_DOMAIN_ID := $(shell $(PYTHON) rl_attack_control/orchestration/domains.py 2>/dev/null \
                   || echo $$(( $$(od -An -N2 -tu2 /dev/urandom) % 100 + 1 )))
endif
export ROS_DOMAIN_ID
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# The venv is an ament prefix (share/ament_index): message packages are found there.
export AMENT_PREFIX_PATH := $(abspath $(VENV))$(if $(AMENT_PREFIX_PATH),:$(AMENT_PREFIX_PATH))

.PHONY: setup test test-unit demo bench clean distclean

setup: $(STAMP)

$(STAMP): requirements.txt requirements-test.txt setup.py setup.cfg package.xml Makefile
	@test -x $(VPY) || { echo "creating $(VENV) with $(PYTHON)"; $(PYTHON) -m venv $(VENV); }
	$(VPIP) install --quiet -r requirements.txt -r requirements-test.txt
	@# PEP 660 editable install: console scripts go to .venv/bin. (Without --use-pep517, pip
	@# falls back to `setup.py develop`, which honours setup.cfg's [develop] script_dir and
	@# puts them in .venv/lib/rl_attack_control instead.)
	$(VPIP) install --quiet --no-deps --no-build-isolation --use-pep517 -e .
	@touch $@

test: setup
	@echo "ROS_DOMAIN_ID=$(ROS_DOMAIN_ID) ROS_AUTOMATIC_DISCOVERY_RANGE=$(ROS_AUTOMATIC_DISCOVERY_RANGE)"
	$(VPY) -m pytest -q test

test-unit: setup
	$(VPY) -m pytest -q test/unit

demo: setup
	@mkdir -p runs
	$(VENV)/bin/rl-attack-control run config/scenarios/paper_manipulator.yaml --out runs/demo.mcap --metrics runs/demo_metrics.json
	$(VENV)/bin/rl-attack-control report runs/demo.mcap --metrics runs/demo_report/metrics.json --plots runs/demo_report

# benchmarks/loop_rate.py: realtime runs of 10 s here (its own default is 20 s)
bench: export LOOP_RATE_DURATION ?= 10
bench: setup
	@shopt -s nullglob; scripts=(benchmarks/*.py); \
	if [ $${#scripts[@]} -eq 0 ]; then echo "no benchmarks/*.py"; exit 0; fi; \
	for s in "$${scripts[@]}"; do echo "== $$s"; $(VPY) "$$s" || exit $$?; done

clean:
	rm -rf build install log runs .pytest_cache .hypothesis *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
