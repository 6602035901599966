# The two front doors: `make demo` and `make test`. Both set up .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test demo lint bench reproduce-osm-context fuzz catalogue clean segmenter

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/python -m pytest

demo: $(STAMP)
	$(BIN)/interkey demo

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

# Speed measurements (medians, one core); each script prints the machine it ran on.
bench: $(STAMP)
	$(BIN)/python -m pip install -q -e '.[test,bench]'
	$(BIN)/python -m benchmarks.bench_imprints
	$(BIN)/python -m benchmarks.bench_describe
	$(BIN)/python -m benchmarks.bench_match
	$(BIN)/python -m benchmarks.bench_build
	$(BIN)/python -m benchmarks.bench_lidar
	$(BIN)/python -m benchmarks.bench_sim
	$(BIN)/python -m benchmarks.bench_pipeline
	$(BIN)/python -m benchmarks.bench_readers
	$(BIN)/python -m benchmarks.bench_osm_context

# OSM Context reproduced from its authors' released real-scan descriptors (needs ../shared/data).
reproduce-osm-context: $(STAMP)
	$(BIN)/python -m benchmarks.reproduce_osm_context --sequences 06,07,00,02,05,08

# The shipped segmentation model, retrained on the labelled real KITTI scans of ../shared/data
# (a few minutes on 2 cores); then its leave-one-sequence-out evaluation: docs/studies/segmenter.md.
segmenter: $(STAMP)
	$(BIN)/python -m pip install -q -e '.[segment]'
	nice -n 10 $(BIN)/python -m interkey.segment.train --data ../shared/data/real_kitti/sequences

# The readers' fuzzers at FUZZ times the budget of `make test`, randomly seeded, with the number
# of examples each reader got (hypothesis statistics); see docs/reliability.md.
FUZZ ?= 50
# Under a 16 GB address-space limit: a reader that believes a mutated header fails the fuzzer
# with MemoryError instead of taking the (shared) machine down.
fuzz: $(STAMP)
	ulimit -v 16000000; INTERKEY_FUZZ=$(FUZZ) $(BIN)/python -m pytest tests/test_fuzz.py --hypothesis-show-statistics -q

# Every row of the hostile-input catalogue through the real `interkey` script, and the signals.
catalogue: $(STAMP)
	$(BIN)/python tests/catalogue.py

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info .pytest_cache
