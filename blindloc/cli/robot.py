"""Robot commands: ``execute`` a plan on a Roomba, ``emulate`` one, ``calibrate`` its spin."""

from __future__ import annotations

import json
import math
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import Annotated, Any, NoReturn

import numpy as np
import typer
import yaml
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from blindloc.cache import atomic_write
from blindloc.cli.app import (
    ExitCode,
    MinHoleOpt,
    RegionOpt,
    SimplifyOpt,
    UnknownFreeOpt,
    app,
    map_options,
    open_plan,
    parse_floats,
)
from blindloc.cli.closed import run_online
from blindloc.cli.output import emit, err, write_output
from blindloc.cli.timing import (
    LatencyOpt,
    LatencySigmaOpt,
    ResolutionOpt,
    SpeedSigmaOpt,
    make_clock,
)
from blindloc.errors import InputError
from blindloc.planio import parse_plan
from blindloc.robot import oi
from blindloc.robot.calibration import calibration, drive_calibration, parse_calibration
from blindloc.robot.driver import LinkError, Roomba, SafetyAbort, SystemClock, open_port
from blindloc.world import read_text

#: Drive time (s) allowed without a bump when no map says how far a drive can go.
MAX_DRIVE_S = 60.0

PortOpt = Annotated[str, typer.Option(
    "--port", "-p", metavar="PORT", show_default=False,
    help="Serial port: /dev/ttyUSB0, a pty path from 'blindloc emulate', socket://host:port "
         "or any pyserial URL.")]
ModelOpt = Annotated[str, typer.Option(
    "--model", metavar="|".join(oi.MODELS),
    help="Robot generation: sets the default baud and the wheelbase.")]
SpeedOpt = Annotated[float, typer.Option(
    "--speed", metavar="M/S", help="Wheel speed for drives and spins, metres per second "
                                   "(0.02 .. 0.5).")]


def _model(name: str) -> oi.Model:
    if name not in oi.MODELS:
        raise InputError(f"--model must be one of {', '.join(oi.MODELS)}, got {name!r}")
    return oi.MODELS[name]


def _speed(speed: float) -> int:
    if not (math.isfinite(speed) and 0.02 <= speed <= 0.5):
        raise InputError(f"--speed must lie in 0.02 .. 0.5 m/s, got {speed:g}")
    return round(speed * 1000)


def _baud(text: str, model: oi.Model) -> int | None:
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


def read_calibration(path: Path) -> dict[str, Any]:
    """Read a calibration file written by ``blindloc calibrate``."""
    return parse_calibration(*read_text(str(path), "calibration"))


class _Stop(BaseException):
    """SIGTERM, turned into an exception so that the motors stop on the way out.

    A BaseException, so that no ``except Exception`` on the way (a serial read, the baud
    probe) mistakes it for a link error.
    """


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise _Stop()


def _robot_failed(exc: SafetyAbort | LinkError) -> NoReturn:
    """Say why the robot stopped and exit 4 (safety) or 5 (link)."""
    if isinstance(exc, SafetyAbort):
        err.print(f"aborted: {exc}")
        raise typer.Exit(ExitCode.SAFETY_ABORT) from None
    err.print(f"link error: {exc}")
    raise typer.Exit(ExitCode.LINK_ERROR) from None


def _dry_run(turns: list[float], rate: float, speed: int) -> None:
    def show(what: str, data: bytes) -> None:
        emit(f"{what:<34} {' '.join(str(b) for b in data)}")

    show("stop a stale stream", oi.pause_stream())
    show("start (Passive)", bytes([oi.START]))
    show("query bumps, drops, cliffs", oi.query(1))
    show("safe", bytes([oi.CONTROL]))
    for k, turn in enumerate(turns, start=1):
        if turn:
            show(f"stage {k}: spin {math.degrees(turn):+.1f} deg for "
                 f"{abs(turn) / rate:.3f} s", oi.drive(speed, oi.SPIN_LEFT if turn > 0
                                                       else oi.SPIN_RIGHT))
            show(f"stage {k}: stop", oi.stop())
        show(f"stage {k}: drive straight", oi.drive(speed, oi.STRAIGHT))
        show(f"stage {k}: poll every 15 ms", oi.query(1))
        show(f"stage {k}: stop at the bump", oi.stop())
    show("end: stop", oi.stop())
    show("end: Passive", bytes([oi.START]))


