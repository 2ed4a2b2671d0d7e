"""Exit codes of ``constraint-lab`` (the table in ``docs/errors.md``)."""

from enum import IntEnum


class ExitCode(IntEnum):
    OK = 0
    FAILED = 1  # a regression or failed check
    USAGE = 2  # bad arguments, unreadable or corrupt files, invalid scenes
    PLUGIN = 3  # plugin failure (with --strict-plugins) or duplicate names
    INTERNAL = 4  # a bug in constraint_lab itself; please report it
    NO_MATCH = 5  # no constraint matched the names given
    INTERRUPTED = 130  # Ctrl-C


class CLIError(Exception):
    """A failure the CLI reports as one sentence with an exit code."""

    def __init__(self, code: ExitCode, message: str):
        super().__init__(message)
        self.code = code
