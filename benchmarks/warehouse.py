"""Warehouse-like maps with many concave corners, for the model's tests at corners (issue 30).

``python -m benchmarks.warehouse DIR [--count N] [--seed S]`` writes N maps (YAML, the map
format) into DIR. Each is a hall of 7-10 x 5-7 m whose walls carry columns (0.3 m squares
standing against the wall: two concave corners each) and loading-dock recesses (0.9-1.2 m
wide, 0.5 m deep: two more), with 2-4 rows of shelving (0.5-0.6 m deep), each row one rack or
two with a cross-aisle between, aisles at least 1.1 m wide. A rack may carry an end cap (an
L: one more concave corner). Nothing is tuned on them: they are drawn from a seed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import yaml

Point = tuple[float, float]


def _r(v: float) -> float:
    return round(float(v), 3)


def _outer(w: float, h: float, rng: np.random.Generator) -> list[Point]:
    """The hall's wall, counter-clockwise: columns on the north wall, docks on the south."""
    south: list[Point] = [(0.0, 0.0)]
    x = 0.8
    for _ in range(int(rng.integers(1, 3))):
        x += float(rng.uniform(0.5, 2.0))
        width = float(rng.uniform(0.9, 1.2))
        if x + width > w - 0.8:
            break
        south += [(x, 0.0), (x, -0.5), (x + width, -0.5), (x + width, 0.0)]
        x += width
    south.append((w, 0.0))
    north: list[Point] = [(w, h)]
    x = w - float(rng.uniform(0.8, 1.6))
    while x > 1.0:
        north += [(x, h), (x, h - 0.3), (x - 0.3, h - 0.3), (x - 0.3, h)]
        x -= float(rng.uniform(2.0, 3.2))
    north.append((0.0, h))
    return south + north


def _racks(w: float, h: float, rng: np.random.Generator) -> list[list[Point]]:
    """Rows of shelving across the hall, west to east, aisles between (holes, clockwise)."""
    rows = int(rng.integers(2, 5))
    depth = float(rng.uniform(0.5, 0.6))
    span = h - 2 * 1.1
    gap = (w - rows * depth) / (rows + 1)
    racks: list[list[Point]] = []
    for k in range(rows):
        x0 = gap + k * (gap + depth)
        y0, y1 = 1.1 + float(rng.uniform(0, 0.3)), 1.1 + span - float(rng.uniform(0, 0.3))
        if rng.random() < 0.5 and y1 - y0 >= 3.2:
            # A cross-aisle splits the row into two racks.
            mid = float(rng.uniform(y0 + 1.0, y1 - 1.0 - 1.1))
            parts = [(y0, mid), (mid + 1.1, y1)]
        else:
            parts = [(y0, y1)]
        for a, b in parts:
            rack = [(x0, a), (x0, b), (x0 + depth, b), (x0 + depth, a)]
            if rng.random() < 0.4 and gap - 0.4 >= 1.1:
                # An end cap at the rack's south end, the aisle still 1.1 m wide: an L.
                rack = [(x0, a), (x0, b), (x0 + depth, b), (x0 + depth, a + 0.3),
                        (x0 + depth + 0.4, a + 0.3), (x0 + depth + 0.4, a)]
            racks.append(rack)
    return racks


def warehouse(seed: int) -> dict[str, object]:
    """Return one warehouse map (the map format's fields) drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    w, h = float(rng.uniform(7, 10)), float(rng.uniform(5, 7))
    return {"format": "blindloc.map/1", "name": f"warehouse-{seed}", "units": "m",
            "robot_radius": 0.17,
            "outer": [[_r(x), _r(y)] for x, y in _outer(w, h, rng)],
            "holes": [[[_r(x), _r(y)] for x, y in rack] for rack in _racks(w, h, rng)]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("out", type=Path, help="the folder the maps are written to")
    parser.add_argument("--count", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1, help="the first map's seed")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for seed in range(args.seed, args.seed + args.count):
        path = args.out / f"warehouse-{seed}.yaml"
        path.write_text(yaml.safe_dump(warehouse(seed), sort_keys=False))
        print(path)


if __name__ == "__main__":
    main()
