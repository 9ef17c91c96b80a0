# nnsos: `make demo` and `make test` work on a fresh machine (they create .venv and install everything).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export OMP_NUM_THREADS := 1

.PHONY: demo docs lint test test-slow fuzz bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test,bench,torch,mosek,cluster,onnx,control,docs]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/nnsos example msd

# the import contract (layers point down, pyproject [tool.importlinter]) and the type check ([tool.mypy])
lint: $(STAMP)
	$(VENV)/bin/lint-imports
	$(VENV)/bin/mypy

# the documentation site (docs/, mkdocs.yml), warnings as errors
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet --site-dir site

test: $(STAMP) lint docs
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

fuzz: $(STAMP)
	NNSOS_FUZZ_EXAMPLES=10000 $(PY) -m pytest -q -m fuzz

bench: $(STAMP)
	$(PY) -m pip install -q -e ".[peers]"
	$(VENV)/bin/nnsos bench

clean:
	rm -rf $(VENV) results .pytest_cache .hypothesis
