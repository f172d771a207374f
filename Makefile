# locobench: `make reproduce` rebuilds the thesis results; `make test` checks the code.
# A fresh clone needs only those two commands: both depend on the install step.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
STAMP  := $(VENV)/.installed
PROFILE ?= quick
EXPERIMENT ?= thesis
RESULTS ?= results
JOBS ?=
export MUJOCO_GL ?= egl

.PHONY: install lock test test-slow reproduce report perf clean-venv web-assets report-assets methods-doc

install: $(STAMP)

# requirements.lock pins the whole dependency tree (exact versions, torch==2.13.0 the CPU
# build that lies on this machine's disk), so reference results and a user's run share one
# environment; the package itself is installed on top of it without resolving anything.
$(STAMP): pyproject.toml constraints.txt requirements.lock
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet -c constraints.txt -r requirements.lock
	$(PIP) install --quiet --no-deps -e .
	$(PY) -m pip check
	touch $(STAMP)

# Regenerate requirements.lock: resolve pyproject's ranges afresh in a throw-away venv
# (torch through constraints.txt) and freeze every package but locobench itself.
LOCK_VENV := /tmp/locobench-lock-venv
lock:
	rm -rf $(LOCK_VENV) && $(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/pip install --quiet --upgrade pip
	$(LOCK_VENV)/bin/pip install --quiet -c constraints.txt -e ".[dev,ray]"
	{ echo "# The whole dependency tree of locobench[dev,ray], exact versions. Regenerate: make lock"; \
	  echo "# Resolved on $$(date -u +%Y-%m-%d) with $$($(LOCK_VENV)/bin/python --version) on $$(uname -m)."; \
	  $(LOCK_VENV)/bin/pip freeze --exclude-editable --exclude locobench; } > requirements.lock
	rm -rf $(LOCK_VENV)

test: install
	$(VENV)/bin/pytest -q

test-slow: install
	$(VENV)/bin/pytest -q -m slow

reproduce: install report-assets
	$(VENV)/bin/locobench run $(EXPERIMENT) --profile $(PROFILE) --results $(RESULTS) $(if $(JOBS),--jobs $(JOBS),)
	$(VENV)/bin/locobench report $(EXPERIMENT) --profile $(PROFILE) --results $(RESULTS)

report: install report-assets
	$(VENV)/bin/locobench report $(EXPERIMENT) --profile $(PROFILE) --results $(RESULTS)

perf: install
	$(VENV)/bin/locobench perf ea --task thesis/walker2d --json
	$(VENV)/bin/locobench perf ppo --task gym/Walker2d-v5 --json

# docs/METHODS.md: the method-config tables, generated from the config models (tests/test_config.py checks it).
methods-doc: install
	$(PY) -m algorithms.config > docs/METHODS.md

clean-venv:
	rm -rf $(VENV)

# The web report's JavaScript (gait replay viewer): three.js pinned by bench/report/web/package-lock.json,
# bundled with replay.js into one classic script (dist/replay.bundle.js) that pages opened from file:// can
# load; `locobench report` copies it into the report folder. Needs node >= 18 and npm (the npm registry).
web-assets:
	cd bench/report/web && npm ci --no-audit --no-fund && npm run build

# Before a report: build the replay viewer when it is missing and npm is there; without npm (or when the
# build fails) the report's gait replays fall back to PNG filmstrips, said here and on the page.
WEB_BUNDLE := bench/report/web/dist/replay.bundle.js
NPM ?= npm
report-assets:
	@if [ -f $(WEB_BUNDLE) ]; then :; \
	elif command -v $(NPM) >/dev/null 2>&1; then $(MAKE) --no-print-directory web-assets || \
	  echo "make web-assets failed: the report's gait replays fall back to filmstrips"; \
	else echo "$(NPM) not found: the report's gait replays fall back to filmstrips (install node and npm, then make web-assets)"; fi
