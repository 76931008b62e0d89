# Fail-safe micro-orbiting toolchain.
#   make artifacts   design every case in design/cases/ into artifacts/ (creates .venv)
#   make test        unit tests + `pipeline.py check` (creates .venv)
#   make case-NAME   one fault scenario (design/cases/NAME.yaml)
#   make bench       benchmarks (not part of the tests)
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
CASES := $(sort $(basename $(notdir $(wildcard design/cases/*.yaml))))
ROBOTS := $(sort $(basename $(notdir $(wildcard design/robots/*.yaml))))
SRC := pipeline.py $(wildcard design/*.py)
TEMPLATES := $(wildcard templates/*)

.PHONY: setup artifacts test check bench bench-empc clean $(CASES:%=case-%)
.DELETE_ON_ERROR:

setup: $(STAMP)
$(STAMP): requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --disable-pip-version-check --quiet -r requirements.txt
	touch $@

# --- per-case stage files; each stage reads the previous stage's JSON ---------------
build/deps/%.mk: design/cases/%.yaml | $(STAMP)
	@mkdir -p $(@D)
	$(PY) pipeline.py deps $< > $@
-include $(CASES:%=build/deps/%.mk)

artifacts/%/virtual_fault.json: design/cases/%.yaml $(SRC) | $(STAMP)
	$(PY) pipeline.py run $< --stage orbit

artifacts/%/kappa1.json: artifacts/%/virtual_fault.json design/cases/%.yaml $(SRC) | $(STAMP)
	$(PY) pipeline.py run design/cases/$*.yaml --stage kappa1

artifacts/%/terminal_sets.png: artifacts/%/kappa1.json $(SRC) | $(STAMP)
	$(PY) pipeline.py run design/cases/$*.yaml --stage plots

artifacts/%/manifest.json: artifacts/%/virtual_fault.json artifacts/%/kappa1.json artifacts/%/terminal_sets.png
	$(PY) pipeline.py run design/cases/$*.yaml --stage summary

$(CASES:%=case-%): case-%: artifacts/%/manifest.json

artifacts/%/scenarios.json: design/robots/%.yaml $(SRC) | $(STAMP)
	$(PY) pipeline.py scenarios --robot $< > /dev/null

artifacts: $(CASES:%=case-%) $(ROBOTS:%=artifacts/%/scenarios.json)

# --- tests ---------------------------------------------------------------------------
test: $(STAMP)
	$(PY) -m pytest -q tests
	$(PY) pipeline.py check

check: $(STAMP)
	$(PY) pipeline.py check

clean:
	rm -rf build
