"""Named points where a test makes the process SIGKILL itself, to prove that a run killed there
loses nothing and resumes (tests/reliability/test_kill.py).

`AEROFDC_KILL_AT=<point>` kills the process the first time it passes `<point>`,
`AEROFDC_KILL_AT=<point>:<n>` the n-th time. Unset (always, outside tests), `reached` costs one
dictionary lookup. The points, each in the module that owns the step:

- `atomic_write`: a temporary file or folder written, not yet renamed into place (aerofdc.io);
- `mlflow_run`: a stage's MLflow run open and RUNNING in the store (aerofdc.tracking);
- `trial_end`: an Optuna trial scored, its result not yet recorded (aerofdc.pruning.study);
- `mid_epoch`: after a training batch, before the epoch ends (aerofdc.nets.train).
"""

from __future__ import annotations

import os
import signal
from collections import Counter

ENV = "AEROFDC_KILL_AT"
POINTS = ("atomic_write", "mlflow_run", "trial_end", "mid_epoch")
_passed: Counter[str] = Counter()


def reached(point: str) -> None:
    """SIGKILL this process if AEROFDC_KILL_AT names `point` and this is its n-th pass."""
    spec = os.environ.get(ENV)
    if not spec:
        return
    name, _, count = spec.partition(":")
    if name != point:
        return
    _passed[point] += 1
    if _passed[point] >= int(count or 1):
        os.kill(os.getpid(), signal.SIGKILL)
