# Quick start on a fresh machine (Python >= 3.11 and make):
#   make demo   installs into .venv and runs the main job on the embedded default
#   make test   installs into .venv and runs the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: demo test install bench clean

$(BIN)/gearbox: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(BIN)/gearbox

install: $(BIN)/gearbox

demo: install
	$(BIN)/gearbox demo --out $(OUT)

test: install
	$(BIN)/python -m pytest -q

bench: install
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) $(OUT) dist build
