"""MPC kappa1: terminal ingredients and their certificate (Sec. 5.2); stage "kappa1"."""
