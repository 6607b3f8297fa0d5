"""``emulate``: a virtual Roomba on a pseudo-terminal, to rehearse ``execute``."""

from __future__ import annotations

import json
import math
import signal
import sys
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from blindloc.cli.app import (
    MinHoleOpt,
    QuietOpt,
    RegionOpt,
    SimplifyOpt,
    UnknownFreeOpt,
    app,
    map_options,
    open_world,
    parse_floats,
)
from blindloc.cli.link import Stop, on_sigterm
from blindloc.cli.output import emit, err
from blindloc.cli.profile import EmulatedRobotOpt, RobotModelOpt, robot_profile
from blindloc.errors import InputError
from blindloc.robot import oi
from blindloc.robot.driver import SystemClock
from blindloc.robot.profile import nominal


@app.command(epilog="Example: blindloc emulate maps/lab.yaml --sigma 0.01 --poses poses.jsonl "
                    "& blindloc execute plan.json --port <the printed path> --yes")
def emulate(
    map_file: Annotated[str, typer.Argument(metavar="MAP", show_default=False,
                                            help="The map the virtual robot lives in.")],
    robot: EmulatedRobotOpt = None,
    sigma: Annotated[float | None, typer.Option(
        "--sigma", metavar="RAD", show_default="the profile's; 0.01",
        help="Heading error added at the start of every straight drive, std. dev. in "
             "radians (it accumulates).")] = None,
    rate_error: Annotated[float, typer.Option(
        metavar="F", help="Spin rate bias: the robot turns (1 + F) times the nominal "
                          "rate.")] = 0.0,
    seed: Annotated[int, typer.Option(metavar="S", help="Seed of the heading errors and "
                                                        "of the start point.")] = 1,
    speed_sigma: Annotated[float | None, typer.Option(
        "--speed-sigma", metavar="F", show_default="the profile's; 0",
        help="Each straight drive's pace is off by N(0, F^2): 0.03 makes a 5 s drive last "
             "5 s +- 0.15 s (the drive-time model).")] = None,
    latency: Annotated[float | None, typer.Option(
        "--latency", metavar="S", show_default="the profile's; 0",
        help="Mean start-and-stop latency of a drive, seconds.")] = None,
    latency_sigma: Annotated[float | None, typer.Option(
        "--latency-sigma", metavar="S", show_default="the profile's; 0",
        help="Std. dev. of that latency, seconds.")] = None,
    start: Annotated[str | None, typer.Option(
        metavar="X,Y[,HEADING]",
        help="Where the robot's centre starts, metres: against a wall or anywhere in the "
             "free space (default: a random point on the walls); with a third number, its "
             "true initial heading in radians (as --heading), e.g. the plan's initial "
             "heading plus the placement error to rehearse.")] = None,
    heading: Annotated[float, typer.Option(
        metavar="RAD", help="The robot's true initial heading, radians.")] = 0.0,
    model: RobotModelOpt = None,
    poses: Annotated[Path | None, typer.Option(
        metavar="FILE", help="Append the true pose as a JSON line at every drive command "
                             "and at exit (the side channel a test reads).")] = None,
    drop_after: Annotated[float | None, typer.Option(
        metavar="S", help="Lift a wheel this many seconds after start (a fault to rehearse "
                          "the abort).")] = None,
    cliff_after: Annotated[float | None, typer.Option(
        metavar="S", help="Show a cliff this many seconds after start.")] = None,
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Run a virtual Roomba on a pseudo-terminal; print the port path, serve until Ctrl-C."""
    from blindloc.robot.emulator import Emulator, Pose, PtyServer

    # Without a profile the virtual robot is ideal in time: tests and rehearsals of the
    # heading error alone need drives that take exactly as long as their length says.
    ideal = nominal().override(speed_sigma=0.0, latency=0.0, latency_sigma=0.0)
    profile = robot_profile(robot, None if robot is not None else ideal, model=model,
                            sigma=sigma, speed_sigma=speed_sigma, latency=latency,
                            latency_sigma=latency_sigma)
    robot_model = oi.MODELS[profile.model]
    sigma, speed_sigma = profile.sigma, profile.speed_sigma
    latency, latency_sigma = profile.latency, profile.latency_sigma
    baud = profile.baud or robot_model.baud
    if not (math.isfinite(sigma) and sigma >= 0):
        raise InputError(f"--sigma must be a number of radians >= 0, got {sigma:g}")
    if seed < 0:
        raise InputError(f"--seed must be >= 0, got {seed}")
    if not (math.isfinite(heading) and math.isfinite(rate_error) and rate_error > -1):
        raise InputError("--heading must be finite and --rate-error a number > -1")
    if not all(math.isfinite(v) and 0 <= v <= 10 for v in (speed_sigma, latency,
                                                           latency_sigma)) or speed_sigma > 0.5:
        raise InputError("--speed-sigma must lie in 0..0.5, --latency and --latency-sigma "
                         "in 0..10 seconds")
    if poses is not None and not poses.resolve().parent.is_dir():
        raise InputError(f"--poses {poses}: no such directory")
    w = open_world(map_file, 0.05, profile.radius,
                   options=map_options(region, unknown_free, simplify, min_hole_area),
                   quiet=quiet)
    if start is None:
        from blindloc.sim.simulate import Simulator

        q, _ = Simulator(w.physics).uniform_starts(1, np.random.default_rng(seed))
        x0, y0 = float(q[0, 0]), float(q[0, 1])
    else:
        values = parse_floats(start, "--start")
        if len(values) not in (2, 3):
            raise InputError(f"--start: expected X,Y or X,Y,HEADING, got {start!r}")
        x0, y0 = values[0], values[1]
        if len(values) == 3:
            heading = values[2]
    emu = Emulator(w.physics, Pose(x0, y0, heading), robot_model, sigma=sigma,
                   rate_error=rate_error, seed=seed, snap=w.snap, speed_sigma=speed_sigma,
                   latency=latency, latency_sigma=latency_sigma)
    clock = SystemClock()
    server = PtyServer(emu, clock.now, baud).start()
    emit(server.path)
    sys.stdout.flush()
    if not quiet:
        err.print(f"virtual {robot_model.name} on {server.path} at {baud} baud, "
                  f"centre ({emu.pose.x:.3f}, {emu.pose.y:.3f}); Ctrl-C to stop")
    written = 0
    previous = signal.signal(signal.SIGTERM, on_sigterm)
    began = clock.now()
    try:
        while True:
            clock.sleep(0.1)
            elapsed = clock.now() - began
            with server.lock:
                if drop_after is not None and elapsed >= drop_after and not emu.drops:
                    emu.inject(drop=True)
                if cliff_after is not None and elapsed >= cliff_after and not emu.cliff:
                    emu.inject(cliff=True)
            written = _dump(poses, emu, written)
    except (KeyboardInterrupt, Stop):
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        server.close()
        with server.lock:
            emu.advance(clock.now())
            emu.log.append({"t": emu.since, "x": emu.pose.x, "y": emu.pose.y,
                            "theta": emu.pose.theta})
        _dump(poses, emu, written)


def _dump(path: Path | None, emu: Any, written: int) -> int:
    if path is None or len(emu.log) == written:
        return written
    try:
        with path.open("a") as f:
            for row in emu.log[written:]:
                f.write(json.dumps(row) + "\n")
    except OSError as exc:
        raise InputError(f"--poses {path}: cannot write: {exc.strerror or exc}") from None
    return int(len(emu.log))
