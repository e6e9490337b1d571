"""Figures (one module per concept), the Table 4 comparison, and the result blocks of the README
and docs/ (results: `make results`)."""
