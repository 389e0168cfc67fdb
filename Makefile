# Hailfleet developer entry points.  `make test` builds everything it needs from nothing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
RUNTIME := $(VENV)/.runtime

.PHONY: test lint typecheck pytest demo serve bench bench-ingest bench-sim bench-load lock clean

$(STAMP): pyproject.toml
	@echo "make: installing hailfleet and its development tools into $(VENV) (first run: a minute or two)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP) $(RUNTIME)

# What `make demo` needs: the service and the simulated fleet, none of the development tools
# (a development install satisfies it too): exactly the image's pinned set, requirements.lock,
# installed by uv (about 5 s against pip's 25 s here); pip, unupgraded, if uv cannot be had.
$(RUNTIME): pyproject.toml requirements.lock
	@echo "make: installing hailfleet into $(VENV) (first run: about twenty seconds)"
	$(PYTHON) -m venv $(VENV)
	{ $(BIN)/pip install --quiet uv \
	  && $(BIN)/uv pip install --quiet --python $(BIN)/python --require-hashes -r requirements.lock \
	  && $(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps -e . ; } \
	|| $(BIN)/pip install --quiet -e .
	touch $(RUNTIME)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy app sim_client

pytest: $(STAMP)
	@test -x /usr/bin/chromium || { SUDO=$$([ "$$(id -u)" = 0 ] || echo sudo); export DEBIAN_FRONTEND=noninteractive; $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq chromium >/dev/null; } || echo 'make: could not install chromium; the browser tests will skip (and fail under CI)' >&2
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --durations=15

test: lint typecheck pytest

# The service on its SQLite default, a simulated fleet at 10x real time, the dashboard's URL.
demo: $(RUNTIME)
	$(BIN)/hailfleet-sim demo

serve: $(RUNTIME)
	$(BIN)/hailfleet serve

bench: $(STAMP)
	$(BIN)/python bench/engine.py

# Exits 1 when a target is missed (see the README's figures).
bench-ingest: $(STAMP)
	$(BIN)/python bench/ingest.py

# The simulated fleet: in process, experiment paper (extrapolated), over HTTP; exits 1 on a miss.
bench-sim: $(STAMP)
	$(BIN)/python bench/sim.py

# 200 load-tool shuttles for 60 s: one server on SQLite, two replicas on a fresh PostgreSQL
# database; prints the figures and the p99 targets, exits 0 whatever they are.
bench-load: $(STAMP)
	$(BIN)/python bench/load.py

# The image's pinned dependencies (runtime and the postgres extra, with hashes): run after a
# change to pyproject.toml's dependencies; tests/test_packaging.py says when it is due.
lock: $(STAMP)
	$(BIN)/pip-compile --quiet --generate-hashes --extra postgres --strip-extras \
	  --no-emit-index-url --no-emit-find-links --output-file requirements.lock pyproject.toml

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis
