"""The two errors a run reports as one line and exit status 2 (aerofdc.stages.runner, the CLI)."""


class ConfigError(ValueError):
    """A config value that cannot work; the message names the key."""


class InputError(ValueError):
    """Bad input data; the message names the file and the field."""
