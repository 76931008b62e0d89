# Build and run the generated closed-loop example (kappa_fb on the plant model) of one case,
# from the generated C of artifacts/<case>/c/ (stage codegen), through its Makefile.inc:
#
#     make -C examples                    # CASE=appendix_b
#     make -C examples CASE=<name> [ARTIFACTS=<dir containing <name>/c/>]
#
# Objects and the example binary go to examples/build/ (git-ignored).
CASE ?= appendix_b
ARTIFACTS ?= ../artifacts
GEN := $(ARTIFACTS)/$(CASE)/c/Makefile.inc

ifeq ($(wildcard $(GEN)),)
$(error $(GEN) does not exist: generate the C code first (python pipeline.py run design/cases/$(CASE).yaml))
endif
include $(GEN)

.DEFAULT_GOAL := run
.PHONY: run example
example: fsmpc_$(CASE)_example
run: fsmpc_$(CASE)_run
