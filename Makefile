# collide — every target sets up what it needs itself.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
DEMO    := demo-out

TYPES   := build/types

.PHONY: tables install demo test check lint bench samples clean

# `make` alone reproduces the paper's tables (a few minutes); `make demo` and `make test` are the quick ones.
tables: $(STAMP)
	$(BIN)/python bench/tables.py --out tables

install: $(STAMP)

# editable, so the tests run the working tree; setuptools says "Editable installation" of every such install,
# which is all it says here (the package data is declared the supported way): that one line is left out
$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	PYTHONWARNINGS="ignore:Editable installation" $(BIN)/pip install --quiet -e '.[dev,sim,cluster]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/collide run samples/logs/demo.parquet --model samples/models/aubo_i5.toml \
	    --truth samples/logs/demo_truth.csv --out $(DEMO)
	@echo "open $(DEMO)/report.html (self-contained); events.mcap replays in Foxglove beside the log"

# every core (pytest-xdist); -rs (pyproject.toml) prints why a test skipped (no browser, no Node.js)
test: $(STAMP)
	$(BIN)/pytest -n auto --dist loadgroup

# the edit loop: every test but the slow ones (subprocesses, Dask, simulations, calibrations)
check: $(STAMP)
	$(BIN)/pytest -n auto --dist loadgroup -m "not slow"

# ruff, then mypy on the package as it installs: ftcollide is pipeline/ with cli/ inside it, so mypy reads
# a tree of links with those names (it names a module by its folder)
lint: $(STAMP)
	$(BIN)/ruff check .
	rm -rf $(TYPES) && mkdir -p $(TYPES)/ftcollide
	for f in pipeline/*.py pipeline/*/; do ln -s "$(CURDIR)/$${f%/}" $(TYPES)/ftcollide/; done
	ln -s "$(CURDIR)/cli" $(TYPES)/ftcollide/cli
	cd $(TYPES) && $(CURDIR)/$(BIN)/mypy --config-file $(CURDIR)/pyproject.toml -p ftcollide

bench: $(STAMP)
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) $(DEMO) $(TYPES) .pytest_cache .ruff_cache .mypy_cache

samples: $(STAMP)
	$(BIN)/python samples/make_samples.py
