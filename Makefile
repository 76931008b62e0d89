# Fail-safe micro-orbiting toolchain.
#   make artifacts   design every case in design/cases/ into artifacts/ (creates .venv)
#   make test        unit tests + `pipeline.py check` (creates .venv)
#   make case-NAME   one fault scenario (design/cases/NAME.yaml)
#   make bench       benchmarks (not part of the tests)
SHELL := /bin/bash
# One BLAS thread per process: the mpQP solver is about 2x faster, and make -j2 uses the cores.
export OPENBLAS_NUM_THREADS := 1
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
CASES := $(sort $(basename $(notdir $(wildcard design/cases/*.yaml))))
ROBOTS := $(sort $(basename $(notdir $(wildcard design/robots/*.yaml))))
SRC := pipeline.py $(wildcard design/*.py design/*/*.py)
TEMPLATES := $(wildcard templates/*)

.PHONY: setup artifacts test test-unit test-check check bench bench-empc bench-mpqp bench-pointloc clean $(CASES:%=case-%)
.DELETE_ON_ERROR:

setup: $(STAMP)
$(STAMP): requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --disable-pip-version-check --quiet -r requirements.txt
	touch $@

# --- per-case stage files; each stage reads the previous stage's JSON ---------------
# Per-stage sources: a changed template regenerates only the C code, a changed case
# file only that case (its robot file dependency comes from `pipeline.py deps`).
COMMON := pipeline.py design/__init__.py design/artifacts.py design/case.py design/scenarios/__init__.py \
          design/scenarios/robot.py design/validate.py design/errors.py
ORBIT_SRC := $(COMMON) $(wildcard design/orbit/*.py) design/scenarios/symmetry.py
K1_SRC := $(COMMON) design/orbit/__init__.py design/orbit/stage.py design/orbit/orbit_model.py \
          $(wildcard design/kappa1/*.py design/terminal/*.py)
K2_SRC := $(COMMON) design/orbit/__init__.py design/orbit/stage.py $(wildcard design/kappa2/*.py design/mpqp/*.py) \
          $(wildcard design/geometry/*.py design/terminal/*.py)
CG_SRC := $(COMMON) $(wildcard design/codegen/*.py) $(TEMPLATES)
RUN = $(PY) pipeline.py run design/cases/$*.yaml --stage

build/deps/%.mk: design/cases/%.yaml | $(STAMP)
	@mkdir -p $(@D)
	@$(PY) pipeline.py deps $< > $@
-include $(CASES:%=build/deps/%.mk)

artifacts/%/virtual_fault.json: design/cases/%.yaml $(ORBIT_SRC) | $(STAMP)
	$(RUN) orbit
artifacts/%/kappa1.json: artifacts/%/virtual_fault.json $(K1_SRC)
	$(RUN) kappa1
artifacts/%/kappa2.json artifacts/%/empc_partition.json &: artifacts/%/virtual_fault.json $(K2_SRC)
	$(RUN) kappa2
artifacts/%/terminal_sets.png: artifacts/%/kappa1.json artifacts/%/kappa2.json design/report/__init__.py design/report/terminal_sets.py
	$(RUN) plots
artifacts/%/c/codegen.json: artifacts/%/virtual_fault.json artifacts/%/kappa1.json \
                            artifacts/%/kappa2.json $(CG_SRC)
	$(RUN) codegen
artifacts/%/manifest.json: artifacts/%/virtual_fault.json artifacts/%/kappa1.json artifacts/%/kappa2.json \
                           artifacts/%/terminal_sets.png artifacts/%/c/codegen.json
	$(RUN) summary

$(CASES:%=case-%): case-%: artifacts/%/manifest.json

artifacts/%/scenarios.json: design/robots/%.yaml $(ORBIT_SRC) design/scenarios/table.py | $(STAMP)
	$(PY) pipeline.py scenarios --robot $< > /dev/null

# --- closed-loop simulations (Ch. 6) and the reproduction report ---------------------
# name | case | simulate options. Starts the thesis uses but our feasible sets exclude
# exit 3 by design (reported in their metrics.json); those rules accept status 3.
SIM_SRC := $(COMMON) $(wildcard design/sim/*.py) design/orbit/__init__.py design/orbit/kappa_fb.py \
           design/orbit/allocator.py design/orbit/orbit_model.py $(wildcard design/terminal/*.py)
SIMS := appendix_b/kfb_point appendix_b/k1_point appendix_b/k1_point_inside appendix_b/k1_point_5m \
        appendix_b/k1_circle appendix_b/k2_point appendix_b/k2_point_inside \
        appendix_b_long/k2_point appendix_b_long/k2_circle appendix_b_long/k2_circle_inside \
        appendix_b_literal/k2_point appendix_b_literal/k2_circle \
        appendix_b_5m/k2_point appendix_b_5m/k2_circle
SIM_OPTS_appendix_b/kfb_point := --controller kfb --task point --seconds 80
SIM_OPTS_appendix_b/k1_point := --controller k1 --task point
SIM_OPTS_appendix_b/k1_point_inside := --controller k1 --task point --start 0.4,0.16,0.08,-0.08,0.5,0
SIM_OPTS_appendix_b/k1_point_5m := --controller k1 --task point --start 5,5,0.1,0,0,0
SIM_OPTS_appendix_b/k1_circle := --controller k1 --task circle
SIM_OPTS_appendix_b/k2_point := --controller k2 --task point
SIM_OPTS_appendix_b/k2_point_inside := --controller k2 --task point --start 2.5,2.5,0.05,0,0.25,0
SIM_OPTS_appendix_b_long/k2_point := --controller k2 --task point
SIM_OPTS_appendix_b_long/k2_circle := --controller k2 --task circle
SIM_OPTS_appendix_b_long/k2_circle_inside := --controller k2 --task circle --start 3.5,3.5,0.2,0.3,0.5,0
SIM_OPTS_appendix_b_literal/k2_point := --controller k2 --task point
SIM_OPTS_appendix_b_literal/k2_circle := --controller k2 --task circle
SIM_OPTS_appendix_b_5m/k2_point := --controller k2 --task point --start 5,5,0.1,0,0,0
SIM_OPTS_appendix_b_5m/k2_circle := --controller k2 --task circle --start 5,5,0.2,0.3,0.5,0

define SIM_RULE
artifacts/$(1)/sim/$(2)/metrics.json: artifacts/$(1)/manifest.json $(SIM_SRC)
	$(PY) pipeline.py simulate design/cases/$(1).yaml $(SIM_OPTS_$(1)/$(2)) --quiet \
	    --out artifacts/$(1)/sim/$(2) || test $$$$? -eq 3
endef
$(foreach s,$(SIMS),$(eval $(call SIM_RULE,$(word 1,$(subst /, ,$(s))),$(word 2,$(subst /, ,$(s))))))

artifacts/REPORT.md: $(foreach s,$(SIMS),artifacts/$(word 1,$(subst /, ,$(s)))/sim/$(word 2,$(subst /, ,$(s)))/metrics.json) $(ROBOTS:%=artifacts/%/scenarios.json) \
                     $(CASES:%=artifacts/%/manifest.json) design/report/reproduction.py
	$(PY) pipeline.py report

artifacts: $(CASES:%=case-%) $(ROBOTS:%=artifacts/%/scenarios.json) artifacts/REPORT.md

# --- tests ---------------------------------------------------------------------------
# The unit tests and the regeneration check run side by side (2 cores).
test: $(STAMP)
	$(MAKE) --no-print-directory -j2 -O test-unit test-check

test-unit: $(STAMP)
	$(PY) -m pytest -q tests

test-check: $(STAMP)
	$(PY) pipeline.py check

check: $(STAMP)
	$(PY) pipeline.py check

# --- benchmarks (not part of the tests) ----------------------------------------------
bench: bench-empc bench-mpqp bench-pointloc
	$(PY) bench/bench_scenarios.py

bench-empc: $(STAMP)
	bash bench/run_empc.sh

# our mpQP solver against its pre-issue-11 revision (same run; partitions compared)
bench-mpqp: $(STAMP)
	$(PY) bench/bench_mpqp.py

bench-pointloc: artifacts/appendix_b/empc_partition.json | $(STAMP)
	$(PY) bench/bench_pointloc.py

clean:
	rm -rf build
