# The two commands of the README: `make repro` and `make test`. Both set up .venv from
# environment.lock first (only when the lock or pyproject changed).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PROFILE ?= default
# Stages run at once by `make repro`: the cores here (independent train stages are most of the
# pipeline and each is single-threaded). JOBS=1 is plain `dvc repro`.
JOBS ?= $(shell nproc 2>/dev/null || echo 1)
# The Fig. 4 and budget-study stages (several seeds each; the budget study's runs 8x the default
# budget) are the longest: started first, they do not make the last wave alone.
REPRO := $(if $(filter 1,$(JOBS)),$(BIN)/dvc repro,$(BIN)/python -m lain.dispatch --jobs $(JOBS) --first 'train_fig4@*' --first 'train_budget@*')
# The installer the venv is built with, installed first: it picks the same packages as the pip
# that `python -m venv` brings (23.2 here; `pip freeze` identical), but resolves the lock's 200-odd
# pins in less than half the time (47 s against 110 s on B), most of it spent matching wheel
# tags on one core.
PIP_VERSION := 26.3.1
# dvc stages call papermill and python from the venv.
export PATH := $(abspath $(BIN)):$(PATH)

.PHONY: venv repro test test-unit test-notebooks test-pipeline bench lock clean-venv nbval-refs

$(STAMP): environment.lock pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check pip==$(PIP_VERSION)
	$(BIN)/pip install --quiet --disable-pip-version-check --no-compile -r environment.lock
	# Byte-compiled on every core (pip does it on one), the packages' own test suites left out
	# (nothing imports them; a quarter of the files). Only a cache: a file that does not compile
	# for this Python (torch ships one for 3.12) is compiled, or fails, where imported.
	$(BIN)/python -m compileall -q -j 0 -x '/tests?/' $(VENV)/lib > /dev/null || true
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(BIN)/dvc config core.analytics false
	touch $(STAMP)

venv: $(STAMP)

# Select the profile (smoke | default | paper): profile.yaml (what dvc.yaml reads: the profile's
# name and the lists its matrix stages expand) is rewritten only when it changes.
profile.yaml: FORCE venv
	$(BIN)/python -m lain.experiments $(PROFILE)

# dvc runs one stage at a time; with JOBS > 1, lain.dispatch hands the stale stages to a Dask
# LocalCluster of JOBS workers, each stage still run and recorded by `dvc repro --single-item`
# (same outputs byte for byte, tests/test_dispatch.py). Then the README's results block is
# copied from figures/results.md (the report stage's).
repro: venv profile.yaml
	$(REPRO)
	$(BIN)/python -m lain.readme

# Every test in one pytest run over the cores (pytest-xdist, JOBS workers; tests/conftest.py
# says how the work is split): the unit and property tests; the smoke pipeline through
# dvc.yaml, built once in a scratch copy by the dispatcher and shared by the tests that read it
# or work in copies of it (tests/test_pipeline.py and the others that use `smoke_build`); and
# every notebook run by nbval from its reference copy in tests/notebooks (the same cells,
# tests/test_nbrefs.py): the cells tagged nbval-check-output must print what the copy stored
# (machine-dependent text sanitised by tests/nbval_sanitize.cfg), the others must run.
# `make test JOBS=1` runs them one at a time. Only the plugins the tests use are loaded: pytest
# rewrites the asserts of every module of an auto-loaded plugin's package as it is imported
# (hypothesis, hydra's and anyio's plugins), in each worker, again on every run when
# PYTHONDONTWRITEBYTECODE is set (no cache is written).
PYTEST := $(BIN)/pytest -p no:cacheprovider --disable-plugin-autoload -p xdist -p nbval \
	-p hypothesispytest $(if $(filter 1,$(JOBS)),,-n $(JOBS) --dist loadgroup --no-loadscope-reorder)
NBVAL := --nbval-lax --nbval-current-env --nbval-sanitize-with tests/nbval_sanitize.cfg
test: venv
	# lain byte-compiled first: with PYTHONDONTWRITEBYTECODE set, each of the tests' hundreds of
	# processes would compile it again.
	$(BIN)/python -m compileall -q lain > /dev/null
	$(PYTEST) $(NBVAL) --durations=10 tests

# Rewrite the reference copies: run each notebook with a tagged cell and store only those cells'
# outputs (notebooks/ itself stays without outputs). After a change that moves a tagged number.
nbval-refs: venv
	$(BIN)/python -m lain.nbrefs

bench: venv
	$(BIN)/python -m lain.bench env
	$(BIN)/python -m lain.bench auction
	$(BIN)/python -m lain.bench train

# Regenerate the exact pins from pyproject.toml (the command in environment.lock's header).
lock: venv
	$(BIN)/pip install --quiet pip-tools
	$(BIN)/pip-compile --quiet --no-emit-index-url --no-emit-find-links --extra test \
	  --strip-extras -o environment.lock pyproject.toml
	# pip-compile pins what is installed here (the CPU wheel's local label, torch==X+cpu), which
	# only PyTorch's own index serves; the plain version matches that wheel here and PyPI's
	# elsewhere.
	sed -i -E 's/^(torch==[0-9.]+)\+[a-z0-9]+$$/\1/' environment.lock

clean-venv:
	rm -rf $(VENV)

FORCE:
