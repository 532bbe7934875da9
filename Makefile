# Set-up is part of every target: a fresh machine needs only `make run` or `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test fmus browser openssl lint bench

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

fmus: $(STAMP)
	$(BIN)/exotwin fmus build > build-fmus.log 2>&1 || (cat build-fmus.log; exit 1)
	@echo "FMUs built in build/fmus (log: build-fmus.log)"

# Debian's Chromium for the browser tests; Playwright cannot download browsers here.
browser:
	@command -v chromium >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq chromium)

# openssl makes the certificates of the TLS test (tests/test_config.py).
openssl:
	@command -v openssl >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq openssl)

run: fmus
	$(BIN)/exotwin serve

test: fmus browser openssl
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup  # groups: tests/conftest.py

# ruff, then the import contracts in pyproject.toml (layers fmus <- sessions <- server <- twin)
lint: $(STAMP)
	$(BIN)/ruff check fmus server sessions twin tests
	$(BIN)/lint-imports

bench: fmus
	$(BIN)/exotwin bench
