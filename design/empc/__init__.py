"""Law-only point location of the explicit MPC (issue 14): the exact tree over region facet planes
whose leaves are labels (an affine law of u0 or "outside"), and the closed-loop cost of the law (closed_loop.py)."""
