"""Errors of logs/: one base; unreadable or foreign files are bad input (exit code 2)."""


class LogsError(Exception):
    """Raised when a log cannot be written or read."""

    exit_code = 1


class LogFileError(LogsError):
    """Raised when a file is not an avops MCAP log (not MCAP, empty, truncated header, foreign)."""

    exit_code = 2


class RecordError(LogsError):
    """Raised when data given to the recorder does not fit its channel (names the field, expected, found)."""

    exit_code = 2


class RecorderClosedError(LogsError):
    """Raised when a message is given to a recorder that is closed or whose writer failed."""

    exit_code = 1


class TopicError(LogsError):
    """Raised when a command names a topic the log does not have (the message lists those it has)."""

    exit_code = 2


class LiveError(LogsError):
    """Raised when the live Foxglove WebSocket server cannot start (e.g. the port is taken)."""

    exit_code = 2


class TasksNotExecutedError(LogsError):
    """Raised when a recorded run left some planned task never executed (an outcome, exit code 1)."""

    exit_code = 1


class OutputError(LogsError):
    """Raised when an output cannot be written safely: it is one of the inputs, another avops is writing it,
    it is a directory, or the write failed (nothing half-written is left); exit code 2."""

    exit_code = 2


class InputFileError(LogsError):
    """Raised when an input is not a regular file (a FIFO, a directory, a device) or is missing; exit code 2."""

    exit_code = 2


class LimitError(LogsError):
    """Raised when an input exceeds a size limit (targets, vehicles, samples, MCAP record bytes); names the
    limit and how to raise it (AVOPS_LIMITS); exit code 2."""

    exit_code = 2
