# The two commands of the README: `make demo` (a short co-design run) and `make test` (the suite).
# Both create the virtual environment themselves on a fresh machine.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Set to a PyTorch wheel index (e.g. https://download.pytorch.org/whl/cpu) on machines without the
# local CPU wheel, so that torch==2.13.0 comes as the CPU build rather than the multi-GB CUDA one.
TORCH_INDEX ?=
DEMO_OUT ?= runs/demo
# The robot's companion computer: a venv with the robot side only (no MuJoCo, torch ...); the
# systemd unit (examples/rhex-robot.service) runs $(ROBOT_VENV)/bin/rhex-robot.
ROBOT_VENV ?= .venv-robot
# MuJoCo's offscreen backend: EGL on Linux (headless); on macOS MuJoCo refuses EGL and picks CGL
# itself, so nothing is set there. An MUJOCO_GL already in the environment always wins.
UNAME_S ?= $(shell uname -s)
ifeq ($(UNAME_S),Linux)
GL_ENV := MUJOCO_GL=$${MUJOCO_GL:-egl}
else
GL_ENV :=
endif

.PHONY: demo test lint install robot-install clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=23.1"
ifneq ($(strip $(TORCH_INDEX)),)
	$(BIN)/python -m pip install --quiet --index-url $(TORCH_INDEX) -c constraints.txt torch
endif
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[all]"
	touch $(STAMP)

# A short co-design run on flat with the built-in defaults (BO, efficiency, one worker per core);
# a second `make demo` starts afresh. It ends by printing where the outputs are. Its robust
# selection is cheap (2 candidates x 3 jittered copies: 6 trials more than the 20).
DEMO_TRIALS ?= 20
demo: $(STAMP)
	rm -rf $(DEMO_OUT)
	$(GL_ENV) $(BIN)/rhex-codesign optimize --terrain flat --trials $(DEMO_TRIALS) --robust-top 2 --robust-copies 3 --out $(DEMO_OUT)

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP)
	$(BIN)/ruff check .
	$(GL_ENV) $(BIN)/python -m pytest

# On the robot: `make robot-install`, then `$(ROBOT_VENV)/bin/rhex-robot --help`. A copy of the
# package (not editable), so the checkout can be updated without touching the running robot.
robot-install: $(ROBOT_VENV)/.installed

$(ROBOT_VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(ROBOT_VENV)
	$(ROBOT_VENV)/bin/python -m pip install --quiet --upgrade "pip>=23.1"
	$(ROBOT_VENV)/bin/python -m pip install --quiet ".[robot]"
	touch $@
	@echo "robot side installed: $(ROBOT_VENV)/bin/rhex-robot"

clean:
	rm -rf $(VENV) $(ROBOT_VENV) .pytest_cache .ruff_cache
