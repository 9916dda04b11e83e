"""Errors of logs/: one base; unreadable or foreign files are bad input (exit code 2)."""


class LogsError(Exception):
    """Raised when a log cannot be written or read."""

    exit_code = 1


class LogFileError(LogsError):
    """Raised when a file is not an avops MCAP log (not MCAP, empty, truncated header, foreign)."""

    exit_code = 2
