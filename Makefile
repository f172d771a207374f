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

.PHONY: install test test-slow reproduce report perf clean-venv

install: $(STAMP)

# constraints.txt pins torch==2.13.0, the CPU build that lies on this machine's disk.
$(STAMP): pyproject.toml constraints.txt
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet -c constraints.txt -e ".[dev,ray]"
	touch $(STAMP)

test: install
	$(VENV)/bin/pytest -q

test-slow: install
	$(VENV)/bin/pytest -q -m slow

reproduce: install
	$(VENV)/bin/locobench run $(EXPERIMENT) --profile $(PROFILE) --results $(RESULTS) $(if $(JOBS),--jobs $(JOBS),)
	$(VENV)/bin/locobench report $(EXPERIMENT) --profile $(PROFILE) --results $(RESULTS)

report: install
	$(VENV)/bin/locobench report $(EXPERIMENT) --profile $(PROFILE) --results $(RESULTS)

perf: install
	$(VENV)/bin/locobench perf ea --task thesis/walker2d --json
	$(VENV)/bin/locobench perf ppo --task gym/Walker2d-v5 --json

clean-venv:
	rm -rf $(VENV)
