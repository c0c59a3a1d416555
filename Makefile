# vaplan — two-command quick start: `make run`, `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DOCS_STAMP := $(VENV)/.installed-docs
# MuJoCo renders offscreen through EGL (no display on servers and CI).
export MUJOCO_GL ?= egl

.PHONY: run test bench lint docs clean install

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[all,test]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/vaplan levels examples/disinfection.yaml --plot disinfection_levels.png

test: $(STAMP)
	if [ -f firmware/Makefile ]; then $(MAKE) -C firmware test; fi
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m benchmarks

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks docs
	$(VENV)/bin/mypy

$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[docs]'
	touch $(DOCS_STAMP)

# The documentation site: the guides and the API reference; warnings are errors, every reference
# into vaplan must resolve. Open docs/_build/html/index.html.
docs: $(DOCS_STAMP)
	$(PY) -m sphinx -b html -n -W --keep-going -q docs docs/_build/html

clean:
	rm -rf $(VENV) build dist *.egg-info src/*.egg-info .pytest_cache docs/_build docs/api
	-$(MAKE) -C firmware clean
