"""Closed-loop simulation (Ch. 6): plant, references, controllers, NMPC, metrics, plots."""
