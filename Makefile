# poe_calibration: build, test and demo targets. Everything lives in .venv at the
# repo root; `make setup` creates it from nothing (see README.md, "Building").

SHELL := /bin/bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := test

# The interpreter of .venv: ROS 2 Jazzy's Python, 3.12 (Ubuntu 24.04), where there is
# one (on PATH or from pyenv) that runs, else python3.
PYTHON      ?= $(or $(shell for p in python3.12 $(wildcard $(HOME)/.pyenv/versions/3.12.*/bin/python); do \
                 "$$p" -c 'import sys, venv; assert sys.version_info[:2] == (3, 12)' 2>/dev/null \
                 && { command -v "$$p"; break; }; done),python3)
# The venv every recipe uses; `make test-oldest` runs the same recipes on .venv-oldest.
VENV        := $(CURDIR)/.venv
PY          := $(VENV)/bin/python
PIP         := $(PY) -m pip --disable-pip-version-check --no-input
BUILD_DIR   := $(CURDIR)/build
MSG_PKG     := msg_defs/poe_calibration_msgs
MSG_FILES   := $(shell find $(MSG_PKG) -type f 2>/dev/null)
MIN_CMAKE   := 3.22
JOBS        ?= 2

# Test isolation: each pytest process (each xdist worker) locks its own domain at or
# after ROS_DOMAIN_ID (test/ros_domain.py).
ROS_DOMAIN_ID ?= 42
PYTEST_ARGS ?=
# pytest-xdist workers (the DDS tests mostly wait on the nodes: more than the cores)
TEST_WORKERS ?= 3
# pip constraints over requirements.txt (test-oldest: constraints-oldest.txt)
PIP_CONSTRAINTS ?=
RUFF_PATHS  := $(wildcard poe_calibration test benchmarks launch msg_defs)
# Interface packages the nodes need that the Jazzy wheels lack (control_msgs'
# FollowJointTrajectory, tf2_msgs' TFMessage): where they cannot be imported after the
# ros2 tools' step, make setup builds the definitions in msg_defs/fallback/ (build.py).
FALLBACK_PKGS := control_msgs tf2_msgs

