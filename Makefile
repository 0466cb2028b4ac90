# Vantage: `make run` and `make test` do all set-up on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SCENARIO ?= scenarios/multi_target_2cams.yaml

.PHONY: run test browser bench scenes picture clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	@# compile the numba kernels once (~12 s), into their cache, rather than in the first run's processes
	$(BIN)/vantage features scenarios/cube_two_cameras.yaml --out /dev/null --no-cache > /dev/null
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/vantage run $(SCENARIO) --out out
	$(BIN)/vantage trace out/trace.jsonl

test: $(STAMP) browser
	$(BIN)/python -m pytest -q -n auto --dist loadgroup

# Debian's chromium for tests/test_browser.py, installed as root where it is missing (the test skips,
# saying why, where it cannot be)
browser:
	@command -v chromium > /dev/null || [ "$$(id -u)" != 0 ] || \
	  (export DEBIAN_FRONTEND=noninteractive; apt-get install -y -q chromium > /dev/null 2>&1 || \
	   (apt-get update -q > /dev/null 2>&1 && apt-get install -y -q chromium > /dev/null 2>&1)) || \
	  echo "make: could not install chromium; tests/test_browser.py will skip"

bench: $(STAMP)
	$(BIN)/python bench/visibility.py
	$(BIN)/python bench/bus.py
	$(BIN)/python bench/optimum.py
	$(BIN)/python bench/scale.py
	$(BIN)/python bench/learning.py
	$(BIN)/python bench/chaos.py
	$(BIN)/python bench/search.py
	$(BIN)/python bench/simulate.py
	$(BIN)/python bench/tables.py

scenes: $(STAMP)
	$(BIN)/python scenarios/generate.py

# docs/negotiation.png, the README's picture: a fresh run (no case base), drawn headless
picture: $(STAMP)
	rm -rf out/picture
	$(BIN)/vantage run scenarios/multi_target_3cams.yaml --out out/picture --rerun save
	$(BIN)/vantage replay out/picture/trace.jsonl --rrd out/picture/replay.rrd --png docs/negotiation.png

clean:
	rm -rf out $(VENV)
