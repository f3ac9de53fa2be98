# Set-up and everyday commands. `make demo` and `make test` work on a fresh machine:
# they create .venv with Python >= 3.12 and install the locked dependencies first.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow lint docs check-install bench bench-quick bench-lock lock clean-venv notebooks

$(STAMP): requirements.lock pyproject.toml
	@test -x $(PY) || "$$(sh scripts/find-python.sh)" -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/bayes-modirl demo

# The fast tier in one worker process per core (pytest-xdist), each test file in one worker
# (its module fixtures built once); `pytest` alone runs it in one process.
test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -n auto --dist loadfile

test-slow: $(STAMP)
	$(PY) -m pytest -m slow

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

# The API reference and the pages of docs/ as HTML (docs/_build/html/index.html). Every
# warning fails, a cross reference to a name that does not exist among them.
docs: $(STAMP)
	rm -rf docs/_build docs/api
	$(PY) -m sphinx -b html -W --keep-going -n -q docs docs/_build/html
	@echo "docs/_build/html/index.html"

# The user's path: build the wheel, install it into a throwaway venv outside the checkout, run
# demo --quick and a fit from an empty folder, check the installed package's files unchanged.
check-install: $(STAMP)
	bash scripts/check_install.sh

# Benchmarks (docs/performance.md). PyMC, the NUTS comparison's peer, lives in its own
# environment .venv-bench, pinned by benchmarks/requirements.lock, so that it never enters
# requirements.lock. BENCH_ARGS passes options, e.g. `make bench BENCH_ARGS="--only gridwalk"`.
BENCH_VENV := .venv-bench
BENCH_STAMP := $(BENCH_VENV)/.installed

$(BENCH_STAMP): benchmarks/requirements.lock
	@test -x $(BENCH_VENV)/bin/python || "$$(sh scripts/find-python.sh)" -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(BENCH_VENV)/bin/python -m pip install --quiet -r benchmarks/requirements.lock
	@touch $(BENCH_STAMP)

bench: $(STAMP) $(BENCH_STAMP)
	$(PY) benchmarks/run.py --pymc-python $(BENCH_VENV)/bin/python $(BENCH_ARGS)

bench-quick: $(STAMP) $(BENCH_STAMP)
	$(PY) benchmarks/run.py --quick --pymc-python $(BENCH_VENV)/bin/python --out out/bench-quick.json $(BENCH_ARGS)

# Re-resolve the benchmark environment (PyMC's newest release) into benchmarks/requirements.lock.
bench-lock:
	rm -rf .benchlockvenv && "$$(sh scripts/find-python.sh)" -m venv .benchlockvenv
	.benchlockvenv/bin/pip install --quiet pymc
	( echo '# Exact versions of the benchmark-only environment .venv-bench (PyMC for the NUTS comparison).'; \
	  echo '# Made with Python 3.12 by `make bench-lock`; `make bench` installs from it. Not a runtime or test dependency.'; \
	  .benchlockvenv/bin/pip freeze --all | grep -v "^pip==" ) > benchmarks/requirements.lock
	rm -rf .benchlockvenv

# Re-resolve the newest versions allowed by pyproject.toml and write them to requirements.lock.
lock:
	rm -rf .lockvenv && "$$(sh scripts/find-python.sh)" -m venv .lockvenv
	.lockvenv/bin/pip install --quiet setuptools && .lockvenv/bin/pip install --quiet -e '.[test,docs,cluster]'
	( echo '# Exact versions of every package in the development environment (runtime, tests, notebooks, docs, cluster).'; \
	  echo '# Made with Python 3.12 by `make lock`; `make` installs from it so a fresh machine reproduces results.'; \
	  .lockvenv/bin/pip freeze --all --exclude-editable | grep -v "^pip==" ) > requirements.lock
	rm -rf .lockvenv

clean-venv:
	rm -rf $(VENV)

notebooks: $(STAMP)
	$(PY) scripts/run_notebooks.py
