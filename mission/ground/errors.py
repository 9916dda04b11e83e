"""Errors of the ground side: a vehicle unreachable, a mission or command refused, a start impossible."""

from __future__ import annotations

from mission.errors import MissionError


class DispatchError(MissionError):
    """Raised when a vehicle cannot be reached, refuses a mission or a command; names vehicle, item and code."""

    exit_code = 1


class UploadError(DispatchError):
    """Raised when an autopilot refuses or drops a mission upload (the message has the item and the ACK code)."""

    def __init__(self, message: str, vehicle: str, seq: int | None, result: int | None):
        super().__init__(message)
        self.vehicle = vehicle
        self.seq = seq
        self.result = result


class VerifyError(DispatchError):
    """Raised when a read-back mission differs from the uploaded one in a field the autopilot keeps."""


class CommandError(DispatchError):
    """Raised when a COMMAND_LONG is refused (COMMAND_ACK result) or never acknowledged."""


class StartError(DispatchError):
    """Raised before any upload when a vehicle on the ground cannot fly its mission from its home; exit code 2."""

    exit_code = 2