# Stamps live inside .venv, so a new or removed venv re-runs everything.
STAMP_DEPS  := $(VENV)/.stamp-deps
STAMP_MSGS  := $(VENV)/.stamp-msgs
STAMP_SETUP := $(VENV)/.stamp-setup
STAMP_ROS2  := $(VENV)/.stamp-ros2
# The real ros2 command-line tools (ros2 run/param/service/topic/launch), from source:
# installed by make setup when this folder exists (see its README).
ROS2_TOOLS  ?= $(abspath $(CURDIR)/../shared/ros2-tools)
SCRIPTS     := poe-calibrate calibration_node sim_robot
LAUNCH_FILES := $(wildcard launch/*.launch.py)

# Another venv's ROS bootstrapper marker would make our Python skip its own
# library set-up (LD_LIBRARY_PATH): never pass it on.
unexport _ROS_WHEELS_BOOTSTRAP_COMPLETE

# Sets cmake_bin and gen for the rosidl builds: the venv's cmake, else the system's when
# it is MIN_CMAKE or newer, else cmake from PyPI into the venv; Ninja where there is one.
FIND_CMAKE = cmake_bin=$$({ command -v $(VENV)/bin/cmake cmake || true; } | sed -n 1p); \
  if [ -z "$$cmake_bin" ] || [ "$$(printf '%s\n' $(MIN_CMAKE) \
      "$$($$cmake_bin --version | sed -n 1p | awk '{print $$3}')" | sort -V | sed -n 1p)" != $(MIN_CMAKE) ]; then \
    echo "system cmake missing or older than $(MIN_CMAKE): installing cmake from PyPI"; \
    $(PIP) install -q --progress-bar off 'cmake>=$(MIN_CMAKE),<4'; cmake_bin=$(VENV)/bin/cmake; \
  fi; \
  if command -v ninja >/dev/null || [ -x $(VENV)/bin/ninja ]; then \
    PATH=$(VENV)/bin:$$PATH; gen=Ninja; else gen="Unix Makefiles"; fi

.PHONY: setup ros2-tools interface-fallbacks test test-quick test-colcon test-oldest test-under-load lint demo bench bench-peers clean

setup: $(STAMP_SETUP) ros2-tools interface-fallbacks

# 1. the venv and every pip dependency (ROS 2 Jazzy wheels included)
$(STAMP_DEPS): requirements.txt $(PIP_CONSTRAINTS)
	@echo "== setup: Python environment in $(VENV)"
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q --progress-bar off -r requirements.txt \
	  $(if $(PIP_CONSTRAINTS),-c $(PIP_CONSTRAINTS))
	touch $@

# 2. the interface package msg_defs/poe_calibration_msgs, built with rosidl and
#    installed into the venv prefix
$(STAMP_MSGS): $(STAMP_DEPS) $(MSG_FILES)
	@echo "== setup: building $(MSG_PKG) into $(VENV)"
	if ! command -v c++ >/dev/null && ! command -v g++ >/dev/null; then \
	  echo "error: no C++ compiler; install one, e.g. apt-get install -y g++" >&2; exit 1; fi
	$(FIND_CMAKE); \
	rm -rf $(BUILD_DIR)/poe_calibration_msgs; mkdir -p $(BUILD_DIR); \
	export AMENT_PREFIX_PATH=$(VENV); \
	$$cmake_bin -S $(MSG_PKG) -B $(BUILD_DIR)/poe_calibration_msgs -G "$$gen" \
	  -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
	  -DCMAKE_PREFIX_PATH=$(VENV) -DCMAKE_INSTALL_PREFIX=$(VENV) \
	  -DPython3_EXECUTABLE=$(PY) > $(BUILD_DIR)/poe_calibration_msgs.configure.log 2>&1 \
	  || { cat $(BUILD_DIR)/poe_calibration_msgs.configure.log >&2; exit 1; }; \
	$$cmake_bin --build $(BUILD_DIR)/poe_calibration_msgs -j $(JOBS) \
	  > $(BUILD_DIR)/poe_calibration_msgs.build.log 2>&1 \
	  || { cat $(BUILD_DIR)/poe_calibration_msgs.build.log >&2; exit 1; }; \
	$$cmake_bin --install $(BUILD_DIR)/poe_calibration_msgs > /dev/null
	AMENT_PREFIX_PATH=$(VENV) $(PY) -c 'from poe_calibration_msgs.msg import CalibratedModel'
	touch $@

# 3. poe_calibration itself, editable (console scripts land in .venv/bin)
$(STAMP_SETUP): $(STAMP_MSGS) package.xml setup.py setup.cfg $(LAUNCH_FILES)
	@echo "== setup: pip install -e ."
	$(PIP) install -q --progress-bar off --no-deps --no-build-isolation --use-pep517 -e .
	@# pip's editable wheel (PEP 660) leaves data_files out: lay the ament index
	@# marker and share/poe_calibration (package.xml, config/, launch/) by hand, as links
	@# into the work tree, so get_package_share_directory() works as installed.
	mkdir -p $(VENV)/share/ament_index/resource_index/packages $(VENV)/share/poe_calibration
	cp resource/poe_calibration $(VENV)/share/ament_index/resource_index/packages/poe_calibration
	ln -sfn $(CURDIR)/package.xml $(VENV)/share/poe_calibration/package.xml
	rm -rf $(VENV)/share/poe_calibration/config $(VENV)/share/poe_calibration/launch
	ln -sfn $(CURDIR)/config $(VENV)/share/poe_calibration/config
	@# ros2 launch finds launch files with os.walk, which does not enter linked folders
	mkdir -p $(VENV)/share/poe_calibration/launch
	for f in $(LAUNCH_FILES); do ln -sfn $(CURDIR)/$$f $(VENV)/share/poe_calibration/$$f; done
	@# `ros2 run poe_calibration X` runs <prefix>/lib/poe_calibration/X, where colcon
	@# installs the console scripts: link the venv's there too.
	mkdir -p $(VENV)/lib/poe_calibration
	for s in $(SCRIPTS); do \
	  test -x $(VENV)/bin/$$s || { echo "error: console script $$s not in $(VENV)/bin" >&2; exit 1; }; \
	  ln -sfn ../../bin/$$s $(VENV)/lib/poe_calibration/$$s; done
	touch $@

# 4. the real ros2 tools, when ../shared/ros2-tools is there (about a minute, once);
#    without it the tests that need `ros2` are skipped and say why.
ros2-tools: $(STAMP_SETUP)
	@if [ ! -x "$(ROS2_TOOLS)/install.sh" ]; then \
	  echo "== setup: no $(ROS2_TOOLS)/install.sh: the ros2 command is not installed (tests that need it are skipped)"; \
	elif [ ! -f $(STAMP_ROS2) ] || [ "$(ROS2_TOOLS)/install.sh" -nt $(STAMP_ROS2) ]; then \
	  echo "== setup: the ros2 tools from $(ROS2_TOOLS)"; \
	  "$(ROS2_TOOLS)/install.sh" $(VENV) 2>&1 | { grep -v "^WARNING: Location" || true; }; \
	  touch $(STAMP_ROS2); fi

# 5. control_msgs and tf2_msgs where step 4 did not bring them (no ros2 tools): the
#    interfaces the nodes use, from msg_defs/fallback/ (same type hashes), built into
#    the venv prefix only when their import fails; never where the real ones are.
interface-fallbacks: ros2-tools
	@$(FIND_CMAKE); \
	$(PY) msg_defs/fallback/build.py --venv $(VENV) --build-dir $(BUILD_DIR) \
	  --cmake "$$cmake_bin" --generator "$$gen" --jobs $(JOBS) $(FALLBACK_PKGS)

# pytest, then ruff; fails if either fails (pytest's exit 5, no tests, included).
test: setup
	@log_dir=$$(mktemp -d "$${TMPDIR:-/tmp}/poe_calibration-ros-log.XXXXXX"); rc=0; \
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=$(ROS_DOMAIN_ID) \
	ROS_LOG_DIR=$$log_dir AMENT_PREFIX_PATH=$(VENV) POE_ROS2_TOOLS=$(ROS2_TOOLS) \
	  $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup --durations=15 test \
	  $(PYTEST_ARGS) || rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "error: pytest collected no tests (exit 5)" >&2; fi; \
	echo "== ruff check $(RUFF_PATHS)"; \
	$(VENV)/bin/ruff check $(RUFF_PATHS) || { [ $$rc -ne 0 ] || rc=1; }; \
	exit $$rc

# Everything but the tests that talk to nodes over DDS (marked dds by test/conftest.py):
# the maths, the files, the CLI and the bags, in a fraction of the time.
test-quick: setup
	@$(MAKE) --no-print-directory test PYTEST_ARGS='-m "not dds" $(PYTEST_ARGS)'

# -- the suite on Ubuntu 24.04's library versions (what Jazzy users have) -----------------
# The same recipes on a second venv with constraints-oldest.txt. matplotlib 3.6.3 has
# wheels for CPython <= 3.11 only (Ubuntu builds its own for its 3.12), so this venv takes
# a Python 3.11: pyenv's, else python3.11 on PATH, else python3 (with a note).
OLDEST_VENV   := $(CURDIR)/.venv-oldest
OLDEST_PYTHON ?= $(or $(lastword $(sort $(wildcard $(HOME)/.pyenv/versions/3.11.*/bin/python))),$(shell command -v python3.11 2>/dev/null))

