"""Errors of the robot adapter; every one says which robot and why."""

from __future__ import annotations

from dgmem.common.errors import EStopped, InvalidInput, RobotUnavailable

__all__ = ["BadRobotMessage", "EStopped", "RobotUnavailable"]   # the first two live in common


class BadRobotMessage(InvalidInput):
    """A robot message that cannot be used. ``reason`` is a short counter name
    (``health()`` counts each), the message says what was wrong with which value."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason
