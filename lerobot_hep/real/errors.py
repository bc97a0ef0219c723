"""Faults raised by the real-robot stack. Every safety fault names what went wrong and has already stopped motion
when it reaches the caller (the robot stops the arm before raising)."""

from __future__ import annotations


class SafetyFault(RuntimeError):  # noqa: N818  (the public base name; its subclasses end in Error)
    """Base class: motion was stopped because of this fault."""


class ConnectionLostError(SafetyFault):
    """The RTDE (or simulated) arm connection dropped."""


class ProtectiveStopError(SafetyFault):
    """The UR controller reports a protective stop (collision, limit violation); unlock it on the pendant."""


class EmergencyStopError(SafetyFault):
    """An emergency stop is active."""


class StaleFrameError(SafetyFault):
    """A camera frame is older than the configured maximum age (camera hung or unplugged)."""


class TeleopDisconnectedError(SafetyFault):
    """The SpaceMouse stopped answering (unplugged, HID error)."""


class InvalidTeleopInputError(SafetyFault):
    """The SpaceMouse kept sending NaN/inf axes."""


class InvalidCommandError(SafetyFault):
    """An action with NaN/inf entries or missing keys reached the robot."""


class OutsideWorkspaceError(SafetyFault):
    """At connect the measured TCP is outside the workspace box: jog the arm inside it (or fix the box) first."""


class CalibrationError(ValueError):
    """A camera-extrinsics file or calibration data set is malformed."""


class RobotCellError(ValueError):
    """A robot-cell file (workspace box and speed limits, ``lerobot_hep.real.cell``) is missing or malformed."""
