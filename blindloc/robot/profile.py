r"""The robot profile: every number that describes one robot, in one file (``blindloc.robot/1``).

Commands read it with ``--robot FILE`` and an option given on the command line overrides the
profile's value; ``blindloc calibrate`` writes and updates it. The two calibration files of
earlier releases (``blindloc.calibration/1``, ``blindloc.drive-calibration/1``) still load,
as a nominal profile of their model with what they measured. ``docs/robot-profile.md`` is the
format's reference.

Examples
--------
>>> p = parse_profile("format: blindloc.robot/1\nmodel: create2\nsigma: 0.02\n", "r.yaml")
>>> p.sigma, p.drive_speed, p.spin_rate_at(p.drive_speed) is None
(0.02, 0.2, True)
>>> p.override(drive_speed=0.3).drive_speed
0.3
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import yaml

from blindloc.documents import Field, check, compose_yaml, load_yaml
from blindloc.errors import InputError
from blindloc.robot import oi

FORMAT = "blindloc.robot/1"
SPIN_CALIBRATION = "blindloc.calibration/1"
DRIVE_CALIBRATION = "blindloc.drive-calibration/1"


@dataclass(frozen=True)
class RobotProfile:
    """What describes one robot. Lengths in metres, angles in radians, times in seconds.

    Attributes
    ----------
    model : str
        The robot generation (one of :data:`blindloc.robot.oi.MODELS`): wheelbase, default baud.
    baud : int or None
        The serial link's baud rate; None: the model's default.
    radius : float or None
        The robot's radius; None: the map's own.
    sigma : float
        Std. dev. of the heading error one stage adds (it accumulates: sigma sqrt(k)).
    spin_rate : float or None
        The measured spin rate at ``drive_speed``, rad/s; None: the model's nominal one,
        ``2 drive_speed / wheelbase``.
    spin_rate_sigma : float
        The spread of the measured spin rates, rad/s (0: not measured).
    bias_sigma : float
        The spin rate's calibration residual, a fraction: each turn is 1 + B times the
        commanded one, B ~ N(0, bias_sigma^2).
    drive_speed : float
        The commanded speed of drives and spins, m/s.
    speed_factor : float
        The measured speed of a drive over the commanded one (1: not measured); the clock
        expects a drive to cover ``drive_speed * speed_factor`` metres a second.
    speed_sigma : float
        Std. dev. of a drive's speed error, a fraction of its duration.
    latency, latency_sigma : float
        Mean start-and-stop latency of a drive, and its std. dev.
    clock_resolution : float
        The driver's sensor polling period: a bump is seen up to this late.
    name : str
        Free text saying which robot this is.
    """

    model: str = "create2"
    baud: int | None = None
    radius: float | None = None
    sigma: float = 0.01
    spin_rate: float | None = None
    spin_rate_sigma: float = 0.0
    bias_sigma: float = 0.0
    drive_speed: float = 0.2
    speed_factor: float = 1.0
    speed_sigma: float = 0.03
    latency: float = 0.1
    latency_sigma: float = 0.05
    clock_resolution: float = 0.015
    name: str = ""

    @property
    def clock_speed(self) -> float:
        """The speed the drive clock converts durations with, m/s."""
        return self.drive_speed * self.speed_factor

    def spin_rate_at(self, speed: float) -> float | None:
        """Return the measured spin rate at wheel speed ``speed`` (it scales with it), or None."""
        return None if self.spin_rate is None else self.spin_rate * speed / self.drive_speed

    def override(self, **given: Any) -> RobotProfile:
        """Return the profile with the values given (None: keep the profile's).

        A new ``drive_speed`` keeps the measured spin rate true: it is rescaled to the new
        speed, as a spin's rate scales with the wheels' speed.
        """
        values = {k: v for k, v in given.items() if v is not None}
        unknown = set(values) - {f.name for f in fields(self)}
        if unknown:
            raise TypeError(f"not profile fields: {sorted(unknown)}")
        if "drive_speed" in values and "spin_rate" not in values:
            values["spin_rate"] = self.spin_rate_at(float(values["drive_speed"]))
        return replace(self, **values)

    def to_dict(self) -> dict[str, Any]:
        """Return the profile as the file holds it: the format first, then every field."""
        return {"format": FORMAT, **asdict(self)}


#: The value range of each number, for the messages that reject one.
_RANGES: dict[str, tuple[float, float, str]] = {
    "radius": (0.0, 1.0, "metres"),
    "sigma": (0.0, 10.0, "radians"),
    "spin_rate": (1e-6, 20.0, "radians per second"),
    "spin_rate_sigma": (0.0, 20.0, "radians per second"),
    "bias_sigma": (0.0, 0.5, "a fraction"),
    "drive_speed": (0.02, 0.5, "metres per second"),
    "speed_factor": (0.5, 2.0, "a ratio"),
    "speed_sigma": (0.0, 0.5, "a fraction"),
    "latency": (0.0, 10.0, "seconds"),
    "latency_sigma": (0.0, 10.0, "seconds"),
    "clock_resolution": (0.0, 10.0, "seconds"),
}
_OPTIONAL = ("baud", "radius", "spin_rate")
#: Provenance that calibrate keeps beside the numbers; read back, never used.
_RECORDS = ("calibrated",)


def nominal(model: str = "create2") -> RobotProfile:
    """Return the nominal profile of a robot generation: its default baud, no calibration."""
    if model not in oi.MODELS:
        raise InputError(f"model must be one of {', '.join(oi.MODELS)}, got {model!r}")
    return RobotProfile(model=model, name=f"{model} (nominal)")


def parse_profile(text: str, source: str) -> RobotProfile:
    """Parse a robot profile, or a calibration file of an earlier release.

    Parameters
    ----------
    text : str
        The file's contents (YAML; JSON is YAML too).
    source : str
        The file's name, for messages.

    Returns
    -------
    RobotProfile

    Raises
    ------
    InputError
        Not YAML, an unknown format or key, or a value of the wrong type or range, naming
        the file and line.
    """
    root = compose_yaml(text, source)
    if not isinstance(root, yaml.MappingNode):
        raise InputError(f"{source}: not a robot profile (a mapping with format: {FORMAT})")
    lines: dict[str, int] = {}
    for key, _ in root.value:
        if not isinstance(key, yaml.ScalarNode) or key.tag != "tag:yaml.org,2002:str":
            raise InputError(f"{source}:{key.start_mark.line + 1}: keys must be plain strings")
        if key.value in lines:
            raise InputError(f"{source}:{key.start_mark.line + 1}: duplicate key "
                             f"'{key.value}'")
        lines[key.value] = key.start_mark.line + 1
    doc = load_yaml(text, source)
    kind = doc.get("format")
    if kind == FORMAT:
        return _read(doc, lines, source)
    if kind in (SPIN_CALIBRATION, DRIVE_CALIBRATION):
        model = doc.get("model", "create2")
        base = nominal(model if _known(model) else "create2")
        return calibrated(base, _legacy(doc, lines, source))
    raise InputError(f"{source}:{lines.get('format', 1)}: not a robot profile (format: "
                     f"{FORMAT}, or a calibration file from blindloc calibrate), got "
                     f"format {kind!r}")


def _known(model: Any) -> bool:
    """Whether ``model`` names a robot generation (any value a file may hold)."""
    return isinstance(model, str) and model in oi.MODELS


def profile_from_dict(doc: dict[str, Any], source: str) -> RobotProfile:
    """Read a profile held in another document (the ``robot`` of a plan)."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(f"{source}: \"robot\" must be a robot profile (format: {FORMAT})")
    return _read(doc, {}, source)


