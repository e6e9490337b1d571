"""Studies over the pipeline: it run many times, as DVC experiments or stage runs, and one table
of what changed (`make spread`, `make ablate`)."""
