# collide — every target sets up what it needs itself.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
DEMO    := demo-out

.PHONY: tables install demo test lint bench samples clean

# `make` alone reproduces the paper's tables (a few minutes); `make demo` and `make test` are the quick ones.
tables: $(STAMP)
	$(BIN)/python bench/tables.py --out tables

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev,sim,cluster]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/collide run samples/logs/demo.parquet --model samples/models/aubo_i5.toml \
	    --truth samples/logs/demo_truth.csv --out $(DEMO)
	@echo "open $(DEMO)/report.html (self-contained); events.mcap replays in Foxglove beside the log"

test: $(STAMP)
	$(BIN)/pytest

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) $(DEMO) .pytest_cache .ruff_cache

samples: $(STAMP)
	$(BIN)/python samples/make_samples.py
