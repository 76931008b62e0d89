"""Robot description, layout symmetry and the fault scenarios (Tables 3.1, 3.2; Sec. 3.1-3.2)."""