def _read(doc: dict[str, Any], lines: dict[str, int], source: str) -> RobotProfile:
    def where(key: str) -> str:
        return f"{source}:{lines[key]}: {key}" if key in lines else f"{source}: {key}"

    known = {f.name for f in fields(RobotProfile)}
    for key in doc:
        if key not in known and key != "format" and key not in _RECORDS:
            raise InputError(f"{where(key)}: unknown key (a profile holds "
                             f"{', '.join(sorted(known))})")
    values: dict[str, Any] = {}
    model = doc.get("model", "create2")
    if not _known(model):
        raise InputError(f"{where('model')} must be one of {', '.join(oi.MODELS)}, "
                         f"got {model!r}")
    values["model"] = model
    name = doc.get("name", "")
    if not isinstance(name, str):
        raise InputError(f"{where('name')} must be a string")
    values["name"] = name
    baud = doc.get("baud")
    if baud is not None and (not isinstance(baud, int) or isinstance(baud, bool)
                             or baud not in oi.BAUD_CODES):
        raise InputError(f"{where('baud')} must be one of "
                         f"{', '.join(map(str, sorted(oi.BAUD_CODES)))}, got {baud!r}")
    values["baud"] = baud
    for key, (lo, hi, unit) in _RANGES.items():
        if key not in doc or (doc[key] is None and key in _OPTIONAL):
            continue
        value = doc[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not lo <= value <= hi:
            raise InputError(f"{where(key)} must be a number in {lo:g}..{hi:g} ({unit}), "
                             f"got {value!r}"[:200])
        values[key] = float(value)
    return RobotProfile(**values)


#: What :func:`calibrated` reads of a spin calibration and of a drive calibration.
_SPIN_FIELDS = [Field("model", "string", optional=True, nullable=True),
                Field("measured_deg", "list", optional=True, nullable=True),
                # calibrate writes 1..20 turns' worth of degrees and their seconds.
                Field("measured_deg[]", "number", 0, 1e5),
                Field("seconds", "number", 0.01, 1e6, optional=True),
                Field("sigma", "number", 0, 10, optional=True)]
_DRIVE_FIELDS = [Field("model", "string", optional=True, nullable=True)]


def _legacy(doc: dict[str, Any], lines: dict[str, int], source: str) -> dict[str, Any]:
    """Check the numbers an old calibration file must hold (the rate, the speeds)."""
    spin = doc["format"] == SPIN_CALIBRATION
    need = ("angular_rate", "speed") if spin else ("drive_speed", "speed", "speed_sigma")
    for key in need:
        value = doc.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not (0 <= value <= _LEGACY_MOST[key]) or (value == 0 and key != "speed_sigma"):
            where = f"{source}:{lines[key]}" if key in lines else source
            raise InputError(f"{where}: {key} must be a finite number > 0, at most "
                             f"{_LEGACY_MOST[key]:g}, got {value!r}"[:200])
    check(doc, _SPIN_FIELDS if spin else _DRIVE_FIELDS, source)
    if spin and len(doc.get("measured_deg") or []) > 1:
        for key in ("seconds", "sigma"):
            if doc.get(key) is None:
                raise InputError(f"{source}: {key} is missing (it goes with measured_deg)")
    return doc


#: The largest value of an old calibration's numbers: far beyond any Roomba's.
_LEGACY_MOST = {"angular_rate": 100.0, "speed": 5.0, "drive_speed": 5.0, "speed_sigma": 0.5}


def calibrated(profile: RobotProfile, doc: dict[str, Any]) -> RobotProfile:
    """Return the profile updated by a calibration (what ``blindloc calibrate`` measured).

    A spin calibration (``blindloc.calibration/1``) sets the spin rate, its spread and
    residual, and from repeated spins the heading error; a drive calibration
    (``blindloc.drive-calibration/1``) sets the speed factor and error. The speed a
    calibration ran at becomes the profile's drive speed.
    """
    speed = float(doc["speed"])
    if doc["format"] == SPIN_CALIBRATION:
        rate = float(doc["angular_rate"])
        values: dict[str, Any] = {"drive_speed": speed, "spin_rate": rate}
        measured = [float(d) for d in doc.get("measured_deg") or []]
        if len(measured) > 1:
            # Each spin's rate, and how well their mean pins the rate down: the residual.
            seconds = float(doc["seconds"])
            rates = [math.radians(d) / seconds for d in measured]
            mean = sum(rates) / len(rates)
            spread = math.sqrt(sum((r - mean) ** 2 for r in rates) / (len(rates) - 1))
            values["spin_rate_sigma"] = round(spread, 6)
            values["bias_sigma"] = round(spread / rate / math.sqrt(len(rates)), 6)
            values["sigma"] = float(doc["sigma"])
    else:
        # Timing one distance cannot tell the latency from the pace: both are in the
        # measured speed and its spread, so the profile keeps no latency of its own.
        values = {"speed_factor": round(float(doc["drive_speed"]) / speed, 6),
                  "speed_sigma": float(doc["speed_sigma"]), "latency": 0.0,
                  "latency_sigma": 0.0}
        if profile.spin_rate is not None:
            values["spin_rate"] = profile.spin_rate_at(speed)
        values["drive_speed"] = speed
    return replace(profile, model=doc.get("model", profile.model)
                   if _known(doc.get("model")) else profile.model, **values)


def dump_profile(profile: RobotProfile, records: dict[str, Any] | None = None) -> str:
    """Return the profile as YAML, fields in a fixed order, ``calibrated`` records last."""
    doc = profile.to_dict()
    if records:
        doc["calibrated"] = records
    return yaml.safe_dump(doc, sort_keys=False)
