"""Random three-room offices, for the open-loop planner on offices it was not tuned on (issue 29).

``python -m benchmarks.offices DIR [--count N] [--seed S]`` writes N maps (YAML, the map
format) into DIR. Each is drawn as the shipped office is built: a hall of 8-13 x 6-9 m, a
north-south wall that splits off a west room, an east-west wall that splits the east part in
two, three doorways (0.75-1.1 m, anywhere along their wall), cabinets standing against the
outer walls (notches) and free-standing furniture (desks, tables, pillars: holes), never
closer than a doorway's width to another piece or a wall, so that no room is cut off. The
walls are 0.1 m thick. Nothing is tuned on them: they are drawn from a seed.

``python -m benchmarks.offices --table`` plans each of them as ``blindloc plan MAP --delta
0.01`` does (verified, with the default time limit) and writes the table into
docs/results.md, between its ``offices`` markers.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import yaml
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from benchmarks.markers import fill, jobs_text

ROOT = Path(__file__).resolve().parent.parent
#: Walls are this thick (metres); furniture keeps this much clear of other pieces.
WALL = 0.1
CLEAR = 0.75
#: ``blindloc plan``'s default time limit, seconds.
TIME_LIMIT = 120.0


def _r(v: float) -> float:
    return round(float(v), 3)


def _walls(w: float, h: float, rng: np.random.Generator) -> tuple[list[Polygon], list[Polygon]]:
    """The interior walls (doorways cut out) and the doorways themselves, as boxes."""
    x = float(rng.uniform(0.35, 0.5)) * w
    y = float(rng.uniform(0.35, 0.65)) * h
    widths = rng.uniform(0.75, 1.1, size=3)
    # Door 1: west <-> south-east room, door 3: west <-> north-east, on the N-S wall;
    # door 2: between the east rooms, on the E-W wall.
    d1 = float(rng.uniform(0.4, y - 0.4 - widths[0]))
    d3 = float(rng.uniform(y + 0.4, h - 0.4 - widths[2]))
    d2 = float(rng.uniform(x + 0.4, w - 0.4 - widths[1]))
    doors = [box(x - WALL, d1, x + WALL, d1 + widths[0]),
             box(x - WALL, d3, x + WALL, d3 + widths[2]),
             box(d2, y - WALL, d2 + widths[1], y + WALL)]
    walls = unary_union([box(x - WALL / 2, -1, x + WALL / 2, h + 1),
                         box(x, y - WALL / 2, w + 1, y + WALL / 2)]).difference(
                             unary_union(doors))
    return list(getattr(walls, "geoms", [walls])), doors


def _against(w: float, h: float, rng: np.random.Generator) -> Polygon:
    """A cabinet or desk against one of the four outer walls (reaching past it: a notch)."""
    a, b = float(rng.uniform(0.6, 1.6)), float(rng.uniform(0.4, 0.7))
    side = int(rng.integers(4))
    along = float(rng.uniform(0, (w if side % 2 == 0 else h) - a))
    if along < CLEAR:
        along = 0.0  # flush in the hall's corner, not a slit beside it
    if side == 0:
        return box(along, -0.5, along + a, b)
    if side == 2:
        return box(along, h - b, along + a, h + 0.5)
    if side == 1:
        return box(w - b, along, w + 0.5, along + a)
    return box(-0.5, along, b, along + a)


def _furniture(w: float, h: float, taken: list[Polygon],
               rng: np.random.Generator) -> list[Polygon]:
    """Cabinets against the outer wall and free-standing desks, tables and pillars."""
    pieces: list[Polygon] = []
    hall = box(0, 0, w, h)
    middle = box(CLEAR, CLEAR, w - CLEAR, h - CLEAR)
    for _ in range(int(rng.integers(8, 15))):
        for _try in range(20):
            kind = rng.random()
            if kind < 0.3:
                piece = _against(w, h, rng)
            else:
                if kind < 0.55:
                    a = b = float(rng.uniform(0.25, 0.4))  # a pillar
                else:
                    a, b = float(rng.uniform(0.8, 2.6)), float(rng.uniform(0.6, 1.2))
                    if rng.random() < 0.5:
                        a, b = b, a
                px, py = float(rng.uniform(0, w - a)), float(rng.uniform(0, h - b))
                piece = box(px, py, px + a, py + b)
                if not middle.contains(piece):
                    continue
            inside = piece.intersection(hall)
            if all(inside.distance(t) >= CLEAR for t in taken + pieces):
                pieces.append(piece)
                break
    return pieces


def office(seed: int) -> dict[str, object]:
    """Return one three-room office (the map format's fields) drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    w, h = float(rng.uniform(8, 13)), float(rng.uniform(6, 9))
    walls, doors = _walls(w, h, rng)
    # A doorway's approach stays clear too: furniture keeps away from the boxes around it.
    approach = [d.buffer(0.4) for d in doors]
    pieces = _furniture(w, h, walls + approach, rng)
    free = box(0, 0, w, h).difference(unary_union(walls + pieces))
    if not isinstance(free, Polygon):
        raise ValueError(f"office {seed}: its free space is not one piece")
    free = free.simplify(0)

    def ring(coords: object) -> list[list[float]]:
        points = list(coords)[:-1]  # type: ignore[call-overload]
        return [[_r(x), _r(y)] for x, y in points]

    return {"format": "blindloc.map/1", "name": f"office-{seed}", "units": "m",
            "robot_radius": 0.17, "outer": ring(free.exterior.coords),
            "holes": [ring(i.coords) for i in free.interiors]}


def write(out: Path, seed: int, count: int) -> list[Path]:
    """Write ``count`` offices from ``seed`` on into ``out``; return their paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for s in range(seed, seed + count):
        path = out / f"office-{s}.yaml"
        path.write_text(yaml.safe_dump(office(s), sort_keys=False))
        paths.append(path)
    return paths


def table(paths: list[Path], jobs: int) -> list[str]:
    """Plan each map as ``blindloc plan MAP --delta 0.01`` does; one table row each."""
    from blindloc.planning import Settings
    from blindloc.world import load

    lines = ["| map | cells | stages | predicted | simulated | localized | seconds |",
             "|---|---:|---:|---:|---:|---|---:|"]
    for path in paths:
        t0 = time.perf_counter()
        w = load(path, cache=False)
        made = w.plan(Settings(delta=0.01), jobs=jobs, time_limit=TIME_LIMIT - (
            time.perf_counter() - t0))
        seconds = time.perf_counter() - t0
        v = made.verified
        simulated = f"{v.success:.4f}" if v is not None else "-"
        lines.append(f"| {path.stem} | {len(w.cells)} | {len(made.steps)} "
                     f"| {made.probability:.4f} | {simulated} | "
                     f"{'yes' if made.localized else 'no'} | {seconds:.1f} |")
        print(lines[-1], flush=True)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("out", type=Path, nargs="?", default=Path("offices"),
                        help="the folder the maps are written to")
    parser.add_argument("--count", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1, help="the first map's seed")
    parser.add_argument("--table", action="store_true",
                        help="plan each map and write the table into docs/results.md")
    parser.add_argument("--jobs", type=int, default=0, help="worker processes per plan")
    args = parser.parse_args()
    paths = write(args.out, args.seed, args.count)
    if not args.table:
        print("\n".join(map(str, paths)))
        return
    lines = table(paths, args.jobs)
    intro = (f"{len(paths)} three-room offices drawn by `python -m benchmarks.offices` (seeds "
             f"{args.seed}..{args.seed + args.count - 1}; nothing tuned on them), each row "
             "`blindloc plan MAP --delta 0.01` with the default `--time-limit 120`: "
             "predicted and simulated success (20,000 robots), whether it localized, and "
             "the seconds from map to verified plan (no cache) on this 2-core machine with "
             f"{jobs_text(args.jobs)}.")
    fill(ROOT / "docs" / "results.md", "offices", intro + "\n\n" + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
