# The two entry points of the README. Both create .venv when it is missing and
# (re)install the project into it, so a fresh machine needs nothing by hand.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
HOST ?= 127.0.0.1
PORT ?= 8000

.PHONY: run test setup web bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

web/node_modules/.installed: web/package.json web/package-lock.json
	cd web && npm ci --no-audit --no-fund --silent
	touch $@

setup: $(STAMP) web/node_modules/.installed

run: setup
	@echo "reconcell: open http://$(HOST):$(PORT)/ in your browser (Ctrl-C stops)"
	$(BIN)/reconcell serve --host $(HOST) --port $(PORT)

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/reconcell bench loop

clean:
	rm -rf $(VENV) web/node_modules
