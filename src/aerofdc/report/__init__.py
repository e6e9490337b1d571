"""Figures (one module per concept) and the Table 4 comparison."""
