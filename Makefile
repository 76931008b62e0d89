# Fail-safe micro-orbiting toolchain.
#   make setup       create .venv from requirements.txt (first)
#   make artifacts   design every case in design/cases/ into artifacts/ (only what changed)
#   make test        unit tests + `pipeline.py check` (creates .venv)
#   make case-NAME   one fault scenario (design/cases/NAME.yaml)
#   make stamps      record content-hash stamps of the artifacts as they are
#   make bench       benchmarks (not part of the tests)
SHELL := /bin/bash
# One BLAS thread per process: the mpQP solver is about 2x faster, and make -j2 uses the cores.
export OPENBLAS_NUM_THREADS := 1
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup artifacts stamps test test-unit test-check check bench bench-empc bench-mpqp bench-pointloc bench-library bench-nmpc check-repro clean $(CASE_TARGETS)
.DELETE_ON_ERROR:

setup: $(STAMP)
$(STAMP): requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --disable-pip-version-check --quiet -r requirements.txt
	touch $@

# --- artifacts: rules generated from the stage table ----------------------------------
# `pipeline.py deps` writes the rules of every stage of every case, the robots' scenario tables,
# the simulations (design/simulations.yaml) and REPORT.md into build/deps.mk, with content-hash
# freshness: a target is rebuilt only when the bytes of its inputs (case/robot files, upstream
# artifacts, the modules its stage imports, its command) differ from the stamp recorded beside
# it, so file times (a fresh clone) do not matter. Without .venv nothing is generated (and
# `make -n` creates nothing); `make setup` first.
DEPS := build/deps.mk
ifneq ($(wildcard $(PY)),)
ifeq ($(filter setup clean,$(MAKECMDGOALS)),)
$(shell mkdir -p build && $(PY) pipeline.py deps > $(DEPS).tmp && mv $(DEPS).tmp $(DEPS))
ifneq ($(.SHELLSTATUS),0)
$(error pipeline.py deps failed (run it by hand to see why))
endif
include $(DEPS)
endif
# Record the stamps of the artifacts as they are (after `pipeline.py check` has shown that they
# match their sources), e.g. once after artifacts were regenerated outside make.
stamps:
	$(PY) pipeline.py stamp --all
else
# No .venv yet: create it (make setup), then run the goal again with the generated rules. Under
# `make -n` the setup is only printed, so the recursion is skipped and nothing is created.
artifacts stamps: $(STAMP)
	@if [ -x $(PY) ]; then $(MAKE) --no-print-directory $@; \
	else echo "make: $(VENV) would be created first (make setup), then the rules of \`pipeline.py deps\` run"; fi
endif

.PHONY: FORCE
FORCE:

