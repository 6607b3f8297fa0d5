"""The drive clock of a robot profile, the closed loop's lookahead, and reading durations."""

from __future__ import annotations

import json
import math
import sys
from typing import Annotated, Literal

import typer

from blindloc.belief.clock import DriveClock
from blindloc.cli.app import parse_floats
from blindloc.errors import InputError
from blindloc.planning.rates import RatePrior
from blindloc.robot.profile import RobotProfile

LookaheadOpt = Annotated[str, typer.Option(
    "--lookahead", metavar="reach|peak|entropy",
    help="With --online, what each stage's one-step lookahead maximizes over the durations "
         "its drive could measure: reach, the chance that the peak reaches 1 - delta plus "
         "the expected peak; peak, the expected peak; entropy, the least expected entropy.")]


def lookahead_score(text: str, online: bool) -> Literal["reach", "peak", "entropy"]:
    """Check --lookahead: one of the policy's scores, and only with --online."""
    if text not in ("reach", "peak", "entropy"):
        raise InputError(f"--lookahead must be reach, peak or entropy, got {text!r}")
    if text != "reach" and not online:
        raise InputError("--lookahead chooses the closed loop's headings: it needs --online")
    return text  # type: ignore[return-value]


def make_clock(robot: RobotProfile) -> DriveClock:
    """Build the drive-time model of a robot, naming the option that is wrong."""
    speed = robot.clock_speed
    if not (math.isfinite(speed) and 0.02 <= speed <= 0.5):
        raise InputError(f"--drive-speed must lie in 0.02 .. 0.5 m/s, got {speed:g}")
    if not (math.isfinite(robot.speed_sigma) and 0 <= robot.speed_sigma <= 0.5):
        raise InputError(f"--speed-sigma must be a fraction in 0..0.5, got "
                         f"{robot.speed_sigma:g}")
    for name, value in (("--latency", robot.latency), ("--latency-sigma", robot.latency_sigma),
                        ("--clock-resolution", robot.clock_resolution)):
        if not (math.isfinite(value) and 0 <= value <= 10):
            raise InputError(f"{name} must be a number of seconds in 0..10, got {value:g}")
    return DriveClock(speed, robot.speed_sigma, robot.latency, robot.latency_sigma,
                      robot.clock_resolution)


def read_durations(text: str) -> list[float]:
    """Parse --durations: seconds, comma-separated; ``-``: JSON lines on stdin.

    Each JSON line is a number or an object with ``drive_s`` (the lines ``execute --log``
    writes); blank lines are skipped.
    """
    if text != "-":
        values = parse_floats(text, "--durations")
    else:
        values = []
        for n, line in enumerate(sys.stdin.read().splitlines(), start=1):
            if not line.strip():
                continue
            try:
                item = json.loads(line)
            except json.JSONDecodeError as exc:
                raise InputError(f"<stdin>:{n}: not JSON: {exc.msg}") from None
            except RecursionError:
                raise InputError(f"<stdin>:{n}: not a log line: nested too deeply") from None
            if isinstance(item, dict) and "record" in item:
                continue  # what a closed loop assumed, or its final belief: no drive
            value = item.get("drive_s") if isinstance(item, dict) else item
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not 0 <= value <= 1e6:
                raise InputError(f"<stdin>:{n}: expected a number of seconds in 0..1e6 or an "
                                 "object with \"drive_s\" one")
            values.append(float(value))
    for k, v in enumerate(values, start=1):
        if not (math.isfinite(v) and v >= 0):
            raise InputError(f"--durations: stage {k}'s duration must be >= 0 seconds, "
                             f"got {v:g}")
    return values


OnLostOpt = Annotated[str, typer.Option(
    "--on-lost", metavar="stop|restart",
    help="With the closed loop, what a robot does when its drives' durations say it is lost "
         "(a run of them that no hypothesis explains: the robot was moved, a chair was, the "
         "map or the robot's numbers are wrong): stop (exit 6, saying at which stage and why), or "
         "restart (drop the belief to one along every wall and localize again, at most "
         "--restarts times).")]
RestartsOpt = Annotated[int, typer.Option(
    "--restarts", metavar="N", help="With --on-lost restart: the most restarts.")]
