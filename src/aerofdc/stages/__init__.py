"""One module per DVC stage, each a run(cfg), and the runner every pipelines/ script calls."""
