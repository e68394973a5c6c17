# biped_gait: plain-Python route (a venv with the ROS 2 Jazzy wheels from the package index).
# `make test` creates .venv on first use; see docs/packaging.md for the colcon route.

VENV ?= .venv
# First of python3.12, python3.11, python3 that is Python 3.11 or 3.12 (the only versions
# with ROS 2 Jazzy wheels). Override with `make PYTHON=/path/to/python3.11`.
PYTHON ?= $(shell for p in python3.12 python3.11 python3; do \
	$$p -c 'import sys; sys.exit(sys.version_info[:2] not in ((3, 11), (3, 12)))' \
	>/dev/null 2>&1 && { echo $$p; break; }; done)

# ROS 2 nodes started by tests, the demo and benchmarks stay on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp

PYTEST_ARGS ?=
DEMO_ARGS ?=
DEMO_ARGS += $(if $(STEPS),--steps $(STEPS))
DEMO_ARGS += $(if $(PARAMS),--params-file $(PARAMS))
DEMO_ARGS += $(if $(RATE),--rate $(RATE))
DEMO_ARGS += $(if $(ENGINE),--engine $(ENGINE))
DEMO_ARGS += $(if $(RTF),--real-time-factor $(RTF))

STAMP := $(VENV)/.installed

.PHONY: all venv test demo bench soak figures urdf clean distclean

all: test

venv: $(STAMP)

$(STAMP): requirements.txt setup.py
	@if [ -z "$(PYTHON)" ]; then \
		echo 'error: no Python 3.11 or 3.12 found (tried python3.12, python3.11, python3).' >&2; \
		echo '       The ROS 2 Jazzy wheels exist only for CPython 3.11/3.12 on x86_64;' >&2; \
		echo '       install one, or run: make PYTHON=/path/to/python3.11' >&2; \
		exit 1; fi
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info[:2] not in ((3, 11), (3, 12)))' \
		>/dev/null 2>&1 || { \
		echo 'error: PYTHON=$(PYTHON) is not a working Python 3.11 or 3.12' \
			'(the ROS 2 Jazzy wheels exist only for those).' >&2; exit 1; }
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	@# A recent pip installs `-e .` as a PEP 660 editable wheel, so the console scripts land
	@# in $(VENV)/bin (an old pip runs `setup.py develop`, which honours setup.cfg's
	@# script_dir and puts them in $(VENV)/lib/biped_gait instead).
	$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip
	$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check \
		-r requirements.txt -e .
	@# Compile the numba kernels once (cached in __pycache__), not inside a timed node start.
	$(VENV)/bin/python -m biped_gait.sim.fast
	touch $@

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q -p no:cacheprovider $(PYTEST_ARGS) test

demo: $(STAMP)
	$(VENV)/bin/python -m biped_gait.ros.demo $(strip $(DEMO_ARGS))

bench: $(STAMP)
	$(VENV)/bin/python benchmarks/run_all.py

soak: $(STAMP)
	$(VENV)/bin/python benchmarks/soak.py

figures: $(STAMP)
	$(VENV)/bin/biped-gait figures --out figures

# Regenerate the checked-in URDFs from config/ (test/test_urdf.py checks them).
urdf: $(STAMP)
	$(VENV)/bin/python -m biped_gait.model.urdf --output urdf/biped.urdf
	$(VENV)/bin/python -m biped_gait.model.urdf --robot rabbit --output urdf/rabbit.urdf

clean:
	rm -rf build install log figures benchmarks/out .pytest_cache .hypothesis *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
