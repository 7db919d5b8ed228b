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

.PHONY: demo test lint install clean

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
# a second `make demo` starts afresh. It ends by printing where the outputs are.
DEMO_TRIALS ?= 20
demo: $(STAMP)
	rm -rf $(DEMO_OUT)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/rhex-codesign optimize --terrain flat --trials $(DEMO_TRIALS) --out $(DEMO_OUT)

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP)
	$(BIN)/ruff check .
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
