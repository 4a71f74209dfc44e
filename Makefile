# Two entry points for a fresh machine: `make demo` and `make test`. Both create .venv.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test test-slow test-all bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

# One episode on pick-to-bin's defaults (MLMA-DAML++ from the shipped checkpoint, a human demo,
# a held-out bin appearance), shown live in Meshcat and saved to out/pick_to_bin.html.
demo: $(STAMP)
	$(BIN)/pick-to-bin --episodes 1 --seed 0 --html out/pick_to_bin.html --json out/pick_to_bin.json

# The installed pytest script, not `python -m pytest` (which puts the checkout on sys.path): the
# tests import the installed package. `test` leaves out the tests marked slow (pyproject.toml's
# addopts); `test-slow` runs only those (exit code 5, none collected, passes); `test-all` both.
test: $(STAMP)
	$(BIN)/pytest -q

test-slow: $(STAMP)
	$(BIN)/pytest -q -m slow || test $$? -eq 5

test-all: $(STAMP)
	$(BIN)/pytest -q -m "slow or not slow"

bench: $(STAMP)
	$(BIN)/python bench/bench_pick_to_bin.py --episodes 50

clean:
	rm -rf $(VENV) out
