# Set-up and everyday commands. `make demo` and `make test` work on a fresh machine:
# they create .venv with Python >= 3.12 and install the locked dependencies first.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow lint bench lock clean-venv notebooks

$(STAMP): requirements.lock pyproject.toml
	@test -x $(PY) || "$$(sh scripts/find-python.sh)" -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/bayes-modirl demo

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest

test-slow: $(STAMP)
	$(PY) -m pytest -m slow

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

bench: $(STAMP)
	$(PY) benchmarks/inference_bench.py

# Re-resolve the newest versions allowed by pyproject.toml and write them to requirements.lock.
lock:
	rm -rf .lockvenv && "$$(sh scripts/find-python.sh)" -m venv .lockvenv
	.lockvenv/bin/pip install --quiet setuptools && .lockvenv/bin/pip install --quiet -e '.[test]'
	( echo '# Exact versions of every package in the development environment (runtime, tests, notebooks).'; \
	  echo '# Made with Python 3.12 by `make lock`; `make` installs from it so a fresh machine reproduces results.'; \
	  .lockvenv/bin/pip freeze --all --exclude-editable | grep -v "^pip==" ) > requirements.lock
	rm -rf .lockvenv

clean-venv:
	rm -rf $(VENV)

notebooks: $(STAMP)
	$(PY) scripts/run_notebooks.py