CalibrationOpt = Annotated[int, typer.Option(
    "--calibration-stages", metavar="N",
    help="With a spin rate not known (its prior wider than 0.3%): once localized, the "
         "closed loop spends at most N more stages learning it, each turn adding full "
         "turns, and localizes again; it then knows the rate to about 0.3% (std. dev.), as "
         "a calibrate would. 0: localize only (the rate is then known to a few percent).")]
MaxStagesOpt = Annotated[int, typer.Option(
    "--max-stages", metavar="K", help="The closed loop stops after K stages, localized or "
                                      "not.")]
LoopDeltaOpt = Annotated[float | None, typer.Option(
    "--delta", metavar="P", show_default="the plan's; 0.01 without a plan",
    help="The chance of being wrong the closed loop accepts: it says localized once one "
         "cell holds at least 1 - P/10 of the mass (a tenth: its belief, unlike a plan, is "
         "not checked by the physics).")]
LoopJobsOpt = Annotated[int, typer.Option(
    "--jobs", "-j", metavar="J", show_default="0",
    help="Worker processes (0: one per core) for the simulated robots: with --online each "
         "robot, else blocks of 20,000 robots and the points of --sweep. Every robot or "
         "block has random streams of its own, so the numbers do not depend on J; with "
         "--online --goal the robots run in one process.")]
SchedulerOpt = Annotated[str | None, typer.Option(
    "--scheduler", metavar="ADDRESS",
    help="With --online: run the simulated robots on the Dask cluster whose scheduler is at "
         "ADDRESS (tcp://host:8786) instead of --jobs processes here; the numbers are the "
         "same. Needs pip install 'blindloc[cluster]' (docs/cli.md, Robots on a cluster).")]
StartHeadingOpt = Annotated[float | None, typer.Option(
    "--initial-heading", metavar="RAD", show_default="the plan's; 0 without a plan",
    help="The heading the robot faces at the start, radians.")]


def on_lost_choice(text: str, restarts: int) -> Literal["stop", "restart"]:
    """Check --on-lost and --restarts."""
    if text not in ("stop", "restart"):
        raise InputError(f"--on-lost must be stop or restart, got {text!r}")
    if not 0 <= restarts <= 100:
        raise InputError(f"--restarts must lie in 0..100, got {restarts}")
    return text  # type: ignore[return-value]


def parse_range(text: str, name: str) -> tuple[float, float]:
    """Parse a fraction B, or a range LO,HI drawn from uniformly (``-0.1,0.1``)."""
    values = parse_floats(text, name)
    if len(values) not in (1, 2):
        raise InputError(f"{name} takes a fraction B or a range LO,HI, got {text!r}")
    lo, hi = min(values), max(values)
    if not -0.5 <= lo <= hi <= 0.5:
        raise InputError(f"{name} must lie in -0.5..0.5, got {text!r}")
    return lo, hi


SpinPriorOpt = Annotated[float | None, typer.Option(
    "--spin-prior", metavar="F",
    show_default="the profile's bias sigma when it measured the spin rate, else 0.1",
    help="What the closed loop knows of the spin rate before it starts: the std. dev. of "
         "its bias, a fraction (0.1: within +-20% of the profile's, or the nominal, rate); "
         "it learns the rate as it localizes. 0: trust the profile's rate.")]
SpeedPriorOpt = Annotated[float | None, typer.Option(
    "--speed-prior", metavar="F",
    show_default="0.02 when the profile measured the drive speed, else 0.1",
    help="The same for the drive speed: the std. dev. of its bias, a fraction. 0: trust "
         "the profile's speed.")]


def rate_prior(profile: RobotProfile, spin: float | None, speed: float | None) -> RatePrior:
    """Return the closed loop's prior on the spin-rate and speed biases.

    From the options, else the profile: a rate it measured is known to its residual, one
    it did not to +-20%.
    """
    if spin is None:
        spin = max(profile.bias_sigma, 0.005) if profile.spin_rate is not None else 0.1
    if speed is None:
        speed = 0.02 if profile.speed_factor != 1.0 else 0.1
    for name, value in (("--spin-prior", spin), ("--speed-prior", speed)):
        if not (math.isfinite(value) and 0 <= value <= 0.3):
            raise InputError(f"{name} must be a fraction in 0..0.3, got {value:g}")
    return RatePrior(spin=spin, speed=speed)
