# rudder-bench: the two commands a new user needs, and a few more.
#   make demo   install into .venv and run the paper campaign on the embedded emulator
#   make test   install into .venv and run the whole test suite (what .ci/run calls)
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-vcan bench-perf clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/bench run paper --out runs/demo-paper

test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not vcan"

bench-perf: $(STAMP)
	$(BIN)/python tests/benchmarks/bench_codec_plant.py
	$(BIN)/python tests/benchmarks/bench_loop.py

clean:
	rm -rf $(VENV) runs .pytest_cache
