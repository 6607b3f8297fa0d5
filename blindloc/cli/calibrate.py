"""``calibrate``: measure the spin rate and heading error, or the drives' speed and spread.

What it measures goes into a robot profile (``-o``, updated when it exists), which every other
command reads with ``--robot``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
import yaml

from blindloc.cli.app import ExitCode, QuietOpt, app, parse_floats
from blindloc.cli.link import robot_failed, wheel_speed
from blindloc.cli.output import err, write_output
from blindloc.cli.profile import (
    DriveSpeedOpt,
    RobotModelOpt,
    RobotOpt,
    SpeedAliasOpt,
    drive_speed,
    robot_profile,
)
from blindloc.errors import InputError
from blindloc.robot import oi
from blindloc.robot.calibration import calibration, drive_calibration
from blindloc.robot.driver import LinkError, Roomba, SafetyAbort, SystemClock, open_port
from blindloc.robot.profile import RobotProfile, calibrated, dump_profile, parse_profile
from blindloc.world import read_text
from blindloc.world.cache import atomic_write


def _base(output: Path, robot: str | None,
          given: dict[str, Any]) -> tuple[RobotProfile, dict[str, Any]]:
    """Return the profile to update and the calibration records it keeps.

    The profile is --robot's, else the output file's when one is there, else nominal.
    """
    records: dict[str, Any] = {}
    if robot is None and output.exists():
        text, source = read_text(str(output), "robot profile")
        existing = parse_profile(text, source)
        held = yaml.safe_load(text).get("calibrated")
        records = dict(held) if isinstance(held, dict) else {}
        return robot_profile(None, existing, **given), records
    return robot_profile(robot, **given), records


def _write(output: Path, profile: RobotProfile, records: dict[str, Any], doc: dict[str, Any],
           kind: str) -> RobotProfile:
    updated = calibrated(profile, doc)
    records[kind] = {k: v for k, v in doc.items() if k != "format"}
    text = dump_profile(updated, records)
    # What is written must load: a measurement out of range is refused, naming its line.
    parse_profile(text, str(output))
    write_output(output, lambda: atomic_write(output, text.encode()))
    return updated


def _calibrate_drives(port: str | None, profile: RobotProfile, records: dict[str, Any],
                      distance: float, drives: int, durations: str | None, output: Path,
                      yes: bool, quiet: bool) -> None:
    robot_model, speed = oi.MODELS[profile.model], profile.drive_speed
    baud = profile.baud or robot_model.baud
    if not 2 <= drives <= 50:
        raise InputError(f"--drives must lie in 2..50, got {drives}")
    if durations is not None:
        times = parse_floats(durations, "--durations")
    else:
        if port is None:
            raise InputError("--port is needed to drive the robot (or give --durations)")
        if not yes and not sys.stdin.isatty():
            raise InputError("refusing to move the robot without a confirmation: pass --yes")
        v = wheel_speed(speed)
        nominal = 2 * speed / robot_model.wheelbase
        times = []
        try:
            roomba = Roomba(open_port(port, baud), robot_model, SystemClock())
        except LinkError as exc:
            robot_failed(exc)
        try:
            roomba.connect()
            roomba.safe()
            for k in range(drives):
                if k:
                    roomba.spin(math.pi, nominal, v)
                times.append(roomba.drive_until_bump(v, 3 * distance / speed + 5).seconds)
        except (SafetyAbort, LinkError) as exc:
            robot_failed(exc)
        finally:
            roomba.close()
    doc = drive_calibration(robot_model.name, speed, distance, times)
    updated = _write(output, profile, records, doc, "drives")
    if not quiet:
        err.print(f"drives: {doc['drive_speed']:.4f} m/s at a commanded {speed:g} m/s (speed "
                  f"factor {updated.speed_factor:g}), speed error {doc['speed_sigma']:.4f}; "
                  f"wrote the robot profile {output}", highlight=False)


@app.command(epilog="Example: blindloc calibrate --port /dev/ttyUSB0 --turns 4 -o robot.yaml; "
                    "then blindloc plan maps/lab.yaml --robot robot.yaml")
def calibrate(
    port: Annotated[str | None, typer.Option(
        "--port", "-p", metavar="PORT", help="Serial port (a device path, a pty path, "
                                             "socket://host:port).")] = None,
    robot: RobotOpt = None,
    model: RobotModelOpt = None,
    speed: DriveSpeedOpt = None,
    speed_alias: SpeedAliasOpt = None,
    turns: Annotated[int, typer.Option(metavar="N", help="Full turns to spin (1..20).")] = 4,
    measured: Annotated[str | None, typer.Option(
        metavar="DEG[,DEG...]",
        help="How far the robot really turned, degrees; several values from repeated runs "
             "also estimate the per-stage heading error. Without it: spin and ask.")] = None,
    output: Annotated[Path, typer.Option(
        "--output", "-o", metavar="FILE",
        help="The robot profile to write (blindloc.robot/1): a profile already there is "
             "updated with what this calibration measures, the rest kept.")
    ] = Path("robot.yaml"),
    yes: Annotated[bool, typer.Option("--yes", "-y", help="Do not ask before spinning.")
                   ] = False,
    distance: Annotated[float | None, typer.Option(
        metavar="D", help="Calibrate the drives instead: the robot stands against a wall "
                          "facing another, its centre D metres from touching it; it drives "
                          "there and back --drives times (a half turn between), and the "
                          "durations give --drive-speed and --speed-sigma.")] = None,
    drives: Annotated[int, typer.Option(metavar="N", help="Timed drives (2..50).")] = 6,
    durations: Annotated[str | None, typer.Option(
        metavar="T[,T...]", help="With --distance: the drives' durations, seconds, measured "
                                 "already (no robot needed).")] = None,
    quiet: QuietOpt = False,
) -> None:
    """Measure the spin rate: spin N timed turns, then say how far the robot really turned.

    With --distance, measure the drives' speed and its spread instead. Either way the result
    goes into a robot profile (-o) that plan, track, simulate and execute read with --robot.
    """
    profile, records = _base(output, robot, {"model": model,
                                             "drive_speed": drive_speed(speed, speed_alias)})
    robot_model, speed_ms = oi.MODELS[profile.model], profile.drive_speed
    baud = profile.baud or robot_model.baud
    v = wheel_speed(speed_ms)
    if distance is not None:
        _calibrate_drives(port, profile, records, distance, drives, durations, output, yes,
                          quiet)
        return
    if not 1 <= turns <= 20:
        raise InputError(f"--turns must lie in 1..20, got {turns}")
    nominal = 2 * speed_ms / robot_model.wheelbase
    seconds = turns * 2 * math.pi / nominal
    values = parse_floats(measured, "--measured") if measured else None
    if values is None or port is not None:
        if port is None:
            raise InputError("--port is needed to spin the robot (or give --measured)")
        if not yes and not sys.stdin.isatty():
            raise InputError("refusing to move the robot without a confirmation: pass --yes")
        if not yes and not typer.confirm(f"Spin {turns} turns ({seconds:.1f} s)?", err=True):
            raise typer.Exit(ExitCode.OK)
        try:
            roomba = Roomba(open_port(port, baud), robot_model, SystemClock())
        except LinkError as exc:
            robot_failed(exc)
        try:
            roomba.connect()
            roomba.safe()
            roomba.spin(turns * 2 * math.pi, nominal, v)
        except (SafetyAbort, LinkError) as exc:
            robot_failed(exc)
        finally:
            roomba.close()
        if values is None:
            answer = typer.prompt(f"It spun {seconds:.2f} s at a nominal {turns * 360} deg. "
                                  "How many degrees did it really turn?", err=True)
            values = parse_floats(answer, "the answer")
    nominal_deg = turns * 360
    if not values or any(not 0.5 * nominal_deg <= d <= 1.5 * nominal_deg for d in values):
        raise InputError(f"measured turns must be degrees within half of the nominal "
                         f"{nominal_deg} deg, got {values}")
    doc = calibration(robot_model.name, speed_ms, nominal, turns, values)
    rate = float(doc["angular_rate"])
    updated = _write(output, profile, records, doc, "spin")
    if not quiet:
        err.print(f"angular rate {rate:.4f} rad/s at {speed_ms:g} m/s ({rate / nominal:.3f} x "
                  f"nominal); sigma {updated.sigma:g} rad ({doc['sigma_source']}), bias sigma "
                  f"{updated.bias_sigma:g}; wrote the robot profile {output}", highlight=False)
