# vaplan — two-command quick start: `make run`, `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# MuJoCo renders offscreen through EGL (no display on servers and CI).
export MUJOCO_GL ?= egl

.PHONY: run test bench lint clean install

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[all,test]'
	$(VENV)/bin/vaplan warm-up  # compile every kernel the commands use into Numba's cache, once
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
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/mypy

clean:
	rm -rf $(VENV) build dist *.egg-info src/*.egg-info .pytest_cache
	-$(MAKE) -C firmware clean
