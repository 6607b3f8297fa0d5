"""Every file a user hands us, mutated: ``python -m benchmarks.fuzz_inputs`` (issue 31).

A valid file of each kind (a lab plan, an ``execute --log`` line, a robot profile, a spin
calibration, a drive calibration, a ROS ``map.yaml`` with its image, a GeoJSON polygon) is
mutated by a seeded generator: a field dropped, set to null, a string, a list, an object,
NaN, an infinity, 1e308, 1e-300, a negative number, a boolean, an integer too large for a
float, a list nested deeper than a parser recurses; or the text truncated; or, for the
image, its bytes truncated, emptied, their magic changed, its size 1 x 1 or 30,000 x
30,000. Each mutation goes through blindloc's reader of that kind and through what the
commands then read of it; the only exception allowed is blindloc's own
(:class:`~blindloc.errors.BlindlocError`), one line. ``--cli N`` also runs a sample of N per
kind through the command line, whose exit codes must be 0, 1 or 3 with no traceback.

The suite runs the same mutations, fewer of them (``tests/test_fuzz.py``).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import random
import sys
import tempfile
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
KINDS = ("plan", "log", "profile", "calibration", "drive", "ros", "geojson")


#: Stands for a list nested 2,000 deep, put in when the text is written (a value that deep
#: cannot be copied or walked).
DEEP = "<deep>"
_DEEP_TEXT = "[" * 2000 + "]" * 2000


#: What a mutated field is set to.
VALUES: tuple[Any, ...] = (None, "x", "", [1, 2], {"a": 1}, math.nan, math.inf, -math.inf,
                           1e308, -1e308, 1e-300, 0, -1, -0.5, 2.5, True, 10**400,
                           DEEP)


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every path to a value inside ``doc`` (keys of objects, indices of lists)."""
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) \
        if isinstance(doc, list) else ()
    for k, v in items:
        yield (*prefix, k)
        yield from _paths(v, (*prefix, k))


def mutate(doc: Any, rng: random.Random) -> Any:
    """Return a copy of ``doc`` with one to three of its values dropped or replaced."""
    out = copy.deepcopy(doc)
    for _ in range(rng.choice((1, 1, 1, 2, 3))):
        paths = list(_paths(out))
        if not paths:
            return rng.choice(VALUES)
        path = rng.choice(paths)
        parent = out
        for k in path[:-1]:
            parent = parent[k]
        if rng.random() < 0.25:
            del parent[path[-1]]
        else:
            parent[path[-1]] = copy.deepcopy(rng.choice(VALUES))
    return out


def _damage(text: str, rng: random.Random) -> str:
    """One time in ten, the text cut short at a random place."""
    return text[:rng.randrange(len(text))] if rng.random() < 0.1 else text


def _json(doc: Any) -> str:
    return json.dumps(doc, indent=1).replace(json.dumps(DEEP), _DEEP_TEXT)


def _yaml(doc: Any) -> str:
    text = yaml.safe_dump(doc, sort_keys=False)
    return text.replace(f"'{DEEP}'", _DEEP_TEXT).replace(DEEP, _DEEP_TEXT)


@dataclass(frozen=True)
class Sample:
    """One mutated input: where it is written, and the text or bytes of each file."""

    kind: str
    files: dict[str, bytes]
    #: The file a reader or command is given.
    main: str


class Samples:
    """Valid files of every kind, and their mutations."""

    def __init__(self, work: Path) -> None:
        import blindloc as bl
        from blindloc.robot.calibration import calibration, drive_calibration

        self.work = work
        self.lab = bl.load("lab")
        self.log = {"stage": 1, "turn": 0.785, "spin_s": 1.2, "drive_s": 3.4, "bumps": 1}
        self.profile = yaml.safe_load((ROOT / "robots" / "create2.yaml").read_text())
        self.calibration = calibration("create2", 0.2, 0.2 / 0.1175, 10, [3590.0, 3610.0])
        self.drive = drive_calibration("create2", 0.2, 1.0, [5.2, 5.1, 5.3])
        self.ros = {"image": "map.pgm", "resolution": 0.05, "origin": [-1.0, -1.0, 0.0],
                    "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196, "mode":
                    "trinary"}
        self.geojson = {"type": "Feature", "properties": {"name": "box"}, "geometry": {
            "type": "Polygon", "coordinates": [[[0, 0], [3, 0], [3, 2], [0, 2], [0, 0]],
                                               [[1, 0.8], [1.6, 0.8], [1.6, 1.2],
                                                [1, 1.2], [1, 0.8]]]}}

    @cached_property
    def plan(self) -> dict[str, Any]:
        """A lab plan made for the nominal robot (planned when first asked for)."""
        from blindloc.robot.profile import nominal

        plan = self.lab.plan(delta=0.2, verify=0)
        return dict(json.loads(self.lab.plan_json(plan, nominal())))

    def sample(self, kind: str, rng: random.Random) -> Sample:
        """A mutation of the valid file of ``kind``."""
        if kind == "plan":
            return Sample(kind, {"plan.json": _damage(_json(mutate(self.plan, rng)),
                                                      rng).encode()}, "plan.json")
        if kind == "log":
            lines = [_json(self.log).replace("\n", "") for _ in range(3)]
            lines[rng.randrange(3)] = _damage(json.dumps(mutate(self.log, rng)), rng)
            return Sample(kind, {"log.jsonl": "\n".join(lines).encode()}, "log.jsonl")
        if kind in ("profile", "calibration", "drive"):
            base = {"profile": self.profile, "calibration": self.calibration,
                    "drive": self.drive}[kind]
            return Sample(kind, {f"{kind}.yaml": _damage(_yaml(mutate(base, rng)),
                                                          rng).encode()}, f"{kind}.yaml")
        if kind == "geojson":
            return Sample(kind, {"room.geojson": _damage(_json(mutate(self.geojson, rng)),
                                                         rng).encode()}, "room.geojson")
        meta = self.ros if rng.random() < 0.3 else mutate(self.ros, rng)
        image = _image(rng) if meta is self.ros or rng.random() < 0.3 else _room()
        return Sample(kind, {"map.yaml": _damage(_yaml(meta), rng).encode(), "map.pgm": image},
                      "map.yaml")

    def write(self, s: Sample) -> Path:
        """Write a sample's files into a fresh folder; return its main file."""
        d = Path(tempfile.mkdtemp(dir=self.work))
        for name, data in s.files.items():
            (d / name).write_bytes(data)
        return d / s.main


def _pgm(width: int, height: int, pixels: bytes) -> bytes:
    return f"P5\n{width} {height}\n255\n".encode() + pixels


def _room() -> bytes:
    """A 3 x 2 m room at 5 cm (60 x 40 pixels) with a pillar: a valid ROS image."""
    rows = []
    for y in range(40):
        row = bytearray()
        for x in range(60):
            wall = x in (0, 59) or y in (0, 39) or (25 <= x < 32 and 15 <= y < 22)
            row.append(0 if wall else 254)
        rows.append(bytes(row))
    return _pgm(60, 40, b"".join(rows))


def _image(rng: random.Random) -> bytes:
    """The room's image damaged one way."""
    good = _room()
    ways: list[Callable[[], bytes]] = [
        lambda: good[:rng.randrange(len(good))],
        lambda: b"",
        lambda: b"P9" + good[2:],
        lambda: b"\x89PNG\r\n\x1a\n" + good[8:],
        lambda: _pgm(1, 1, b"\xfe"),
        lambda: _pgm(30_000, 30_000, b"\xfe" * 100),
        lambda: _pgm(60, 40, b"\xfe" * 2400).replace(b"255", b"0", 1),
        lambda: _pgm(-5, 40, b""),
        lambda: bytes(rng.randrange(256) for _ in range(200)),
    ]
    return rng.choice(ways)()


def readers(s: Samples) -> dict[str, Callable[[Path], None]]:
    """Per kind: read the file as blindloc does, then use what the commands use of it."""
    import blindloc as bl
    from blindloc.cli.timing import read_durations
    from blindloc.robot.calibration import parse_calibration
    from blindloc.robot.profile import parse_profile
    from blindloc.world import load_plan
    from blindloc.world.terms import plan_bias_sigma, plan_terms

    def plan(path: Path) -> None:
        run = load_plan(str(path), "lab", cache=s.work / "cache")
        terms = plan_terms(run.doc)
        (run.epsilon, run.sigma, run.model, run.target, run.start, run.initial_sigma,
         plan_bias_sigma(run.doc), terms)
        float(run.doc["planner"]["delta"]), float(run.doc["result"]["probability"])
        int(run.doc["planner"].get("max_steps", 40)), float(run.doc["initial_heading"])
        run.world.simulate(run.doc, 5, 1)

    def log(path: Path) -> None:
        stdin = sys.stdin
        import io

        sys.stdin = io.StringIO(path.read_text(encoding="utf-8", errors="replace"))
        try:
            read_durations("-")
        finally:
            sys.stdin = stdin

    def profile(path: Path) -> None:
        parse_profile(path.read_text(encoding="utf-8", errors="replace"), str(path))

    def calibration(path: Path) -> None:
        # Calibration files load as profiles (``--robot``); the spin's also as itself.
        text = path.read_text(encoding="utf-8", errors="replace")
        parse_profile(text, str(path))
        if path.stem == "calibration":
            parse_calibration(text, str(path))

    def ros(path: Path) -> None:
        bl.load(str(path), cache=False)

    return {"plan": plan, "log": log, "profile": profile, "calibration": calibration,
            "drive": calibration, "ros": ros, "geojson": ros}


@dataclass
class Tally:
    """How one kind's mutations ended."""

    accepted: int = 0
    rejected: int = 0
    defects: int = 0


def run(count: int, seed: int, kinds: tuple[str, ...] = KINDS, show: int = 3
        ) -> dict[str, Tally]:
    """Put ``count`` mutations of each kind through the readers; tally how each ended."""
    from blindloc.errors import BlindlocError

    out: dict[str, Tally] = {}
    with tempfile.TemporaryDirectory() as tmp:
        s = Samples(Path(tmp))
        read = readers(s)
        for kind in kinds:
            rng = random.Random(f"{seed}:{kind}")
            t = out.setdefault(kind, Tally())
            for i in range(count):
                path = s.write(s.sample(kind, rng))
                try:
                    read[kind](path)
                    t.accepted += 1
                except BlindlocError as exc:
                    t.rejected += 1
                    if "\n" in str(exc).strip():
                        t.defects += 1
                        if t.defects <= show:
                            print(f"{kind} #{i}: a message of several lines: {exc}",
                                  file=sys.stderr)
                except Exception:  # noqa: BLE001 - what the fuzz is for
                    t.defects += 1
                    if t.defects <= show:
                        print(f"{kind} #{i} ({path}):\n{traceback.format_exc(limit=-3)}",
                              file=sys.stderr)
    return out


def command(s: Samples, kind: str, path: Path, k: int) -> tuple[list[str], str]:
    """The k-th command line a sample of ``kind`` goes through, and its stdin."""
    cache = ["--cache-dir", str(s.work / "cache")]
    plan = str(s.work / "plan.json")
    if kind == "plan":
        return [["simulate", str(path), "--map", "lab", "--trials", "20", *cache],
                ["execute", str(path), "--dry-run"],
                ["execute", str(path), "--map", "lab", "--dry-run"],
                ["render", "lab", "--plan", str(path), "-o", str(path.with_suffix(".png")),
                 *cache]][k % 4], ""
    if kind == "log":
        headings = ",".join(str(st["heading"]) for st in s.plan["steps"][:3])
        return ["track", "lab", "--headings", headings, "--durations", "-", *cache], \
            path.read_text(encoding="utf-8", errors="replace")
    if kind in ("profile", "calibration", "drive"):
        return ["execute", plan, "--dry-run", "--robot", str(path)], ""
    return ["discretize", str(path)], ""


