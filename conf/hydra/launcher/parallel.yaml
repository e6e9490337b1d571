# @package hydra.launcher
# Sweep members in parallel processes on this machine: `-m hydra/launcher=parallel`.
# Each member trains with runtime.threads torch threads; n_jobs x threads should not exceed the cores.
defaults:
  - joblib
n_jobs: 2
