"""The package's progress on the console: its loggers (`aerofdc.*`), each line `<name>: ...`,
INFO on stdout and warnings and errors on stderr. A stage under DVC (`--params`) and a
`python -m` command call `show`; a Hydra app's logging is Hydra's, formatted the same way by
conf/config.yaml's `hydra.job_logging`. Modules log; they never print (tests/test_layers.py)."""

from __future__ import annotations

import logging
import sys


class BelowWarning(logging.Filter):
    """Progress only: what stdout shows (warnings and errors go to stderr)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno < logging.WARNING


def show(name: str) -> None:
    """Show the package's INFO and above, each line prefixed `<name>: `."""
    fmt = logging.Formatter(f"{name}: %(message)s")
    out = logging.StreamHandler(sys.stdout)
    out.addFilter(BelowWarning())
    err = logging.StreamHandler(sys.stderr)
    err.setLevel(logging.WARNING)
    logger = logging.getLogger("aerofdc")
    for handler in (out, err):
        handler.setFormatter(fmt)
        logger.addHandler(handler)
    logger.setLevel(logging.INFO)
