# The fault libraries of `make artifacts` (issue 13): robot (design/robots/NAME.yaml) -> the largest
# number K of failed thrusters and the case file whose tuning the entries use (relative to this file).
# K keeps `make test` in budget: the KTH freeflyer's K = 2 holds 8 micro_orbit designs; the Astrobee
# layout's K = 1 is all nominal (K = 2 would add 4 designs). Written to artifacts/NAME/library.json
# and artifacts/NAME/library/, regenerated and compared by `pipeline.py check`.
libraries:
  kth_freeflyer: {max_failures: 2, tuning: cases/appendix_b.yaml}
  astrobee_planar: {max_failures: 1, tuning: cases/appendix_b.yaml}
