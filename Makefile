# Two commands on a fresh machine: `make reproduce` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PRESET ?= quick
WORKERS ?= 2
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.paperlib-installed

.PHONY: reproduce test lint docs benchmark paper-check clean-venv

# pip compiles the packages' bytecode one file at a time: here compileall does it on every core instead
# (torch's own test helpers, in Python 3.12's syntax, are never imported and left out).
$(STAMP): environment.txt pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-compile -r environment.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
	$(BIN)/python -W ignore::SyntaxWarning -m compileall -q -j 0 -x 'torch/testing/_internal/' \
		"$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_path("purelib"))')"
	touch $(STAMP)

reproduce: $(STAMP)
	$(BIN)/paperlib reproduce --preset $(PRESET) --workers $(WORKERS)

# The static HTML site of the committed quick preset's executed notebooks (nbconvert), in site/.
docs: $(STAMP)
	$(BIN)/paperlib site --presets quick paper --site site

# ruff (lint and format check, configured in pyproject.toml) over the library, tests and benchmarks.
lint: $(STAMP)
	$(BIN)/ruff check paperlib tests benchmarks
	$(BIN)/ruff format --check paperlib tests benchmarks

# The linter first, then the tests (they run every notebook once at the smoke preset under papermill,
# fixtures in tests/conftest.py) and nbval over 00_theory, the notebook whose stored outputs are checked:
# on TEST_WORKERS processes (pytest-xdist; the tests of one shared fixture on one), one thread each.
# The package's bytecode is written first: where PYTHONDONTWRITEBYTECODE is set (as on these machines),
# every kernel, worker and command the tests start would compile it again.
TEST_WORKERS ?= 2
test: lint
	$(BIN)/python -m compileall -q paperlib tests
	PAPERLIB_PRESET=smoke MPLBACKEND=Agg OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(BIN)/python -m pytest tests \
		notebooks/00_theory.ipynb --nbval-lax --nbval-current-env -p no:randomly -q --durations=15 \
		-n $(TEST_WORKERS) --dist loadgroup

# Outside `make test` (minutes): the committed paper-preset blocks merged again in a scratch folder; every
# table committed under outputs/paper/01_accuracy and 02_planning must come out byte for byte (the jobs
# whose blocks are all finished; the others are listed as not checked). With REEXECUTE="<block> ...",
# those committed blocks are run again with today's engine instead, their raw tables compared byte for
# byte (say which CPU kind computed them, and this machine's).
paper-check: $(STAMP)
	$(BIN)/python -m paperlib.runners.remerge --preset paper --only 01_accuracy 02_planning \
		$(if $(REEXECUTE),--reexecute $(REEXECUTE))

benchmark: $(STAMP)
	$(BIN)/python benchmarks/population.py
	$(BIN)/python benchmarks/planning.py
	$(BIN)/python benchmarks/sweep.py
	$(BIN)/python benchmarks/models.py
	$(BIN)/python benchmarks/floor.py

clean-venv:
	rm -rf $(VENV)
