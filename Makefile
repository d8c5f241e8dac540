# collide — every target sets up what it needs itself.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
DEMO    := demo-out

.PHONY: install demo test lint bench samples clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev,sim]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/collide compensate samples/logs/demo.parquet --model samples/models/aubo_i5.toml \
	    -o $(DEMO)/residual.parquet
	$(BIN)/collide locate $(DEMO)/residual.parquet --model samples/models/aubo_i5.toml \
	    -o $(DEMO)/events.json
	@echo "demo outputs in $(DEMO)/: residual.parquet, events.json, events.csv"
	@echo "ground truth of the sample: samples/logs/demo_truth.csv"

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
