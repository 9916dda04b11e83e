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
