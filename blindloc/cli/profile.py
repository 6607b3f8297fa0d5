"""The robot's options, one name per quantity on every command, and the profile they override.

Every robot quantity is an option that defaults to None, "not given": the value then comes
from ``--robot FILE``, else from the profile a plan records, else from the nominal robot.
"""

from __future__ import annotations

from typing import Annotated, Any

import typer

from blindloc.errors import InputError
from blindloc.robot import oi
from blindloc.robot.profile import RobotProfile, nominal
from blindloc.world import read_robot

_FROM = "the profile's; nominal"

_PROFILE = ("A robot profile (blindloc.robot/1, docs/robot-profile.md), as blindloc calibrate "
            "writes; or the name of a shipped one: create2, roomba500.")
_GIVES = "It gives every robot option not given on the command line."
RobotOpt = Annotated[str | None, typer.Option(
    "--robot", metavar="FILE", show_default="a nominal Create 2",
    help=f"{_PROFILE} {_GIVES}")]
#: simulate and execute: the robot a plan records is the default.
PlanRobotOpt = Annotated[str | None, typer.Option(
    "--robot", metavar="FILE", show_default="the plan's, else a nominal Create 2",
    help=f"{_PROFILE} The robot simulated or driven is this one, not the one the plan "
         f"records: its model, baud, measured spin rate, drive speed and clock. {_GIVES}")]
#: emulate: the virtual robot's own numbers.
EmulatedRobotOpt = Annotated[str | None, typer.Option(
    "--robot", metavar="FILE", show_default="an ideal Create 2",
    help=f"{_PROFILE} The virtual robot has its radius, heading error, drive-time errors, "
         "model and baud. Without it: no drive-time errors at all.")]
SigmaOpt = Annotated[float | None, typer.Option(
    "--sigma", metavar="RAD", show_default=f"{_FROM} 0.01",
    help="Per-stage heading error std. dev., radians, 0..10 (it accumulates: "
         "sigma*sqrt(k) at stage k).")]
BiasSigmaOpt = Annotated[float | None, typer.Option(
    "--bias-sigma", metavar="F", show_default=f"{_FROM} 0",
    help="The spin rate's calibration residual: each turn is 1 + B times the commanded one, "
         "B ~ N(0, F^2), a fraction (0.02: B typically within 2%).")]
DriveSpeedOpt = Annotated[float | None, typer.Option(
    "--drive-speed", metavar="M/S", show_default=f"{_FROM} 0.2",
    help="The commanded speed of drives and spins, metres per second, 0.02..0.5; the clock "
         "expects drive speed x the profile's speed_factor (what calibrate --distance "
         "measured).")]
SpeedAliasOpt = Annotated[float | None, typer.Option(
    "--speed", metavar="M/S", hidden=True, help="The old name of --drive-speed.")]
SpeedSigmaOpt = Annotated[float | None, typer.Option(
    "--speed-sigma", metavar="F", show_default=f"{_FROM} 0.03",
    help="Std. dev. of a drive's speed error, a fraction of its duration (0.03: a 5 s "
         "drive takes 5 s +- 0.15 s); blindloc calibrate --distance measures it.")]
LatencyOpt = Annotated[float | None, typer.Option(
    "--latency", metavar="S", show_default=f"{_FROM} 0.1",
    help="Mean start-and-stop latency of a drive, seconds.")]
LatencySigmaOpt = Annotated[float | None, typer.Option(
    "--latency-sigma", metavar="S", show_default=f"{_FROM} 0.05",
    help="Std. dev. of that latency, seconds.")]
ResolutionOpt = Annotated[float | None, typer.Option(
    "--clock-resolution", metavar="S", show_default=f"{_FROM} 0.015",
    help="The driver's sensor polling period, seconds: a bump is seen up to this late.")]
RobotModelOpt = Annotated[str | None, typer.Option(
    "--model", metavar="|".join(oi.MODELS), show_default="the profile's; nominal create2",
    help="Robot generation: sets the default baud and the wheelbase.")]
BaudOpt = Annotated[str | None, typer.Option(
    "--baud", metavar="auto|default|115200|57600|19200",
    show_default="the profile's; else the model's",
    help="Baud rate; auto probes 115200, 57600, 19200; default: the model's.")]


def robot_profile(robot: str | None, base: RobotProfile | None = None,
                  **given: Any) -> RobotProfile:
    """Return the profile a command runs with, the options given on its command line in it.

    The profile is ``--robot``'s, else ``base`` (the one a plan records), else nominal.

    Raises
    ------
    InputError
        The profile cannot be read, or ``--model`` names no robot generation.
    """
    if robot is not None:
        profile = read_robot(robot)
    else:
        profile = base if base is not None else nominal()
    model = given.get("model")
    if model is not None and model not in oi.MODELS:
        raise InputError(f"--model must be one of {', '.join(oi.MODELS)}, got {model!r}")
    return profile.override(**given)


def drive_speed(new: float | None, old: float | None) -> float | None:
    """``--drive-speed``, or ``--speed``, its old name (not both)."""
    if new is not None and old is not None:
        raise InputError("--speed is the old name of --drive-speed: give one of them")
    return new if new is not None else old

