# Two commands on a fresh machine: `make reproduce` and `make test`.
# Both create .venv from requirements.lock when it is missing (`make install` does only that).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
# the Python of a new .venv: requires-python in pyproject.toml (any other stops make at once)
PYTHON_VERSION := 3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install test test-slow reproduce conjectures robustness bench bench-full lab lock lint \
        clean-venv

$(STAMP): requirements.lock pyproject.toml
	@test -x $(BIN)/python || { \
	  found=$$($(PYTHON) -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null); \
	  test "$$found" = $(PYTHON_VERSION) || { \
	    echo "make: .venv needs Python $(PYTHON_VERSION) (requires-python in pyproject.toml);" \
	         "PYTHON='$(PYTHON)' is $${found:+Python }$${found:-not a Python interpreter}: run" \
	         "make PYTHON=/path/to/python$(PYTHON_VERSION)" >&2; exit 1; }; \
	  $(PYTHON) -m venv $(VENV); }
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-compile -r requirements.lock
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(BIN)/python -c "from critique.arithmetic import install_kernel; install_kernel()"
	@touch $(STAMP)

# create .venv from requirements.lock (and the Jupyter kernel) and nothing else
install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

test: $(STAMP) lint
	MPLBACKEND=Agg $(BIN)/python -m pytest --durations=15

# the slow tier: full-size runs and the browser test of the critique widget (needs Chromium)
test-slow: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -m slow --durations=15

reproduce: $(STAMP)
	$(BIN)/python -m critique.reproduce

# the paper's conjectures (notebook 07): reacting users, stable practice, estimators;
# the longest target (the README gives its minutes)
conjectures: $(STAMP)
	$(BIN)/python -m critique.reproduce --only 07_paper_conjectures

# the robustness study (notebook 08): Tables 1 and 2 over fresh draws (the README gives its minutes)
robustness: $(STAMP)
	$(BIN)/python -m critique.reproduce --only 08_robustness

# the benchmark's peer, JaxMARL's SMAX, in its own venv (JAX is no dependency of critique);
# if it cannot be installed, make bench runs without it and says so
PEER       := .venv-peer
PEER_STAMP := $(PEER)/.installed

$(PEER_STAMP): benchmarks/peer-requirements.lock
	@if { test -x $(PEER)/bin/python || $(PYTHON) -m venv $(PEER); } && \
	    $(PEER)/bin/python -m pip install --quiet --disable-pip-version-check -r \
	      benchmarks/peer-requirements.lock; then touch $(PEER_STAMP); else \
	  echo "make: the peer (SMAX, $(PEER)) could not be installed; make bench runs without it" >&2; fi

bench: $(STAMP) $(PEER_STAMP)
	MPLBACKEND=Agg $(BIN)/python benchmarks/run.py

# make bench plus the full Table 1 (about 15 minutes on 2 cores)
bench-full: $(STAMP) $(PEER_STAMP)
	BENCH_FULL=1 MPLBACKEND=Agg $(BIN)/python benchmarks/run.py

lab: $(STAMP)
	$(BIN)/jupyter lab notebooks/

# Re-resolve the ranges in pyproject.toml into exact pins (needs the package registry).
lock:
	rm -rf .lockenv && $(PYTHON) -m venv .lockenv
	.lockenv/bin/python -m pip install --quiet 'setuptools>=68' wheel -e '.[dev]'
	{ echo "# Exact pins of the whole environment (Python 3.11, Linux x86_64)."; \
	  echo "# Installed by \`make\` into .venv; refresh with \`make lock\` (see environment.md)."; \
	  .lockenv/bin/python -m pip freeze --all --exclude-editable | grep -v -e '^critique' -e '^pip=='; } > requirements.lock.tmp
	mv requirements.lock.tmp requirements.lock && rm -rf .lockenv

clean-venv:
	rm -rf $(VENV)
