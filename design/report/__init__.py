"""Figures and the reproduction report: terminal-set plot (Fig. 6.1, stage "plots") and REPORT.md."""
