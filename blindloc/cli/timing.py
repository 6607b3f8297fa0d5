"""The clock's options, shared by the commands that time drives, and reading durations."""

from __future__ import annotations

import json
import math
import sys
from typing import Annotated, Literal

import typer

from blindloc.belief.clock import DriveClock
from blindloc.cli.app import parse_floats
from blindloc.errors import InputError

DriveSpeedOpt = Annotated[float, typer.Option(
    "--drive-speed", metavar="M/S",
    help="The robot's drive speed, metres per second: the commanded one, or what "
         "calibrate --distance measured.")]
SpeedSigmaOpt = Annotated[float, typer.Option(
    "--speed-sigma", metavar="F",
    help="Std. dev. of a drive's speed error, a fraction of its duration (0.03: a 5 s "
         "drive takes 5 s +- 0.15 s); blindloc calibrate --distance measures it.")]
LatencyOpt = Annotated[float, typer.Option(
    "--latency", metavar="S", help="Mean start-and-stop latency of a drive, seconds.")]
LatencySigmaOpt = Annotated[float, typer.Option(
    "--latency-sigma", metavar="S", help="Std. dev. of that latency, seconds.")]
ResolutionOpt = Annotated[float, typer.Option(
    "--clock-resolution", metavar="S",
    help="The driver's sensor polling period, seconds: a bump is seen up to this late.")]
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


def make_clock(speed: float, speed_sigma: float, latency: float, latency_sigma: float,
               resolution: float) -> DriveClock:
    """Build the drive-time model from the options, naming the option that is wrong."""
    if not (math.isfinite(speed) and 0.02 <= speed <= 0.5):
        raise InputError(f"--drive-speed must lie in 0.02 .. 0.5 m/s, got {speed:g}")
    if not (math.isfinite(speed_sigma) and 0 <= speed_sigma <= 0.5):
        raise InputError(f"--speed-sigma must be a fraction in 0..0.5, got {speed_sigma:g}")
    for name, value in (("--latency", latency), ("--latency-sigma", latency_sigma),
                        ("--clock-resolution", resolution)):
        if not (math.isfinite(value) and 0 <= value <= 10):
            raise InputError(f"{name} must be a number of seconds in 0..10, got {value:g}")
    return DriveClock(speed, speed_sigma, latency, latency_sigma, resolution)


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
            value = item.get("drive_s") if isinstance(item, dict) else item
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"<stdin>:{n}: expected a number of seconds or an object "
                                 "with \"drive_s\"")
            values.append(float(value))
    for k, v in enumerate(values, start=1):
        if not (math.isfinite(v) and v >= 0):
            raise InputError(f"--durations: stage {k}'s duration must be >= 0 seconds, "
                             f"got {v:g}")
    return values
