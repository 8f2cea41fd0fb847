# Two commands a fresh machine needs: `make demo` and `make test`. Each creates .venv and
# installs what it needs (the package, its extras dev and dask) the first time.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
INSTALLED := $(VENV)/.installed
DEMO_DIR ?= demo_output

.PHONY: demo test lint install clean browser

install: $(INSTALLED)

$(INSTALLED): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev,dask]"
	touch $(INSTALLED)

# The whole study of configs/study_default.toml: seven synthetic subjects through every stage
# on the default model, to $(DEMO_DIR)/report/report.md.
demo: $(INSTALLED)
	$(BIN)/histact study configs/study_default.toml --out $(DEMO_DIR)

lint: $(INSTALLED)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# The report's browser test (tests/test_report.py) opens report.html in Debian's Chromium:
# installed here with apt-get when missing (as root, CI's case); where that cannot be done the
# test skips, saying why, and the rest of the suite runs.
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  echo "make: installing Debian's chromium for the report's browser test"; \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	    chromium >/dev/null; } \
	  || echo "make: chromium could not be installed: the browser test will skip"; }

# pytest's exit code 5 (no test collected) fails like any other non-zero code.
test: lint browser
	$(BIN)/python -m pytest

clean:
	rm -rf $(VENV) $(DEMO_DIR)
