"""Errors of mission/: one base; bad scenario or usage (exit code 2) and outcomes (exit code 1)."""


class MissionError(Exception):
    """Raised when a mission step fails (a link, an upload, a vehicle)."""

    exit_code = 1


class ScenarioError(MissionError):
    """Raised when a scenario file is malformed; the message names the file and the field path."""

    exit_code = 2
