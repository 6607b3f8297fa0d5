"""``localize MAP``: the closed loop on a real (or emulated) robot from the map alone."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import typer

from blindloc.cli.app import (
    EpsilonOpt,
    ExitCode,
    InitialSigmaOpt,
    MinHoleOpt,
    QuietOpt,
    RadiusOpt,
    RegionOpt,
    SimplifyOpt,
    UnknownFreeOpt,
    app,
    check_initial_sigma,
    map_options,
    open_world,
    parse_point,
    parse_start,
)
from blindloc.cli.link import baud_of, connected, wheel_speed
from blindloc.cli.loop import drive_on, goal_plan, learnt, run_online
from blindloc.cli.output import err
from blindloc.cli.profile import (
    BaudOpt,
    DriveSpeedOpt,
    LatencyOpt,
    LatencySigmaOpt,
    ResolutionOpt,
    RobotModelOpt,
    RobotOpt,
    SpeedAliasOpt,
    SpeedSigmaOpt,
    drive_speed,
    robot_profile,
)
from blindloc.cli.timing import (
    CalibrationOpt,
    LookaheadOpt,
    LoopDeltaOpt,
    MaxStagesOpt,
    OnLostOpt,
    RestartsOpt,
    SpeedPriorOpt,
    SpinPriorOpt,
    StartHeadingOpt,
    lookahead_score,
    make_clock,
    on_lost_choice,
    rate_prior,
)
from blindloc.errors import InputError
from blindloc.planning.online import Localizer, Policy
from blindloc.planning.pose import pose_message
from blindloc.robot import oi
from blindloc.robot.driver import SystemClock
from blindloc.robot.profile import dump_profile
from blindloc.world.cache import atomic_write
from blindloc.world.firsts import first_heading


@app.command(epilog="Example: blindloc localize maps/lab.yaml --port /dev/ttyUSB0 --log "
                    "run.jsonl --pose-out pose.yaml. Exit codes: 0 localized, 3 not within "
                    "--max-stages (or a --goal whose plan falls short of 1 - delta), 4 "
                    "aborted for safety, 5 link error, 6 lost.")
def localize(
    map_file: Annotated[str, typer.Argument(metavar="MAP", show_default=False,
                                            help="The map the robot is in.")],
    port: Annotated[str, typer.Option(
        "--port", "-p", metavar="PORT", show_default=False,
        help="Serial port: /dev/ttyUSB0, a pty from 'blindloc emulate', or any pyserial "
             "URL.")],
    robot: RobotOpt = None,
    baud: BaudOpt = None,
    model: RobotModelOpt = None,
    speed: DriveSpeedOpt = None,
    speed_alias: SpeedAliasOpt = None,
    speed_sigma: SpeedSigmaOpt = None,
    latency: LatencyOpt = None,
    latency_sigma: LatencySigmaOpt = None,
    clock_resolution: ResolutionOpt = None,
    sigma: Annotated[float | None, typer.Option(
        "--sigma", metavar="RAD", show_default="the profile's; nominal 0.01",
        help="Per-stage heading error std. dev., radians.")] = None,
    start: Annotated[str, typer.Option(
        metavar="boundary|anywhere",
        help="Where the robot was put down: against a wall, or anywhere in the free space "
             "(its first drive is then straight ahead).")] = "boundary",
    initial_heading: StartHeadingOpt = None,
    initial_sigma: InitialSigmaOpt = 0.0,
    delta: LoopDeltaOpt = None,
    max_stages: MaxStagesOpt = 40,
    lookahead: LookaheadOpt = "reach",
    on_lost: OnLostOpt = "stop",
    restarts: RestartsOpt = 3,
    calibration_stages: CalibrationOpt = 6,
    spin_prior: SpinPriorOpt = None,
    speed_prior: SpeedPriorOpt = None,
    log: Annotated[Path | None, typer.Option(
        metavar="FILE", help="Write the run's record here: what it assumed, a JSON line per "
                             "stage, the final belief.")] = None,
    pose_out: Annotated[Path | None, typer.Option(
        metavar="FILE", help="When localized, write the pose as a ROS geometry_msgs/"
                             "PoseWithCovarianceStamped in YAML (frame map), for ros2 topic "
                             "pub --once /initialpose geometry_msgs/msg/"
                             "PoseWithCovarianceStamped \"$(cat FILE)\".")] = None,
    update_profile: Annotated[Path | None, typer.Option(
        metavar="FILE", help="When localized, write the robot profile with the spin rate "
                             "and drive speed the loop estimated (FILE may be --robot's).")
    ] = None,
    goal: Annotated[str | None, typer.Option(
        metavar="X,Y", help="Once localized, drive on to X,Y (metres; any point of the free "
        "space): the goal's plan is made from the belief and what the drives taught the loop "
        "(its heading error, spin rate and speed), as plan --goal makes one, and driven "
        "open-loop; the log gets its stages. Exit 3 when its predicted chance of ending "
        "within epsilon of X,Y is below 1 - delta (it is still driven).")] = None,
    max_drive_s: Annotated[float | None, typer.Option(
        metavar="S", show_default="from the map",
        help="Abort if a drive runs this many seconds without a bump.")] = None,
    yes: Annotated[bool, typer.Option(
        "--yes", "-y", help="Do not ask before moving the robot.")] = False,
    epsilon: EpsilonOpt = 0.05,
    robot_radius: RadiusOpt = None,
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Localize a robot from the map alone, learning its spin rate and speed as it goes.

    No plan and no calibration: each stage's heading is chosen from the belief that the
    drives' measured durations have sharpened, over every spin rate and drive speed the
    robot may have (within +-20% unless its profile measured them), until one cell holds
    1 - delta/10. A drive that nothing explains stops it (exit 6) or starts it again.
    """
    profile = robot_profile(robot, None, model=model, radius=robot_radius, sigma=sigma,
                            drive_speed=drive_speed(speed, speed_alias),
                            speed_sigma=speed_sigma, latency=latency,
                            latency_sigma=latency_sigma, clock_resolution=clock_resolution)
    where = parse_start(start, points=False)
    check_initial_sigma(initial_sigma)
    clock = make_clock(profile)
    policy = Policy(delta=0.01 if delta is None else delta, max_stages=max_stages,
                    score=lookahead_score(lookahead, True),
                    on_lost=on_lost_choice(on_lost, restarts), restarts=restarts,
                    calibration=calibration_stages)
    prior = rate_prior(profile, spin_prior, speed_prior)
    v = wheel_speed(profile.drive_speed)
    nominal = 2 * profile.drive_speed / oi.MODELS[profile.model].wheelbase
    rate = profile.spin_rate_at(profile.drive_speed) or nominal
    w = open_world(map_file, epsilon, profile.radius,
                   options=map_options(region, unknown_free, simplify, min_hole_area),
                   quiet=quiet)
    lo, hi = np.min(w.cspace.rings[0], axis=0), np.max(w.cspace.rings[0], axis=0)
    longest = float(np.hypot(*(hi - lo)))
    limit = max_drive_s if max_drive_s is not None else \
        1.5 * longest / (profile.clock_speed * 0.8) + 2.0
    if not (math.isfinite(limit) and limit > 0):
        raise InputError(f"--max-drive-s must be > 0 seconds, got {limit:g}")
    heading = 0.0 if initial_heading is None else initial_heading
    begin: Literal["boundary", "anywhere"] = "anywhere" if where == "anywhere" else "boundary"
    # Chosen before anything is measured (minutes on a building): from the world's cache.
    first = first_heading(w, profile.sigma, clock, policy, 1, begin, initial_sigma, heading,
                          prior)
    loc = Localizer(w.cells, w.profiles, profile.sigma, clock, policy,
                    np.random.default_rng(1), first, start=begin, initial_sigma=initial_sigma,
                    initial_heading=heading, rates=prior)
    if not quiet:
        err.print(f"{w.map.name}: the closed loop until one cell holds {policy.localized_at:g}, at "
                  f"most {max_stages} stages; speed {profile.drive_speed:g} m/s, spin rate "
                  f"{rate:.3f} rad/s +- {100 * prior.spin:g}%, drive speed +- "
                  f"{100 * prior.speed:g}%; drives abort after {limit:.0f} s.",
                  highlight=False)
    if not yes:
        if not sys.stdin.isatty():
            raise InputError("refusing to move the robot without a confirmation: pass --yes")
        place = "anywhere in the room" if where == "anywhere" else "against a wall"
        if not typer.confirm(f"Place the robot {place}, facing {heading:.3f} rad. Start?",
                             err=True):
            raise typer.Exit(ExitCode.OK)
    sink = None
    for path in (log, pose_out, update_profile):
        if path is not None and not path.resolve().parent.is_dir():
            raise InputError(f"{path}: no such directory")
    if log is not None:
        try:
            sink = log.open("w", encoding="utf-8")
        except OSError as exc:
            raise InputError(f"--log {log}: cannot write: {exc.strerror or exc}") from None
    assumed = {"map": w.map.name, "sha256": w.map.sha256, "robot": profile.to_dict(),
               "delta": policy.delta, "max_stages": max_stages, "start": start,
               "initial_heading": heading, "initial_heading_sigma": initial_sigma,
               "spin_prior": prior.spin, "speed_prior": prior.speed, "on_lost": on_lost}
    aim = None if goal is None else w.check_goal(parse_point(goal, "--goal"))
    made = None
    with connected(port, baud_of(baud, profile), oi.MODELS[profile.model], SystemClock(),
                   sink=sink) as roomba:
        run_online(roomba, w, loc, rate, v, limit, sink, assumed, quiet)
        if aim is not None:
            made, o = goal_plan(w, loc, aim, profile, policy.delta)
            drive_on(roomba, made, o, rate, v, profile.clock_speed, profile.latency, limit,
                     sink, w.epsilon, quiet)
    mean, var = loc.rates.heading_error(loc.turned)
    if pose_out is not None:
        text = pose_message(loc.marginal, w.cells, loc.facing, mean, var)
        atomic_write(pose_out, text.encode())
        if not quiet:
            err.print(f"wrote {pose_out}: ros2 topic pub --once /initialpose "
                      f"geometry_msgs/msg/PoseWithCovarianceStamped \"$(cat {pose_out})\"",
                      highlight=False)
    if update_profile is not None:
        atomic_write(update_profile, dump_profile(learnt(profile, loc, rate)).encode())
        if not quiet:
            err.print(f"wrote the robot profile {update_profile} with the rates it learnt")
    if made is not None and made.probability < 1 - policy.delta:
        raise typer.Exit(ExitCode.NOT_REACHED)

