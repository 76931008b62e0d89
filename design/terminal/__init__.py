"""Terminal ingredients in their shared form and the sampled certificates (shared by kappa1 and kappa2)."""