@app.command(epilog="Example: blindloc execute lab-plan.json --port /dev/ttyUSB0 --map "
                    "maps/lab.yaml --log run.jsonl. Exit codes: 0 done, 4 aborted for "
                    "safety, 5 link error, 130 interrupted (motors stopped).")
def execute(
    plan_file: Annotated[str, typer.Argument(metavar="PLAN", show_default=False,
                                             help="Plan file (JSON), or - for stdin.")],
    port: Annotated[str | None, typer.Option(
        "--port", "-p", metavar="PORT", help="Serial port (see 'calibrate --help'); not "
                                             "needed with --dry-run.")] = None,
    baud: Annotated[str, typer.Option(
        metavar="auto|default|115200|57600|19200",
        help="Baud rate; auto probes 115200, 57600, 19200; default: the model's.")
    ] = "default",
    model: ModelOpt = "create2",
    calibration: Annotated[Path | None, typer.Option(
        metavar="FILE", help="calib.yaml from 'blindloc calibrate': the measured spin rate.")
    ] = None,
    speed: SpeedOpt = 0.2,
    map_file: Annotated[str | None, typer.Option(
        "--map", "-m", metavar="MAP",
        help="The plan's map: its SHA-256 must match, and it bounds how long a drive may "
             "take.")] = None,
    log: Annotated[Path | None, typer.Option(
        metavar="FILE", help="Write one JSON line per stage here (stage, turn, seconds "
                             "spun and driven, bump bits).")] = None,
    max_drive_s: Annotated[float | None, typer.Option(
        metavar="S", show_default=f"from --map, else {MAX_DRIVE_S:g}",
        help="Abort if a drive runs this many seconds without a bump.")] = None,
    dry_run: Annotated[bool, typer.Option(
        "--dry-run", help="Print the command bytes of the run on stdout; no port.")] = False,
    full: Annotated[bool, typer.Option(
        "--full", help="Full mode instead of Safe: the robot's own cliff and wheel-drop "
                       "reflexes are off (blindloc still aborts on them).")] = False,
    yes: Annotated[bool, typer.Option(
        "--yes", "-y", help="Do not ask before moving the robot.")] = False,
    online: Annotated[bool, typer.Option(
        "--online", help="Close the loop (needs --map): choose each stage's heading from "
                         "the belief the drives' measured durations have sharpened, until "
                         "its peak reaches the plan's 1 - delta; the log adds the peak, its "
                         "cell and point. Exit 3 if it does not, 6 at an impossible drive.")
    ] = False,
    speed_sigma: SpeedSigmaOpt = 0.03,
    latency: LatencyOpt = 0.1,
    latency_sigma: LatencySigmaOpt = 0.02,
    clock_resolution: ResolutionOpt = 0.015,
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,
) -> None:
    """Replay a plan on a Roomba: per stage, spin by the turn, drive until the bump."""
    robot_model = _model(model)
    v = _speed(speed)
    rate = 2 * speed / robot_model.wheelbase
    if calibration is not None:
        cal = read_calibration(calibration)
        # The calibrated rate scales with wheel speed.
        rate = float(cal["angular_rate"]) * speed / float(cal["speed"])
    if map_file is not None:
        run = open_plan(plan_file, map_file, None, False,
                        map_options(region, unknown_free, simplify, min_hole_area), quiet=False)
        doc, turns = run.doc, [float(s["turn"]) for s in run.doc["steps"]]
        lo, hi = np.min(run.world.cspace.rings[0], axis=0), np.max(run.world.cspace.rings[0],
                                                                   axis=0)
        longest = float(np.hypot(*(hi - lo)))
        limit = max_drive_s if max_drive_s is not None else 1.5 * longest / speed + 2.0
    else:
        text, source = read_text(plan_file, "plan")
        doc = parse_plan(text, source)
        turns = [float(s["turn"]) for s in doc["steps"]]
        limit = max_drive_s if max_drive_s is not None else MAX_DRIVE_S
    if not (math.isfinite(limit) and limit > 0):
        raise InputError(f"--max-drive-s must be > 0 seconds, got {limit:g}")
    clock = make_clock(speed, speed_sigma, latency, latency_sigma, clock_resolution)
    if online and (map_file is None or dry_run):
        raise InputError("--online needs --map (its belief lives on the map) and a robot, "
                         "not --dry-run")
    if dry_run:
        _dry_run(turns, rate, v)
        return
    if port is None:
        raise InputError("--port is needed to move a robot (or use --dry-run)")
    rate_baud = _baud(baud, robot_model)
    x, y = doc["result"]["point"]
    err.print(f"plan: {len(turns)} stages for map {doc['map']['name']!r}; the robot should end "
              f"within {doc['model']['epsilon']:g} m of ({x:.3f}, {y:.3f}) with probability "
              f"{doc['result']['probability']:.3f}. Speed {speed:g} m/s, spin rate "
              f"{rate:.3f} rad/s, drives abort after {limit:.0f} s.")
    if not yes:
        if not sys.stdin.isatty():
            raise InputError("refusing to move the robot without a confirmation: pass --yes")
        where = "anywhere in the room" if doc.get("start") == "anywhere" else \
            "against a wall"
        if not typer.confirm(f"Place the robot {where}, facing the plan's initial heading "
                             f"({float(doc['initial_heading']):.3f} rad). Start?", err=True):
            raise typer.Exit(ExitCode.OK)
    sink = None
    if log is not None:
        try:
            # Opened before the robot moves; each stage's line is flushed as it happens.
            sink = log.open("w", encoding="utf-8")
        except OSError as exc:
            raise InputError(f"--log {log}: cannot write: {exc.strerror or exc}") from None
    robot: Roomba | None = None
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        robot = Roomba(open_port(port, rate_baud or robot_model.baud), robot_model,
                       SystemClock())
        if rate_baud is None:
            found = robot.probe()
            err.print(f"the robot answers at {found} baud")
        else:
            robot.connect()
        if full:
            robot.full()
        else:
            robot.safe()
        if online:
            run_online(robot, run, clock, rate, v, limit, sink)
            return
        with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                      console=err, transient=True, disable=not err.is_terminal) as bar:
            task = bar.add_task("stage 1", total=len(turns))
            for k, turn in enumerate(turns, start=1):
                bar.update(task, description=f"stage {k}/{len(turns)}: spin")
                spun = robot.spin(turn, rate, v)
                bar.update(task, description=f"stage {k}/{len(turns)}: drive")
                drove = robot.drive_until_bump(v, limit)
                if sink is not None:
                    sink.write(json.dumps({"stage": k, "turn": turn, "spin_s": round(spun, 4),
                                           "drive_s": round(drove.seconds, 4),
                                           "bumps": drove.bumps}) + "\n")
                    sink.flush()
                bar.advance(task)
        err.print(f"done: {len(turns)} stages")
    except (SafetyAbort, LinkError) as exc:
        _robot_failed(exc)
    except (_Stop, KeyboardInterrupt) as exc:
        what = "terminated" if isinstance(exc, _Stop) else "interrupted"
        err.print(f"{what}: motors stopped, robot in Passive mode")
        raise typer.Exit(ExitCode.INTERRUPTED) from None
    finally:
        if robot is not None:
            robot.close()
        signal.signal(signal.SIGTERM, previous)
        if sink is not None:
            sink.close()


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
