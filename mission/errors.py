"""Errors of mission/: one base; bad scenario or usage (exit code 2) and outcomes (exit code 1)."""


class MissionError(Exception):
    """Raised when a mission step fails (a link, an upload, a vehicle)."""

    exit_code = 1


class ScenarioError(MissionError):
    """Raised when a scenario file is malformed; the message names the file and the field path."""

    exit_code = 2


class UsageError(MissionError):
    """Raised when a command's flags are out of range or contradict each other, or an output path would leave
    its folder; the message names the flag (or the name) and says what was expected and what was found."""

    exit_code = 2


class BatchError(MissionError):
    """Raised when a batch cannot go on as a whole (no scheduler, a results directory made by another batch); exit code 1."""

    exit_code = 1


class BatchInputError(BatchError):
    """Raised on bad batch input (a --vary value, a run count, a directory); the message says what was expected and found; exit code 2."""

    exit_code = 2


class RunFailedError(BatchError):
    """Raised in a Dask worker when one run fails (its process crashed, was killed or timed out); the batch records it and goes on."""
