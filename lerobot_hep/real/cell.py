"""Robot-cell file: the workspace box and speed limits chosen for one real robot cell (docs/hardware.md, section 6).

A small JSON file beside the camera calibration::

    {
      "format": "lerobot_hep.robot_cell",
      "version": 1,
      "workspace_min": [0.25, -0.30, 0.03],
      "workspace_max": [0.70, 0.30, 0.40],
      "max_linear_speed": 0.20,
      "max_angular_speed": 0.80,
      "calibration_path": "extrinsics.json"
    }

``workspace_min/max``: the TCP box in the HEP base frame (what ``x.pos y.pos z.pos`` of the ``ur5e`` robot report,
i.e. the controller's base frame rotated by ``--robot.base_yaw_deg``), metres. ``max_linear_speed`` m/s and
``max_angular_speed`` rad/s bound every command relative to the measured TCP. The four are required;
``calibration_path`` (absolute or relative to the cell file's folder), ``description``, ``format`` and
``version`` are optional. ``--robot.cell_path=cell.json`` loads it when the robot config is validated.

Read the TCP while jogging to the box's corners, then check the file and optionally a TCP position (typed in from
the pendant, or read over RTDE receive; nothing moves)::

    python -m lerobot_hep.real.cell tcp --robot_ip 192.168.1.102 [--base_yaw_deg 0]
    python -m lerobot_hep.real.cell check cell.json [--tcp X Y Z | --robot_ip 192.168.1.102 [--base_yaw_deg 0]]

Pure Python: importing this module loads no device SDK, no numpy and nothing from ``lerobot_hep.sim``.
"""

from __future__ import annotations

import argparse
import json
import math
import numbers
import sys
from dataclasses import dataclass
from pathlib import Path

from .errors import RobotCellError

CELL_FORMAT = "lerobot_hep.robot_cell"
CELL_VERSION = 1
AXES = ("x", "y", "z")
LIMIT_FIELDS = ("workspace_min", "workspace_max", "max_linear_speed", "max_angular_speed")
OPTIONAL_KEYS = ("format", "version", "description", "calibration_path")
# Sanity bounds that catch unit mistakes (the pendant shows millimetres and mm/s), not limits for a cell.
MAX_REACH_M = 1.0  # UR5e reach is 0.85 m from the base axis: no box coordinate is further out
MAX_LINEAR_SPEED = 1.0  # m/s, the UR5e's nominal TCP speed
MAX_ANGULAR_SPEED = math.pi  # rad/s, the UR5e's wrist joint speed limit
UNITS = {"max_linear_speed": ("m/s", MAX_LINEAR_SPEED), "max_angular_speed": ("rad/s", MAX_ANGULAR_SPEED)}


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def as_point(value, name: str) -> tuple[float, float, float]:
    """``value`` as a finite ``(x, y, z)`` in metres within the UR5e's reach; ValueError naming ``name``."""
    items = None if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__") else list(value)
    if items is None or len(items) != 3 or not all(_is_number(v) for v in items):
        raise ValueError(f"{name} must be 3 numbers [x, y, z] in metres, got {value!r}")
    point = tuple(float(v) for v in items)
    for axis, v in zip(AXES, point, strict=True):
        if not math.isfinite(v):
            raise ValueError(f"{name} {axis}={v} is not a finite number")
        if abs(v) > MAX_REACH_M:
            raise ValueError(f"{name} {axis}={v:g} is beyond the UR5e's reach (|{axis}| <= {MAX_REACH_M:g} m): the "
                             "box is in metres, not millimetres")
    return point


def as_speed(value, name: str) -> float:
    """``value`` as a positive finite speed limit below the UR5e's own (``name`` is a key of ``UNITS``)."""
    unit, cap = UNITS[name.rsplit(".", 1)[-1]]
    if not _is_number(value) or not math.isfinite(value):
        raise ValueError(f"{name} must be a number in {unit}, got {value!r}")
    if value <= 0:
        raise ValueError(f"{name} must be positive ({unit}), got {value:g}")
    if value > cap:
        raise ValueError(f"{name}={value:g} {unit} is above {cap:g} {unit}, faster than a UR5e should move under "
                         f"this software: the limit is in {unit} (not mm/s or deg/s)")
    return float(value)


def check_box(lo, hi, lo_name: str, hi_name: str) -> None:
    """ValueError naming every axis where ``lo >= hi``."""
    bad = [f"{a}: {lo_a:g} >= {hi_a:g}" for a, lo_a, hi_a in zip(AXES, lo, hi, strict=True) if lo_a >= hi_a]
    if bad:
        raise ValueError(f"{lo_name} must be below {hi_name} on every axis ({'; '.join(bad)})")


