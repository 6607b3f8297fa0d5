"""Robot commands: ``execute`` a plan on a Roomba (open loop, or ``--online``)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from blindloc.cli.app import (
    ExitCode,
    MinHoleOpt,
    QuietOpt,
    RegionOpt,
    SimplifyOpt,
    UnknownFreeOpt,
    app,
    map_options,
    open_plan,
)
from blindloc.cli.link import baud_of, connected, spin_rate, wheel_speed
from blindloc.cli.loop import drive_on, goal_plan, run_online
from blindloc.cli.output import emit, err
from blindloc.cli.profile import (
    BaudOpt,
    DriveSpeedOpt,
    LatencyOpt,
    LatencySigmaOpt,
    PlanRobotOpt,
    ResolutionOpt,
    RobotModelOpt,
    SpeedAliasOpt,
    SpeedSigmaOpt,
    drive_speed,
    robot_profile,
)
from blindloc.cli.timing import (
    LookaheadOpt,
    SpeedPriorOpt,
    SpinPriorOpt,
    lookahead_score,
    make_clock,
    rate_prior,
)
from blindloc.errors import InputError
from blindloc.planning.online import Localizer, Policy
from blindloc.planning.planio import parse_plan
from blindloc.robot import oi
from blindloc.robot.driver import SystemClock
from blindloc.robot.profile import profile_from_dict
from blindloc.world import read_text

#: Drive time (s) allowed without a bump when no map says how far a drive can go.
MAX_DRIVE_S = 60.0

PortOpt = Annotated[str, typer.Option(
    "--port", "-p", metavar="PORT", show_default=False,
    help="Serial port: /dev/ttyUSB0, a pty path from 'blindloc emulate', socket://host:port "
         "or any pyserial URL.")]
CalibrationOpt = Annotated[str | None, typer.Option(
    "--calibration", metavar="FILE", hidden=True, help="The old name of --robot.")]


def _dry_run(turns: list[float], stops: list[float | None], rate: float, speed: int) -> None:
    def show(what: str, data: bytes) -> None:
        emit(f"{what:<34} {' '.join(str(b) for b in data)}")

    show("stop a stale stream", oi.pause_stream())
    show("start (Passive)", bytes([oi.START]))
    show("query bumps, drops, cliffs", oi.query(1))
    show("safe", bytes([oi.CONTROL]))
    for k, (turn, stop) in enumerate(zip(turns, stops, strict=True), start=1):
        if turn:
            show(f"stage {k}: spin {math.degrees(turn):+.1f} deg for "
                 f"{abs(turn) / rate:.3f} s", oi.drive(speed, oi.SPIN_LEFT if turn > 0
                                                       else oi.SPIN_RIGHT))
            show(f"stage {k}: stop", oi.stop())
        show(f"stage {k}: drive straight", oi.drive(speed, oi.STRAIGHT))
        show(f"stage {k}: poll every 15 ms", oi.query(1))
        show(f"stage {k}: stop at the bump" if stop is None else
             f"stage {k}: stop at the bump or after {stop:.3f} s", oi.stop())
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
    robot: PlanRobotOpt = None,
    calibration: CalibrationOpt = None,
    baud: BaudOpt = None,
    model: RobotModelOpt = None,
    speed: DriveSpeedOpt = None,
    speed_alias: SpeedAliasOpt = None,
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
                         "its peak reaches 1 - delta/10 (the plan's delta); the log adds the "
                         "peak, its cell and point. Exit 3 if it does not, 6 at an "
                         "impossible drive. A goal plan's robot then drives on to the goal "
                         "by the goal's plan made from what the loop learnt (as localize "
                         "--goal).")
    ] = False,
    lookahead: LookaheadOpt = "reach",
    spin_prior: SpinPriorOpt = None,
    speed_prior: SpeedPriorOpt = None,
    speed_sigma: SpeedSigmaOpt = None,
    latency: LatencyOpt = None,
    latency_sigma: LatencySigmaOpt = None,
    clock_resolution: ResolutionOpt = None,
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Replay a plan on a Roomba: per stage, spin by the turn, drive until the bump.

    A step with a distance (a goal plan's last drives) stops when the clock says it has gone
    that far at the drive speed, or at the bump if a wall comes first.
    """
    if robot is not None and calibration is not None:
        raise InputError("--calibration is the old name of --robot: give one of them")
    robot = robot if robot is not None else calibration
    given = {"model": model, "drive_speed": drive_speed(speed, speed_alias),
             "speed_sigma": speed_sigma, "latency": latency, "latency_sigma": latency_sigma,
             "clock_resolution": clock_resolution}
    run = None
    if map_file is not None:
        run = open_plan(plan_file, map_file, None, False,
                        map_options(region, unknown_free, simplify, min_hole_area), quiet=quiet)
        doc = run.doc
        lo, hi = np.min(run.world.cspace.rings[0], axis=0), np.max(run.world.cspace.rings[0],
                                                                   axis=0)
        longest = float(np.hypot(*(hi - lo)))
        made = run.robot
    else:
        text, source = read_text(plan_file, "plan")
        doc = parse_plan(text, source)
        made = None if doc.get("robot") is None else \
            profile_from_dict(doc["robot"], f"{source}: robot")
    profile = robot_profile(robot, made, **given)
    turns = [float(s["turn"]) for s in doc["steps"]]
    # A stopped drive runs its distance at the drive speed, and the latency the start and
    # the stop cost besides (the drive-time model's mean).
    stops = [None if s.get("distance") is None else
             float(s["distance"]) / profile.drive_speed + profile.latency for s in doc["steps"]]
    speed_ms = profile.drive_speed
    v = wheel_speed(speed_ms)
    rate = spin_rate(profile)
    robot_model = oi.MODELS[profile.model]
    if run is not None:
        limit = max_drive_s if max_drive_s is not None else 1.5 * longest / speed_ms + 2.0
    else:
        limit = max_drive_s if max_drive_s is not None else MAX_DRIVE_S
    if not (math.isfinite(limit) and limit > 0):
        raise InputError(f"--max-drive-s must be > 0 seconds, got {limit:g}")
    clock = make_clock(profile)
    score = lookahead_score(lookahead, online)
    if online and (map_file is None or dry_run):
        raise InputError("--online needs --map (its belief lives on the map) and a robot, "
                         "not --dry-run")
    if dry_run:
        _dry_run(turns, stops, rate, v)
        return
    if port is None:
        raise InputError("--port is needed to move a robot (or use --dry-run)")
    rate_baud = baud_of(baud, profile)
    x, y = doc["result"]["point"]
    if not quiet:
        err.print(f"plan: {len(turns)} stages for map {doc['map']['name']!r}; the robot should end "
                  f"within {doc['model']['epsilon']:g} m of ({x:.3f}, {y:.3f}) with "
                  f"probability {doc['result']['probability']:.3f}. Speed {speed_ms:g} m/s, "
                  f"spin rate {rate:.3f} rad/s, drives abort after {limit:.0f} s.")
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
    with connected(port, rate_baud, robot_model, SystemClock(), full, sink) as roomba:
        if online and run is not None:
            most = int(run.doc["planner"].get("max_steps", 40))
            policy = Policy(delta=float(run.doc["planner"]["delta"]),
                            max_stages=min(most, 200), score=score)
            loc = Localizer(run.world.cells, run.world.profiles, profile.sigma, clock, policy,
                            np.random.default_rng(1), start=run.start,
                            initial_sigma=run.initial_sigma,
                            initial_heading=float(run.doc.get("initial_heading", 0.0)),
                            rates=rate_prior(profile, spin_prior, speed_prior))
            run_online(roomba, run.world, loc, rate, v, limit, sink, quiet=quiet)
            goal = doc["result"].get("goal")
            if goal is not None:
                # A goal plan: drive on by the goal's plan made from what the loop learnt.
                onward_plan, o = goal_plan(run.world, loc, (float(goal[0]), float(goal[1])),
                                           profile, policy.delta)
                drive_on(roomba, onward_plan, o, rate, v, profile.clock_speed,
                         profile.latency, limit, sink, run.world.epsilon, quiet)
            return
        with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                      console=err, transient=True, disable=quiet or not err.is_terminal) as bar:
            task = bar.add_task("stage 1", total=len(turns))
            for k, (turn, stop) in enumerate(zip(turns, stops, strict=True), start=1):
                bar.update(task, description=f"stage {k}/{len(turns)}: spin")
                spun = roomba.spin(turn, rate, v)
                bar.update(task, description=f"stage {k}/{len(turns)}: drive")
                drove = roomba.drive_until_bump(v, limit, stop)
                if sink is not None:
                    sink.write(json.dumps({"stage": k, "turn": turn, "spin_s": round(spun, 4),
                                           "drive_s": round(drove.seconds, 4),
                                           "bumps": drove.bumps,
                                           **({} if stop is None else {"stop_s": stop})})
                               + "\n")
                    sink.flush()
                bar.advance(task)
        if not quiet:
            err.print(f"done: {len(turns)} stages")