#: Exit codes a command may end with on any input: done, bad input, goal not reached; and
#: for a log's durations, a drive that could not have happened on the map (track's 6).
ALLOWED = {0, 1, 3}


def run_cli(count: int, seed: int, kinds: tuple[str, ...] = KINDS, show: int = 3
            ) -> dict[str, dict[int, int]]:
    """Put ``count`` mutations of each kind through the command line; count exit codes.

    A traceback, or a code outside :data:`ALLOWED` (6 too for logs), counts as -1.
    """
    import contextlib
    import io

    from blindloc.cli import main as cli

    out: dict[str, dict[int, int]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        s = Samples(Path(tmp))
        (s.work / "plan.json").write_text(json.dumps(s.plan))
        for kind in kinds:
            rng = random.Random(f"{seed}:{kind}:cli")
            codes = out.setdefault(kind, {})
            bad = 0
            for k in range(count):
                path = s.write(s.sample(kind, rng))
                args, stdin = command(s, kind, path, k)
                talk, saved = io.StringIO(), sys.stdin
                sys.stdin = io.StringIO(stdin)
                try:
                    with contextlib.redirect_stdout(io.StringIO()), \
                            contextlib.redirect_stderr(talk):
                        code = cli([*args, "-q"])
                except Exception:  # noqa: BLE001 - what the fuzz is for
                    code, talk = -1, io.StringIO(traceback.format_exc(limit=-3))
                finally:
                    sys.stdin = saved
                allowed = ALLOWED | ({6} if kind == "log" else set())
                if code not in allowed or "Traceback" in talk.getvalue():
                    bad += 1
                    if bad <= show:
                        print(f"{kind} #{k} {' '.join(args)}: exit {code}\n{talk.getvalue()}",
                              file=sys.stderr)
                    code = -1
                codes[code] = codes.get(code, 0) + 1
    return out


def table(count: int, cli: int, seed: int, kinds: tuple[str, ...]) -> tuple[str, bool]:
    """The fuzz's tables as markdown, and whether any mutation found a defect."""
    tally = run(count, seed, kinds)
    lines = [f"`python -m benchmarks.fuzz_inputs --count {count} --cli {cli} --seed {seed}`: "
             "per kind, seeded mutations of one valid file through blindloc's reader and what "
             "the commands read of it (a *defect*: any exception but blindloc's own one-line "
             "error), then a sample through the command line (plans through simulate, "
             "execute and render; log lines through track --durations -; profiles and "
             "calibrations through execute --robot; maps through discretize; exit 6 is "
             "track's drive that could not have happened).", "",
             "| kind | mutations | accepted | refused (one line) | defects |",
             "|---|---:|---:|---:|---:|"]
    for kind, t in tally.items():
        lines.append(f"| {kind} | {t.accepted + t.rejected + t.defects} | {t.accepted} | "
                     f"{t.rejected} | {t.defects} |")
        print(lines[-1], flush=True)
    failed = any(t.defects for t in tally.values())
    if cli > 0:
        lines += ["", "| kind | command lines | exit codes (count) | tracebacks or other codes |",
                  "|---|---:|---|---:|"]
        for kind, c in run_cli(cli, seed, kinds).items():
            shown = ", ".join(f"{k}: {n}" for k, n in sorted(c.items()) if k >= 0)
            lines.append(f"| {kind} | {sum(c.values())} | {shown} | {c.get(-1, 0)} |")
            print(lines[-1], flush=True)
            failed |= c.get(-1, 0) > 0
    return "\n".join(lines) + "\n", failed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--count", type=int, default=2000, help="mutations per kind")
    parser.add_argument("--cli", type=int, default=100,
                        help="mutations per kind through the command line (0: none)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--kinds", default=",".join(KINDS))
    parser.add_argument("--print", action="store_true", dest="show",
                        help="print the tables instead of writing docs/results.md")
    args = parser.parse_args()
    text, failed = table(args.count, args.cli, args.seed, tuple(args.kinds.split(",")))
    if args.show:
        print(text)
    else:
        from benchmarks.markers import fill

        fill(ROOT / "docs" / "results.md", "fuzz", text)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