def validate_limits(values: dict, prefix: str = "") -> dict:
    """The four ``LIMIT_FIELDS`` of ``values`` checked and normalized (tuples of floats, floats). Names in errors
    are ``prefix + field`` (``"robot."`` for config fields)."""
    out = {
        "workspace_min": as_point(values["workspace_min"], f"{prefix}workspace_min"),
        "workspace_max": as_point(values["workspace_max"], f"{prefix}workspace_max"),
        "max_linear_speed": as_speed(values["max_linear_speed"], f"{prefix}max_linear_speed"),
        "max_angular_speed": as_speed(values["max_angular_speed"], f"{prefix}max_angular_speed"),
    }
    check_box(out["workspace_min"], out["workspace_max"], f"{prefix}workspace_min", f"{prefix}workspace_max")
    return out


@dataclass(frozen=True)
class RobotCell:
    """The validated content of a robot-cell file."""

    workspace_min: tuple[float, float, float]  # TCP box, lower corner (HEP base frame, metres)
    workspace_max: tuple[float, float, float]  # TCP box, upper corner
    max_linear_speed: float  # m/s
    max_angular_speed: float  # rad/s
    calibration_path: str | None = None  # camera extrinsics JSON, resolved against the cell file's folder
    description: str = ""  # free text (which robot, who checked the box and when)
    path: str | None = None  # the file it was loaded from


def load_cell(path: str | Path) -> RobotCell:
    """Read and validate a robot-cell file; RobotCellError names the file, the problem and the fix."""
    path = Path(path)
    if not path.is_file():
        raise RobotCellError(f"robot cell file {str(path)!r} not found: write one (docs/hardware.md, section 6) or "
                             "give the limits as --robot.workspace_min/max and --robot.max_linear/angular_speed")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise RobotCellError(f"robot cell file {str(path)!r} could not be read: {e}") from e
    except json.JSONDecodeError as e:
        raise RobotCellError(f"robot cell file {str(path)!r} is not valid JSON: {e}") from e
    if not isinstance(data, dict):
        raise RobotCellError(f"robot cell file {str(path)!r} must hold a JSON object with the keys "
                             f"{', '.join(LIMIT_FIELDS)}; got a {type(data).__name__}")
    where = f"robot cell file {str(path)!r}"
    if data.get("format", CELL_FORMAT) != CELL_FORMAT:
        raise RobotCellError(f"{where}: format is {data['format']!r}, expected {CELL_FORMAT!r}")
    if data.get("version", CELL_VERSION) != CELL_VERSION:
        raise RobotCellError(f"{where}: version {data['version']!r} is not supported (this code reads version "
                             f"{CELL_VERSION})")
    unknown = sorted(set(data) - set(LIMIT_FIELDS) - set(OPTIONAL_KEYS))
    if unknown:
        raise RobotCellError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))} (allowed: "
                             f"{', '.join(LIMIT_FIELDS + OPTIONAL_KEYS)}); check the spelling")
    missing = [k for k in LIMIT_FIELDS if k not in data]
    if missing:
        raise RobotCellError(f"{where} lacks {', '.join(map(repr, missing))}: a cell file needs all of "
                             f"{', '.join(LIMIT_FIELDS)} (TCP box in metres, speeds in m/s and rad/s)")
    try:
        limits = validate_limits(data)
    except ValueError as e:
        raise RobotCellError(f"{where}: {e}") from e
    calibration = data.get("calibration_path")
    if calibration is not None:
        if not isinstance(calibration, str) or not calibration:
            raise RobotCellError(f"{where}: calibration_path must be a file path (string), got {calibration!r}")
        resolved = Path(calibration) if Path(calibration).is_absolute() else path.parent / calibration
        if not resolved.is_file():
            raise RobotCellError(f"{where}: calibration_path {calibration!r} (resolved to {str(resolved)!r}) does not "
                                 "exist: fix the path (relative paths start at the cell file's folder) or remove "
                                 "the key and pass --robot.calibration_path")
        calibration = str(resolved)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise RobotCellError(f"{where}: description must be a string")
    return RobotCell(**limits, calibration_path=calibration, description=description, path=str(path))


