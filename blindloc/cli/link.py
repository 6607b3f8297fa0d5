"""The link to a robot, shared by the commands that move one: speeds, baud, stopping safely."""

from __future__ import annotations

import math
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import IO, NoReturn

import typer

from blindloc.cli.app import ExitCode
from blindloc.cli.output import err
from blindloc.errors import InputError
from blindloc.robot import oi
from blindloc.robot.driver import Clock, LinkError, Roomba, SafetyAbort, open_port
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


@contextmanager
def connected(port: str, baud: int | None, model: oi.Model, clock: Clock,
              full: bool = False, sink: IO[str] | None = None) -> Iterator[Roomba]:
    """Open the robot, in Safe (or Full) mode, for the block; every way out stops it.

    ``baud`` None probes for it. A safety abort or a link error exits 4 or 5, SIGTERM and
    Ctrl-C exit 130; the port is closed, SIGTERM's handler restored and ``sink`` (a run's
    log) closed on the way out.
    """
    roomba: Roomba | None = None
    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        roomba = Roomba(open_port(port, baud or model.baud), model, clock)
        if baud is None:
            err.print(f"the robot answers at {roomba.probe()} baud")
        else:
            roomba.connect()
        if full:
            roomba.full()
        else:
            roomba.safe()
        yield roomba
    except (SafetyAbort, LinkError) as exc:
        robot_failed(exc)
    except (Stop, KeyboardInterrupt) as exc:
        what = "terminated" if isinstance(exc, Stop) else "interrupted"
        err.print(f"{what}: motors stopped, robot in Passive mode")
        raise typer.Exit(ExitCode.INTERRUPTED) from None
    finally:
        if roomba is not None:
            roomba.close()
        signal.signal(signal.SIGTERM, previous)
        if sink is not None:
            sink.close()
