"""The package's progress on the console: its loggers (`aerofdc.*`), each line `<name>: ...`,
INFO on stdout and warnings and errors on stderr. A stage under DVC (`--params`) and a
`python -m` command call `show` (`command` does, and turns a bad value or input into its one
line and exit status 2); a Hydra app's logging is Hydra's, formatted the same way by
conf/config.yaml's `hydra.job_logging`. Modules log; only cli.py prints (tests/test_layers.py)."""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable

from aerofdc.errors import ConfigError, InputError

log = logging.getLogger("aerofdc")


class BelowWarning(logging.Filter):
    """Progress only: what stdout shows (warnings and errors go to stderr)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno < logging.WARNING


class _Console(logging.StreamHandler):
    """A handler `show` installed (a later `show` replaces it)."""


def show(name: str) -> None:
    """Show the package's INFO and above, each line prefixed `<name>: `, on the current
    stdout and stderr (a second call in one process replaces the first's handlers)."""
    for old in [h for h in log.handlers if isinstance(h, _Console)]:
        log.removeHandler(old)
    fmt = logging.Formatter(f"{name}: %(message)s")
    out = _Console(sys.stdout)
    out.addFilter(BelowWarning())
    err = _Console(sys.stderr)
    err.setLevel(logging.WARNING)
    for handler in (out, err):
        handler.setFormatter(fmt)
        log.addHandler(handler)
    log.setLevel(logging.INFO)
    log.propagate = False  # once: a Hydra app's root handlers would repeat each line


def refuse(err: ConfigError | InputError) -> int:
    """The one line a bad value or input ends a run with (`<name>: error: ...` on stderr, once
    `show` has run); the exit status it ends with."""
    log.error("error: %s", err)
    return 2


def command(name: str, body: Callable[[], int | None]) -> int:
    """A `python -m` command's exit status: `body`'s (None: 0) with its progress shown as
    `<name>: ...`, or 2 after one line on stderr when it raises a bad value or input."""
    show(name)
    try:
        return body() or 0
    except (ConfigError, InputError) as err:
        return refuse(err)
