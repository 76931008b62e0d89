"""Input sets, fault cases, virtual fault, micro-orbit model, kappa_fb and allocation (Ch. 3-4, Sec. 5.1, App. A); stage "orbit"."""