test-oldest:
	@py='$(OLDEST_PYTHON)'; if [ -z "$$py" ]; then py=python3; \
	  echo "note: no Python 3.11 (pyenv or python3.11 on PATH): $(OLDEST_VENV) uses python3"; fi; \
	echo "== test-oldest: $$("$$py" --version) with $$(grep -v '^#' constraints-oldest.txt | xargs)"; \
	$(MAKE) --no-print-directory test VENV=$(OLDEST_VENV) BUILD_DIR=$(CURDIR)/build-oldest \
	  PYTHON="$$py" PIP_CONSTRAINTS=$(CURDIR)/constraints-oldest.txt

# -- the suite with one busy process per core, three runs that must all pass ----------------
# (benchmarks/test_under_load.py; RECORD=benchmarks/TESTS.md appends the times there)
LOAD_RUNS ?= 3
RECORD    ?=
test-under-load: setup
	$(PY) benchmarks/test_under_load.py --runs $(LOAD_RUNS) $(if $(RECORD),--record $(RECORD)) \
	  $(if $(PYTEST_ARGS),--note "PYTEST_ARGS=$(PYTEST_ARGS)") -- $(MAKE) --no-print-directory test
# The package as a ROS user builds it: a colcon workspace with this repository as
# src/poe_calibration (a link), both packages built with colcon from PyPI on top of the
# venv's ROS wheels, the install sourced (it must come first in the ament index), then
# `colcon test`: the whole pytest suite, the nodes run from
# install/poe_calibration/lib/poe_calibration. CI runs it after make test.
COLCON_WS   := $(BUILD_DIR)/colcon_ws
test-colcon: setup
	@# colcon, and rosdep for test_packaging's check of the dependency keys
	$(PY) -c 'import colcon_core, rosdep2' 2>/dev/null || \
	  $(PIP) install -q --progress-bar off 'colcon-common-extensions>=0.3,<0.4' 'rosdep>=0.25,<1' \
	  2>&1 | { grep -v "^WARNING: Location" || true; }
	rm -rf $(COLCON_WS); mkdir -p $(COLCON_WS)/src; ln -s $(CURDIR) $(COLCON_WS)/src/poe_calibration
	@log_dir=$$(mktemp -d "$${TMPDIR:-/tmp}/poe_calibration-colcon-log.XXXXXX"); \
	cd $(COLCON_WS) && export PATH=$(VENV)/bin:$$PATH AMENT_PREFIX_PATH=$(VENV) \
	  CMAKE_PREFIX_PATH=$(VENV) ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
	  ROS_DOMAIN_ID=$(ROS_DOMAIN_ID) ROS_LOG_DIR=$$log_dir POE_ROS2_TOOLS=$(ROS2_TOOLS); \
	colcon build --base-paths src/poe_calibration src/poe_calibration/msg_defs/poe_calibration_msgs \
	  --cmake-args -DPython3_EXECUTABLE=$(PY) -DBUILD_TESTING=OFF; \
	set +u; source install/setup.bash; set -u; \
	prefix=$$($(PY) -c 'import ament_index_python as a; print(a.get_package_prefix("poe_calibration"))'); \
	test "$$prefix" = $(COLCON_WS)/install/poe_calibration; \
	colcon test --packages-select poe_calibration --event-handlers console_direct+ \
	  --pytest-args -q $(PYTEST_ARGS); \
	colcon test-result --verbose

