# The two commands of the README's quick start. Each sets up what it needs first.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
ARGS    ?=

LOCK    := requirements.lock

.PHONY: serve test test-fast lint format debian browser postgres rstats lock mutation

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# The exact versions of requirements.lock (what the README's numbers were measured with),
# as pip constraints: a dependency added to pyproject.toml since the last `make lock`
# still installs (tests/test_lock.py then asks for a new lock). pyproject.toml keeps the
# loose ranges for anyone installing the package as a library.
$(STAMP): pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/pip install -q -c $(LOCK) -e '.[dev,analysis]'
	touch $(STAMP)

## make lock: re-resolve pyproject.toml's dependencies in a fresh venv and pin them (after adding one)
lock:
	rm -rf .lock-venv
	$(PY) -m venv .lock-venv
	.lock-venv/bin/pip install -q --upgrade pip
	.lock-venv/bin/pip install -q '.[dev,analysis]'
	{ echo "# Made by 'make lock' ($$(.lock-venv/bin/python -c 'import platform; print("Python", platform.python_version(), platform.machine())')): pip freeze of a fresh venv"; \
	  echo "# with pyproject.toml's dependencies and the dev and analysis extras. 'make serve' and 'make test' install exactly these (pip -c)."; \
	  .lock-venv/bin/pip freeze --exclude hai-consideration; } > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK)
	rm -rf .lock-venv

# The Debian packages the tests need, in one apt-get run (root only; otherwise the command
# to run is printed): Chromium (browser tests), PostgreSQL (postgres tests), Caddy and
# nginx (deploy/'s files are checked by them and a participant walks through nginx,
# tests/deploy/), systemd-analyze (the units), libfaketime (the clock-skew test: a server
# started with its clock 61 minutes ahead). The services these packages would start
# (nginx on port 80 of every interface) are kept from starting by a policy-rc.d for the
# install's duration: the tests start their own, on loopback.
debian:
	@missing=""; \
	$(PY) app/chromium.py >/dev/null 2>&1 || missing="$$missing chromium"; \
	{ ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || command -v initdb >/dev/null 2>&1; } || missing="$$missing postgresql"; \
	command -v caddy >/dev/null 2>&1 || missing="$$missing caddy"; \
	{ command -v nginx >/dev/null 2>&1 || [ -x /usr/sbin/nginx ]; } || missing="$$missing nginx"; \
	command -v systemd-analyze >/dev/null 2>&1 || missing="$$missing systemd"; \
	command -v faketime >/dev/null 2>&1 || missing="$$missing faketime"; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    policy=""; [ -e /usr/sbin/policy-rc.d ] || { printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d; chmod 755 /usr/sbin/policy-rc.d; policy=1; }; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; rc=$$?; \
	    [ -z "$$policy" ] || rm -f /usr/sbin/policy-rc.d; exit $$rc; \
	  else echo "missing Debian packages:$$missing: run 'sudo apt-get install$$missing' (the tests need them)"; fi; \
	fi

# Debian's Chromium for the browser tests (Playwright cannot download browsers here).
# app/chromium.py is the one lookup (the test fixtures use it too); it names what is missing.
browser:
	@$(PY) app/chromium.py >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; \
	  else echo "chromium is missing: run 'sudo apt-get install chromium' (browser tests need it)"; fi; }
	@$(PY) app/chromium.py >/dev/null

# Debian's PostgreSQL server for the `postgres` tests (the fixtures start their own
# cluster with initdb + pg_ctl in a temp folder; the package's own cluster is not used).
postgres:
	@ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || command -v initdb >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql; \
	  else echo "postgresql is missing: run 'sudo apt-get install postgresql' (the postgres tests need it)"; exit 1; fi; }

# cffconvert (CITATION.cff's validator) pins jsonschema < 4, which frictionless cannot use:
# it gets a venv of its own, with the versions of cffconvert.lock (tests/test_citation.py).
CFFCONVERT := $(VENV)/cffconvert/bin/cffconvert
$(CFFCONVERT): cffconvert.lock | $(BIN)/python
	$(PY) -m venv $(VENV)/cffconvert
	$(VENV)/cffconvert/bin/pip install -q -r cffconvert.lock
	touch $(CFFCONVERT)

# Debian's R with lme4 for tests/experiments/test_exp_repeated.py, which checks our
# repeated-measures mixed models against lme4's on the same data.
rstats:
	@Rscript -e 'library(lme4)' >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends r-base-core r-cran-lme4; \
	  else echo "R's lme4 is missing: run 'sudo apt-get install r-base-core r-cran-lme4' (the lme4 comparison tests need it)"; exit 1; fi; }

## make serve: set up and start the experiment server on SQLite under data/
serve: $(STAMP)
	$(BIN)/hai serve $(ARGS)

## make test: set up, lint, and run the whole test suite (browser, PostgreSQL and lme4 tests included):
## the fast tier, then the rest, each test once; prints both tiers' wall times
## (tests/support/tiers.py). With ARGS, plain pytest with them: make test ARGS=tests/live
test: $(STAMP) lint debian browser postgres rstats $(CFFCONVERT)
	$(BIN)/python tests/support/tiers.py $(if $(ARGS),-- $(ARGS))

## make test-fast: the fast tier alone (flow, model, data format, analysis; no browser,
## PostgreSQL or server), on every core
test-fast: $(STAMP) rstats
	$(BIN)/python tests/support/tiers.py fast

## make lint: ruff's lint rules, ruff's formatting (checked, not applied) and mypy on the
## packages pyproject.toml names; `make test` (and so CI) runs it first
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

## make format: apply ruff's safe fixes and its formatter to the tree (then `make lint` passes ruff);
## a `# fmt: skip` that holds off at most five lines of the formatter's layout goes first
format: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/python tests/support/fmt_skips.py --remove 5
	$(BIN)/ruff format .

## make mutation: mutation testing (mutmut) of model/, the measures, the statistics and the
## store's writer, each group against the test files that cover it (tests/support/mutation.py);
## not part of `make test`. Its last line is the share of mutants killed (docs/TESTING.md).
## Results are cached in .mutation/ (`rm -rf .mutation` starts afresh); MUTATION_JOBS sets the
## parallel workers, GROUPS a subset (writer stats measures model).
MUTATION_JOBS ?= 2
GROUPS ?=
mutation: $(STAMP)
	@$(BIN)/python -c 'import mutmut' 2>/dev/null || $(BIN)/pip install -q -e '.[dev,mutation]'
	MUTATION_JOBS=$(MUTATION_JOBS) $(BIN)/python tests/support/mutation.py run $(GROUPS)
	@$(BIN)/python tests/support/mutation.py score
