"""``calibrate``: measure the spin rate and heading error, or the drives' speed and spread."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated

import typer
import yaml

from blindloc.cli.app import ExitCode, app, parse_floats
from blindloc.cli.output import err, write_output
from blindloc.cli.robot import ModelOpt, SpeedOpt, _model, _robot_failed, _speed
from blindloc.errors import InputError
from blindloc.robot import oi
from blindloc.robot.calibration import calibration, drive_calibration
from blindloc.robot.driver import LinkError, Roomba, SafetyAbort, SystemClock, open_port
from blindloc.world.cache import atomic_write


def _calibrate_drives(port: str | None, robot_model: oi.Model, speed: float, distance: float,
                      drives: int, durations: str | None, output: Path, yes: bool) -> None:
    if not 2 <= drives <= 50:
        raise InputError(f"--drives must lie in 2..50, got {drives}")
    if durations is not None:
        times = parse_floats(durations, "--durations")
    else:
        if port is None:
            raise InputError("--port is needed to drive the robot (or give --durations)")
        if not yes and not sys.stdin.isatty():
            raise InputError("refusing to move the robot without a confirmation: pass --yes")
        v = _speed(speed)
        nominal = 2 * speed / robot_model.wheelbase
        times = []
        try:
            robot = Roomba(open_port(port, robot_model.baud), robot_model, SystemClock())
            robot.connect()
            robot.safe()
            for k in range(drives):
                if k:
                    robot.spin(math.pi, nominal, v)
                times.append(robot.drive_until_bump(v, 3 * distance / speed + 5).seconds)
        except (SafetyAbort, LinkError) as exc:
            _robot_failed(exc)
        finally:
            robot.close()
    doc = drive_calibration(robot_model.name, speed, distance, times)
    write_output(output, lambda: atomic_write(output, yaml.safe_dump(doc, sort_keys=False)
                                             .encode()))
    err.print(f"drives: {doc['drive_speed']:.4f} m/s at a commanded {speed:g} m/s, speed "
              f"error {doc['speed_sigma']:.4f} (--drive-speed {doc['drive_speed']:g} "
              f"--speed-sigma {doc['speed_sigma']:g}); wrote {output}", highlight=False)


@app.command(epilog="Example: blindloc calibrate --port /dev/ttyUSB0 --turns 4 -o calib.yaml")
def calibrate(
    port: Annotated[str | None, typer.Option(
        "--port", "-p", metavar="PORT", help="Serial port (a device path, a pty path, "
                                             "socket://host:port).")] = None,
    model: ModelOpt = "create2",
    speed: SpeedOpt = 0.2,
    turns: Annotated[int, typer.Option(metavar="N", help="Full turns to spin (1..20).")] = 4,
    measured: Annotated[str | None, typer.Option(
        metavar="DEG[,DEG...]",
        help="How far the robot really turned, degrees; several values from repeated runs "
             "also estimate the per-stage heading error. Without it: spin and ask.")] = None,
    output: Annotated[Path, typer.Option(
        "--output", "-o", metavar="FILE", help="Where to write the calibration.")
    ] = Path("calib.yaml"),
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
) -> None:
    """Measure the spin rate: spin N timed turns, then say how far the robot really turned.

    With --distance, measure the drives' speed and its spread instead.
    """
    robot_model = _model(model)
    v = _speed(speed)
    if distance is not None:
        _calibrate_drives(port, robot_model, speed, distance, drives, durations, output, yes)
        return
    if not 1 <= turns <= 20:
        raise InputError(f"--turns must lie in 1..20, got {turns}")
    nominal = 2 * speed / robot_model.wheelbase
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
            robot = Roomba(open_port(port, robot_model.baud), robot_model, SystemClock())
        except LinkError as exc:
            _robot_failed(exc)
        try:
            robot.connect()
            robot.safe()
            robot.spin(turns * 2 * math.pi, nominal, v)
        except (SafetyAbort, LinkError) as exc:
            _robot_failed(exc)
        finally:
            robot.close()
        if values is None:
            answer = typer.prompt(f"It spun {seconds:.2f} s at a nominal {turns * 360} deg. "
                                  "How many degrees did it really turn?", err=True)
            values = parse_floats(answer, "the answer")
    nominal_deg = turns * 360
    if not values or any(not 0.5 * nominal_deg <= d <= 1.5 * nominal_deg for d in values):
        raise InputError(f"measured turns must be degrees within half of the nominal "
                         f"{nominal_deg} deg, got {values}")
    doc = calibration(robot_model.name, speed, nominal, turns, values)
    rate = float(doc["angular_rate"])
    write_output(output, lambda: atomic_write(output, yaml.safe_dump(doc, sort_keys=False)
                                             .encode()))
    err.print(f"angular rate {rate:.4f} rad/s at {speed:g} m/s ({rate / nominal:.3f} x "
              f"nominal); sigma {doc['sigma']:g} rad ({doc['sigma_source']}); wrote {output}")
