# Two entry points, each does the whole set-up on a fresh machine:
#   make demo   -> one episode on the embedded default, writes a run folder with a figure
#   make test   -> the whole test suite
PYTHON ?= python3
VENV   ?= .venv
# The CPU wheel of this version is what the dev machines keep on disk; override on a GPU box,
# e.g. `make TORCH_SPEC="torch==2.13.0 --index-url ..."`.
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin

.PHONY: setup demo test lint bench

$(BIN)/online-gpis: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q $(TORCH_SPEC)
	$(BIN)/pip install -q -e ".[test,ray]"
	touch $@

setup: $(BIN)/online-gpis

demo: setup
	$(BIN)/online-gpis run --task peg-t --method gpis --seed 0 --out runs/demo

test: setup
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check src tests benchmarks scripts

bench: setup
	OMP_NUM_THREADS=1 $(BIN)/python benchmarks/bench_gpis.py
