"""MPC kappa2: cylinder partition, eMPC, terminal cost, certificate, horizon study (Sec. 5.3); stage "kappa2"."""
