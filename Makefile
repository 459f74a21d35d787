# Quickstart: `make demo`, then `make test`. Both build .venv from nothing (Python >= 3.10, pip, gcc).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: demo test lint bench clean

$(BIN)/segarm: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $@

demo: $(BIN)/segarm
	$(BIN)/segarm demo --num-segments 4 --episodes 5 --gif demo.gif

test: $(BIN)/segarm
	$(BIN)/python -m pytest -n 2 -q

lint: $(BIN)/segarm
	$(BIN)/ruff check .

bench: $(BIN)/segarm
	$(BIN)/python benchmarks/env_step.py

clean:
	rm -rf $(VENV) demo.gif
