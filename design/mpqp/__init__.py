"""Explicit MPC by multi-parametric QP (Sec. 2.4): problem, KKT algebra, explorer, verification, output-admissible sets."""
