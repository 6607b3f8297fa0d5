"""The link to a robot, shared by the commands that move one: speeds, baud, stopping safely."""

from __future__ import annotations

import math
from types import FrameType
from typing import NoReturn

import typer

from blindloc.cli.app import ExitCode
from blindloc.cli.output import err
from blindloc.errors import InputError
from blindloc.robot import oi
from blindloc.robot.driver import LinkError, SafetyAbort
from blindloc.robot.profile import RobotProfile


def wheel_speed(speed: float) -> int:
    """Return the OI's wheel speed (mm/s) for a drive speed in m/s, checked."""
    if not (math.isfinite(speed) and 0.02 <= speed <= 0.5):
        raise InputError(f"--drive-speed must lie in 0.02 .. 0.5 m/s, got {speed:g}")
    return round(speed * 1000)


def spin_rate(profile: RobotProfile) -> float:
    """Return the spin rate at the profile's drive speed, rad/s: measured, else nominal."""
    measured = profile.spin_rate_at(profile.drive_speed)
    return measured if measured is not None else \
        2 * profile.drive_speed / oi.MODELS[profile.model].wheelbase


def baud_of(text: str | None, profile: RobotProfile) -> int | None:
    """Return the baud of --baud (None: probe), else the profile's, else its model's."""
    model = oi.MODELS[profile.model]
    if text is None:
        return profile.baud if profile.baud is not None else model.baud
    if text == "auto":
        return None
    if text == "default":
        return model.baud
    try:
        rate = int(text)
    except ValueError:
        rate = 0
    if rate not in oi.BAUD_CODES:
        raise InputError(f"--baud must be auto, default or one of 19200, 57600, 115200, "
                         f"got {text!r}")
    return rate


class Stop(BaseException):
    """SIGTERM, turned into an exception so that the motors stop on the way out.

    A BaseException, so that no ``except Exception`` on the way (a serial read, the baud
    probe) mistakes it for a link error.
    """


def on_sigterm(signum: int, frame: FrameType | None) -> None:
    """Turn SIGTERM into :class:`Stop`."""
    raise Stop()


def robot_failed(exc: SafetyAbort | LinkError) -> NoReturn:
    """Say why the robot stopped and exit 4 (safety) or 5 (link)."""
    if isinstance(exc, SafetyAbort):
        err.print(f"aborted: {exc}")
        raise typer.Exit(ExitCode.SAFETY_ABORT) from None
    err.print(f"link error: {exc}")
    raise typer.Exit(ExitCode.LINK_ERROR) from None
