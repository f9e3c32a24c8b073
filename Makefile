# Every target does its own set-up: a fresh clone needs nothing but python3 >= 3.11.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench soak clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	MPLBACKEND=Agg $(BIN)/companion sitl configs/default_mission.toml --speedup 10 \
	    --plot out/sitl/default_mission.png --json out/sitl/default_mission.json --trace out/sitl/traces \
	    --log-dir out/sitl/logs
	@echo "summary: out/sitl/default_mission.json  plot: out/sitl/default_mission.png"
	@echo "ground truth: out/sitl/traces/default_mission.csv  tlog and decision log: out/sitl/logs/"

test: lint
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

# ruff over the whole tree; mypy over the core and the protocol layer (pyproject.toml's [tool.mypy] files)
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: $(STAMP)
	@for script in benchmarks/bench_*.py; do echo "== $$script"; $(BIN)/python $$script || exit 1; done

# One simulated hour of endless random traffic (a few minutes); prints the figures, plots out/soak/soak.png
soak: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python benchmarks/soak.py --out out/soak

clean:
	rm -rf $(VENV) out .pytest_cache