# ruff, then mypy over the package (mypy.ini); not part of `make test`, which stays quick.
lint: setup
	$(VENV)/bin/ruff check $(RUFF_PATHS)
	$(VENV)/bin/mypy --config-file mypy.ini

# DEMO_OUTPUT=DIR keeps the demo's session there (default: a new folder under $TMPDIR,
# kept and printed)
DEMO_OUTPUT ?=
demo: setup
	AMENT_PREFIX_PATH=$(VENV) $(PY) -m poe_calibration.ros.demo $(if $(DEMO_OUTPUT),--output $(DEMO_OUTPUT))

bench: setup
	AMENT_PREFIX_PATH=$(VENV) $(PY) benchmarks/run.py

# Side-by-side against FIGAROH, pybotics, robotkinecal: one venv per peer under
# benchmarks/peers/.venvs (not part of make test); see benchmarks/peers/README.md.
bench-peers: setup
	AMENT_PREFIX_PATH=$(VENV) PYTHON=$(PYTHON) $(PY) benchmarks/peers/run.py

# Removes what make setup builds; never touches data, config or results.
clean:
	rm -rf $(VENV) $(BUILD_DIR) $(OLDEST_VENV) build-oldest install log .pytest_cache \
	  .ruff_cache .mypy_cache *.egg-info
	find poe_calibration test benchmarks -name __pycache__ -type d -prune -exec rm -rf {} + 2>/dev/null || true
