# Set-up and the main jobs. Each target creates the virtual environment it needs.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed

.PHONY: setup demo test lint bench fmus clean chromium

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

# Byte-code of the project's own modules, written once: an editable install has none, and
# with PYTHONDONTWRITEBYTECODE set (as on this machine) every process would compile every
# module again at start-up (about 0.13 s of CPU per `hilbench run`). Incremental.
fmus: setup
	$(BIN)/python -m compileall -q controllers hil testbench fmus benchmarks campaigns
	$(BIN)/hilbench build

demo: fmus
	$(BIN)/python -m testbench.demo

lint: setup
	$(BIN)/ruff check .
	$(BIN)/mypy

# headless Chromium for the report test (Debian's package; needs root, as CI has); waits for
# the package lock if another install holds it (two CI runs side by side)
chromium:
	@command -v chromium >/dev/null 2>&1 || (apt-get -o DPkg::Lock::Timeout=600 update -qq && \
	  apt-get -o DPkg::Lock::Timeout=600 install -y -qq chromium)

test: fmus lint chromium
	$(BIN)/python -m pytest -q -rs

bench: fmus
	$(BIN)/python -m benchmarks

clean:
	rm -rf fmus/_build runs .pytest_cache