def check_within_cell(name: str, value, cell: RobotCell) -> None:
    """ValueError unless the explicitly given config value ``name`` is at most as permissive as the cell file's:
    command-line limits may tighten a checked cell (e.g. half speed for a new policy) but never widen it."""
    theirs = getattr(cell, name)
    where = f"the robot cell file {cell.path!r}"
    fix = "edit (and re-check) the cell file to widen the cell's limits"
    if name in UNITS:
        if value > theirs:
            unit = UNITS[name][0]
            raise ValueError(f"robot.{name}={value:g} {unit} exceeds {name}={theirs:g} {unit} of {where}: command-"
                             f"line limits may only tighten the cell's; {fix}")
        return
    lower = name == "workspace_min"
    bad = [f"{a}={v:g} {'below' if lower else 'above'} {t:g}" for a, v, t in zip(AXES, value, theirs, strict=True)
           if (v < t if lower else v > t)]
    if bad:
        raise ValueError(f"robot.{name} reaches outside the box of {where} ({', '.join(bad)}): command-line limits "
                         f"may only tighten the cell's; {fix}")


def read_tcp_position(robot_ip: str, base_yaw_deg: float = 0.0) -> tuple[float, float, float]:
    """The measured TCP position in the HEP base frame over RTDE *receive* only (no control script, nothing
    moves); needs ur_rtde."""
    try:
        import rtde_receive
    except ImportError as e:
        raise ImportError("reading the TCP over RTDE needs ur_rtde: pip install ur-rtde") from e
    r = rtde_receive.RTDEReceiveInterface(robot_ip)
    try:
        x, y, z = (float(v) for v in r.getActualTCPPose()[:3])
    finally:
        r.disconnect()
    c, s = math.cos(math.radians(base_yaw_deg)), math.sin(math.radians(base_yaw_deg))
    return (c * x - s * y, s * x + c * y, z)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="choose and check a robot-cell file (workspace box and speed limits)")
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("tcp", help="print the live TCP position in the HEP base frame (RTDE receive: nothing moves)")
    t.add_argument("--robot_ip", required=True)
    t.add_argument("--base_yaw_deg", type=float, default=0.0, help="as --robot.base_yaw_deg")
    c = sub.add_parser("check", help="validate a cell file and optionally whether a TCP position is inside its box")
    c.add_argument("cell", help="the robot-cell JSON file")
    src = c.add_mutually_exclusive_group()
    src.add_argument("--tcp", type=float, nargs=3, metavar=("X", "Y", "Z"),
                     help="a TCP position in the HEP base frame, metres (e.g. read from the pendant)")
    src.add_argument("--robot_ip", help="read the live TCP over RTDE (receive only: nothing moves)")
    c.add_argument("--base_yaw_deg", type=float, default=0.0, help="as --robot.base_yaw_deg (with --robot_ip)")
    a = p.parse_args(argv)
    if a.cmd == "tcp":
        try:
            x, y, z = read_tcp_position(a.robot_ip, a.base_yaw_deg)
        except ImportError as e:
            print(e, file=sys.stderr)
            return 1
        print(f"TCP x={x:.4f} y={y:.4f} z={z:.4f} m  ([{x:.3f}, {y:.3f}, {z:.3f}])")
        return 0
    try:
        cell = load_cell(a.cell)
    except RobotCellError as e:
        print(f"INVALID: {e}", file=sys.stderr)
        return 1
    box = ", ".join(f"{ax} {lo:.3f}..{hi:.3f}" for ax, lo, hi in zip(AXES, cell.workspace_min, cell.workspace_max,
                                                                         strict=True))
    print(f"{cell.path}: box {box} m; max {cell.max_linear_speed:g} m/s, {cell.max_angular_speed:g} rad/s"
          + (f"; calibration {cell.calibration_path}" if cell.calibration_path else ""))
    if not a.tcp and not a.robot_ip:
        return 0
    try:
        tcp = tuple(a.tcp) if a.tcp else read_tcp_position(a.robot_ip, a.base_yaw_deg)
    except ImportError as e:
        print(e, file=sys.stderr)
        return 1
    from .safety import workspace_violations

    bad = workspace_violations(tcp, cell.workspace_min, cell.workspace_max)
    if bad:
        print("OUTSIDE: " + "; ".join(bad), file=sys.stderr)
        return 1
    margin = min(min(t - lo, hi - t) for t, lo, hi in zip(tcp, cell.workspace_min, cell.workspace_max, strict=True))
    print(f"inside: TCP ({', '.join(f'{v:.3f}' for v in tcp)}) m, {margin:.3f} m from the nearest face")
    return 0


if __name__ == "__main__":
    sys.exit(main())
