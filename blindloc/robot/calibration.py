"""The spin calibration: the measured rate and heading error, and its file's contents.

Examples
--------
>>> doc = calibration("create2", 0.2, 1.6, 4, [1410.0, 1430.0])
>>> doc["rate_factor"], doc["sigma_source"]
(0.976563, '2 repeated spins')
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from blindloc.documents import load_yaml
from blindloc.errors import InputError

CALIBRATION = "blindloc.calibration/1"


def calibration(model: str, speed: float, nominal: float, turns: int,
                measured_deg: list[float]) -> dict[str, Any]:
    """Return the calibration document for spins of ``turns`` full turns.

    Parameters
    ----------
    model : str
        The robot generation's name.
    speed : float
        Wheel speed of the spins, metres per second.
    nominal : float
        The nominal spin rate at that speed, radians per second.
    turns : int
        Full turns each spin was timed for at the nominal rate.
    measured_deg : list of float
        How far the robot really turned in each spin, degrees.

    Returns
    -------
    dict
        ``angular_rate`` (rad/s), ``rate_factor`` (measured / nominal) and ``sigma``, the
        per-stage heading error: the spread of repeated spins scaled to a quarter turn, or
        0.01 rad from a single spin.
    """
    seconds = turns * 2 * math.pi / nominal
    rate = math.radians(float(np.mean(measured_deg))) / seconds
    doc: dict[str, Any] = {
        "format": CALIBRATION, "model": model, "speed": speed,
        "angular_rate": round(rate, 6), "nominal_rate": round(nominal, 6),
        "rate_factor": round(rate / nominal, 6), "turns": turns, "seconds": round(seconds, 4),
        "measured_deg": measured_deg,
    }
    if len(measured_deg) > 1:
        # The spread of one full-length spin, scaled to a quarter turn: a typical stage.
        per_radian = math.radians(float(np.std(measured_deg, ddof=1))) / (turns * 2 * math.pi)
        doc["sigma"] = round(max(per_radian * math.pi / 2, 1e-4), 6)
        doc["sigma_source"] = f"{len(measured_deg)} repeated spins"
    else:
        doc["sigma"] = 0.01
        doc["sigma_source"] = "default (repeat the spin and give several --measured values)"
    return doc


def parse_calibration(text: str, source: str) -> dict[str, Any]:
    """Parse a calibration file written by ``blindloc calibrate``.

    Raises
    ------
    InputError
        Not YAML, not a blindloc calibration, or a rate or speed that is not a number > 0.
    """
    doc = load_yaml(text, source)
    if not isinstance(doc, dict) or doc.get("format") != CALIBRATION:
        raise InputError(f"{source}: not a blindloc calibration (format: {CALIBRATION})")
    for key in ("angular_rate", "speed"):
        value = doc.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not (value > 0 and math.isfinite(value)):
            raise InputError(f"{source}: {key} must be a finite number > 0, got {value!r}")
    return doc


DRIVE_CALIBRATION = "blindloc.drive-calibration/1"


def drive_calibration(model: str, speed: float, distance: float,
                      durations: list[float]) -> dict[str, Any]:
    """Return the drive-time calibration from repeated drives of a known length.

    Parameters
    ----------
    model : str
        The robot generation's name.
    speed : float
        The commanded drive speed, metres per second.
    distance : float
        How far the robot's centre travelled in each drive (wall to wall less the robot's
        diameter), metres.
    durations : list of float
        Each drive's measured duration, seconds (at least 2).

    Returns
    -------
    dict
        ``drive_speed`` (the distance over the mean duration, m/s: latency included),
        ``speed_sigma`` (the durations' std. dev. over their mean: the speed error, with
        the latency's spread in it) and the measurements.
    """
    if len(durations) < 2:
        raise InputError("a drive calibration needs at least 2 timed drives")
    if not (math.isfinite(distance) and distance > 0):
        raise InputError(f"--distance must be > 0 metres, got {distance:g}")
    mean = float(np.mean(durations))
    if not mean > 0:
        raise InputError("the drives' durations must be > 0 seconds")
    return {"format": DRIVE_CALIBRATION, "model": model, "speed": speed, "distance": distance,
            "drive_speed": round(distance / mean, 6),
            "speed_sigma": round(float(np.std(durations, ddof=1)) / mean, 6),
            "durations": [round(float(t), 4) for t in durations]}