# --- fault libraries (issue 13): one per robot, its K, its tuning (default Appendix B) ------
# `pipeline.py library` is incremental itself (one content-hash keyed job per class), so the rule
# always runs it. K per robot keeps `make test` in budget: the KTH robot's K = 2 holds 8
# micro_orbit designs; the Astrobee layout's K = 1 is all nominal (K = 2 would add 4 designs).
LIBRARY_K_kth_freeflyer := 2
LIBRARY_K_astrobee_planar := 1
LIBRARY_TUNING := design/cases/appendix_b.yaml
LIBRARY_JOBS ?= 2
LIBRARIES := $(foreach r,$(sort $(basename $(notdir $(wildcard design/robots/*.yaml)))),$(if $(LIBRARY_K_$(r)),$(r)))
.PHONY: libraries $(LIBRARIES:%=library-%)
$(LIBRARIES:%=library-%): library-%: $(STAMP)
	$(PY) pipeline.py library --robot design/robots/$*.yaml --max-failures $(LIBRARY_K_$*) \
	    --tuning $(or $(LIBRARY_TUNING_$*),$(LIBRARY_TUNING)) -j $(LIBRARY_JOBS)
libraries: $(LIBRARIES:%=library-%)

# The libraries are not part of `make artifacts` yet: with one region table per entry the KTH
# K = 2 library is ~32 MB compiled and ~200 MB of files; it joins once entries share the
# normalized eMPC table (issue 14). `make libraries` builds them into artifacts/ on demand.
artifacts: $(ARTIFACT_TARGETS)

# --- tests ---------------------------------------------------------------------------
# The unit tests and the regeneration check run side by side (2 cores).
test: $(STAMP)
	$(MAKE) --no-print-directory -j2 -O test-unit test-check

# all tests: the unit tests (`pytest tests`, pytest.ini deselects the end-to-end ones) and the
# tests marked integration (-m "" selects every test)
test-unit: $(STAMP)
	$(PY) -m pytest -q tests -m ""

test-check: $(STAMP)
	$(PY) pipeline.py check

check: $(STAMP)
	$(PY) pipeline.py check

# --- benchmarks (not part of the tests) ----------------------------------------------
# The three speed figures of issue 11 item 2 (N = 50, N = 89, PPOPT at N = 10) close the run.
BENCH_OUT := build/bench
bench: bench-empc bench-mpqp bench-pointloc bench-library bench-nmpc
	$(PY) bench/bench_scenarios.py
	$(PY) bench/bench_summary.py --empc $(BENCH_OUT)/empc.json --mpqp $(BENCH_OUT)/mpqp.json

# fault library: compiled size of the C package, dispatch cost in callgrind instructions
bench-library: | $(STAMP)
	$(PY) bench/bench_library.py --library artifacts/kth_freeflyer

# issue 11 item 2: ours vs PPOPT on the same condensed QP at N = 10 (appendix_b_long's input bound;
# PPOPT needs ~140 s CPU there, hence the cap); EMPC_BENCH_HORIZONS=5,10,20,50 for the wider table
bench-empc: $(STAMP)
	EMPC_BENCH_HORIZONS=$${EMPC_BENCH_HORIZONS:-10} EMPC_BENCH_UMAX=$${EMPC_BENCH_UMAX:-0.0581454369664313} \
	EMPC_BENCH_PPOPT_TIMEOUT=$${EMPC_BENCH_PPOPT_TIMEOUT:-2400} bash bench/run_empc.sh --json $(BENCH_OUT)/empc.json

# our mpQP solver against a baseline revision (bench/bench_mpqp.py) at N = 50 and 89 (same run;
# partitions compared); MPQP_BASELINE=REV for another one
bench-mpqp: $(STAMP)
	$(PY) bench/bench_mpqp.py --horizons 50,89 --json $(BENCH_OUT)/mpqp.json $(if $(MPQP_BASELINE),--baseline $(MPQP_BASELINE))

# Issue 14 item 5: the committed cases regenerated with OPENBLAS_CORETYPE=Prescott and with two
# BLAS threads pass `pipeline.py check` (REPRO_CASES, default appendix_b; REPRO_ARGS e.g.
# --fresh-reference when the solver changed since the artifacts were committed).
REPRO_CASES ?= appendix_b
check-repro: $(STAMP)
	$(PY) bench/check_repro.py --cases $(REPRO_CASES) $(REPRO_ARGS)

bench-pointloc: artifacts/appendix_b/empc_partition.json | $(STAMP)
	$(PY) bench/bench_pointloc.py --package artifacts/appendix_b/c

# issue 12: C NMPC vs Python + IPOPT on the states of the committed simulations (callgrind Ir/step)
NMPC_BENCH_RUNS := appendix_b/k1_point_inside appendix_b/k1_circle appendix_b_long/k2_point \
                   appendix_b_long/k2_circle_inside
bench-nmpc: $(foreach s,$(NMPC_BENCH_RUNS),artifacts/$(word 1,$(subst /, ,$(s)))/sim/$(word 2,$(subst /, ,$(s)))/metrics.json) | $(STAMP)
	$(PY) bench/bench_nmpc.py --runs $(NMPC_BENCH_RUNS) --json bench/bench_nmpc.json

clean:
	rm -rf build
