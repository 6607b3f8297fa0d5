"""Hypothesis strategies: random maps for comparing the fast paths with the references."""

from __future__ import annotations

import math

import numpy as np
import shapely
from hypothesis import assume
from hypothesis import strategies as st
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

from blindloc.errors import MapError
from blindloc.geometry.cells import Cells, discretize
from blindloc.geometry.cspace import MERGE_FRACTION, CSpace, configuration_space
from blindloc.geometry.maps import Map, parse_map


def map_text(poly: Polygon, radius: float = 0.0) -> str:
    """A map file for a shapely polygon."""
    def ring(coords: object) -> str:
        pts = np.asarray(coords)[:-1]
        return "[" + ", ".join(f"[{x!r}, {y!r}]" for x, y in pts.tolist()) + "]"
    holes = ", ".join(ring(h.coords) for h in poly.interiors)
    return f"robot_radius: {radius!r}\nouter: {ring(poly.exterior.coords)}\nholes: [{holes}]\n"


@st.composite
def star_rooms(draw: st.DrawFn) -> Polygon:
    """A star-shaped room with up to two small polygonal holes, float coordinates."""
    n = draw(st.integers(3, 9))
    angles = sorted(draw(st.lists(st.floats(0, 2 * math.pi, allow_nan=False), min_size=n,
                                  max_size=n, unique=True)))
    assume(all(b - a > 0.15 for a, b in zip(angles, angles[1:] + [angles[0] + 2 * math.pi],
                                             strict=True)))
    radii = draw(st.lists(st.floats(1.0, 3.0), min_size=n, max_size=n))
    outer = Polygon([(r * math.cos(a), r * math.sin(a)) for a, r in zip(angles, radii,
                                                                         strict=True)])
    assume(outer.is_valid and outer.area > 1.0)
    holes: list[Polygon] = []
    for _ in range(draw(st.integers(0, 2))):
        cx, cy = draw(st.floats(-1, 1)), draw(st.floats(-1, 1))
        size = draw(st.floats(0.1, 0.4))
        rot = draw(st.floats(0, 2 * math.pi))
        sides = draw(st.integers(3, 5))
        hole = Polygon([(cx + size * math.cos(rot + 2 * math.pi * j / sides),
                         cy + size * math.sin(rot + 2 * math.pi * j / sides))
                        for j in range(sides)])
        if outer.buffer(-0.1).contains(hole) and all(hole.distance(h) > 0.1 for h in holes):
            holes.append(hole)
    return orient(Polygon(outer.exterior.coords, [h.exterior.coords for h in holes]))


@st.composite
def grid_rooms(draw: st.DrawFn) -> Polygon:
    """A union of axis-aligned rectangles on an integer grid: collinear edges and cell ends."""
    rects = []
    for _ in range(draw(st.integers(1, 4))):
        x0, y0 = draw(st.integers(0, 4)), draw(st.integers(0, 4))
        w, h = draw(st.integers(1, 3)), draw(st.integers(1, 3))
        rects.append(box(x0, y0, x0 + w, y0 + h))
    shape = shapely.union_all(rects)
    assume(isinstance(shape, Polygon) and shape.is_valid)
    if draw(st.booleans()):
        # A pillar on the grid, when it fits without touching anything.
        x, y = draw(st.integers(0, 6)), draw(st.integers(0, 6))
        pillar = box(x + 0.25, y + 0.25, x + 0.75, y + 0.75)
        if shape.buffer(-0.1).contains(pillar):
            shape = shape.difference(pillar)
    assume(isinstance(shape, Polygon) and shape.is_valid)
    return orient(shapely.simplify(shape, 0))


@st.composite
def worlds(draw: st.DrawFn, max_cells: int = 70) -> tuple[CSpace, Cells]:
    """A random map's configuration space and cells, sized for the slow references."""
    grid = draw(st.booleans())
    poly = draw(grid_rooms() if grid else star_rooms())
    radius = 0.0 if grid or not draw(st.booleans()) else draw(st.sampled_from([0.05, 0.12]))
    try:
        # Rounding the coordinates to text can make a hole touch the outer ring.
        world = parse_map(map_text(poly, radius), "random.yaml")
    except MapError:
        assume(False)
        raise
    if grid:
        # Cells of 0.5 or 0.25: their ends line up with vertices across the room.
        epsilon = draw(st.sampled_from([0.25, 0.125]))
        assume(poly.length / (2 * epsilon) <= max_cells)
    else:
        epsilon = max(poly.length / (2 * draw(st.integers(20, max_cells))), 0.05)
    try:
        cspace = configuration_space(world, epsilon)
    except MapError:
        assume(False)
        raise
    cells = discretize(cspace)
    assume(len(cells) <= max_cells * 1.5)
    return cspace, cells


@st.composite
def near_duplicate_maps(draw: st.DrawFn) -> tuple[Map, float]:
    """A random map and epsilon, its vertices jittered and doubled by less than epsilon / 20.

    Each vertex moves by up to half the tolerance, and some get a twin inserted within the
    tolerance of them: the near-duplicates of an outline traced from pixels.
    """
    grid = draw(st.booleans())
    poly = draw(grid_rooms() if grid else star_rooms())
    # Erosion rounds most near-duplicates away: a point robot keeps them all for the merge.
    radius = draw(st.sampled_from([0.0, 0.0, 0.05, 0.12]))
    epsilon = draw(st.sampled_from([0.05, 0.1, 0.2]))
    tol = MERGE_FRACTION * epsilon
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    twin = draw(st.floats(0.3, 0.8))

    def shake(coords: object) -> list[list[float]]:
        out: list[list[float]] = []
        for x, y in np.asarray(coords)[:-1].tolist():
            a, d = rng.uniform(0, 2 * math.pi), rng.uniform(0, 0.5 * tol)
            out.append([x + d * math.cos(a), y + d * math.sin(a)])
            if rng.random() < twin:
                a, d = rng.uniform(0, 2 * math.pi), rng.uniform(0.05, 0.95) * tol
                out.append([out[-1][0] + d * math.cos(a), out[-1][1] + d * math.sin(a)])
        return out

    shaken = Polygon(shake(poly.exterior.coords), [shake(h.coords) for h in poly.interiors])
    assume(shaken.is_valid)
    try:
        world = parse_map(map_text(orient(shaken), radius), "near-duplicates.yaml")
    except MapError:
        assume(False)
        raise
    return world, epsilon
