# make demo  - set up .venv (if needed) and run the paper's control test
# make test  - set up .venv (if needed), lint (ruff, import layers), and run the test suite
# make test-fast - the same without the tests marked slow (the edit-test loop; CI runs make test)
# Both are idempotent: the install step reruns only when pyproject.toml changes.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell sha1sum pyproject.toml | cut -c1-12)
PYTEST_ARGS ?= -n 2

.PHONY: setup demo test test-fast lint format clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e ".[test]"
	@rm -f $(VENV)/.installed-*
	@touch $(STAMP)

demo: setup
	$(PY) -m softarm_drake.simulate --out out/simulate

lint: setup
	$(VENV)/bin/ruff check softarm_drake tests benchmarks
	$(VENV)/bin/ruff format --check softarm_drake tests benchmarks
	$(VENV)/bin/lint-imports --no-cache

format: setup
	$(VENV)/bin/ruff format softarm_drake tests benchmarks
	$(VENV)/bin/ruff check --fix softarm_drake tests benchmarks

test: lint
	$(PY) -m pytest $(PYTEST_ARGS)

test-fast: lint
	$(PY) -m pytest $(PYTEST_ARGS) -m "not slow"

clean:
	rm -rf out .pytest_cache .ruff_cache
