# Set-up and the two user-facing commands: `make demo`, `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test lint openapi bench clean chromium

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,dask]'
	touch $(STAMP)

demo: install
	$(BIN)/python -m service.demo

# Debian's chromium for the /viewer screenshot test (a no-op when present; skips when not root).
chromium:
	bash scripts/ensure-chromium.sh

test: install chromium
	$(BIN)/python -m pytest -q

lint: install
	$(BIN)/ruff check service worker tests bench

openapi: install
	$(BIN)/python -m service.openapi_dump openapi/openapi.json

# Every figure in the README comes from one of these (they print their tables).
bench: install
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/python bench/carve.py
	$(BIN)/python bench/skeleton.py
	$(BIN)/python bench/accuracy.py
	$(BIN)/python bench/service.py
	$(BIN)/python bench/throughput.py

clean:
	rm -rf $(VENV) build *.egg-info
