"""The grid-indexed drive against the brute-force kernel: the same edge, the same point."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from blindloc._kernels import drive
from blindloc.geometry._edgegrid import PARALLEL, drive_indexed, edge_grid
from blindloc.geometry.cspace import CSpace, configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.sim.simulate import Simulator, simulate
from tests.strategies import worlds

MAPS = Path(__file__).resolve().parent.parent / "maps"

Rays = tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]

#: Turns off a wall's direction: exactly along it, inside and around the parallel window.
ALONG = [0.0, 1e-15, -1e-13, 1e-10, -1e-7, PARALLEL / 2, -PARALLEL, 1.5 * PARALLEL, 1e-4]


def random_rays(sim: Simulator, rng: np.random.Generator, n: int) -> Rays:
    """Starts on walls, at vertices (on either wall), inside C and on grid lines and corners.

    Headings: uniform, at a vertex, along a wall (or a hair off it), along the axes and
    diagonals.
    """
    k = n // 4
    q1, e1 = sim.uniform_starts(k, rng)
    j = rng.integers(0, len(sim.a), k)
    # A vertex is the start of edge j and the end of edge prev[j]: the robot may stand on either.
    e2 = np.where(rng.random(k) < 0.5, j, sim.prev[j])
    q2 = sim.a[j].copy()
    lo, hi = sim.a.min(axis=0), sim.a.max(axis=0)
    inside = rng.uniform(lo, hi, (8 * k, 2))
    # Half of them snapped to the grid's lines and corners.
    g = sim.grid
    snap = rng.random(len(inside)) < 0.5
    corner = np.round((inside - g.origin) / g.cell) * g.cell + g.origin
    line = np.where(rng.random((len(inside), 1)) < 0.5, corner, inside)
    line[:, 1] = np.where(rng.random(len(inside)) < 0.5, line[:, 1], inside[:, 1])
    inside = np.where(snap[:, None], line, inside)
    inside = inside[shapely.contains_xy(sim.polygon, inside[:, 0], inside[:, 1])][:n - 2 * k]
    q = np.concatenate([q1, q2, inside])
    edge = np.concatenate([e1, e2, np.full(len(inside), -1)]).astype(np.int64)
    m = len(q)
    kind = rng.integers(0, 4, m)
    to = sim.a[rng.integers(0, len(sim.a), m)] - q
    wall = sim.e[rng.integers(0, len(sim.a), m)]
    off = rng.choice(ALONG, m) + np.where(rng.random(m) < 0.5, 0, math.pi)
    heading = np.select(
        [kind == 0, kind == 1, kind == 2],
        [rng.uniform(-math.pi, math.pi, m), np.arctan2(to[:, 1], to[:, 0]),
         np.arctan2(wall[:, 1], wall[:, 0]) + off],
        rng.integers(-4, 4, m) * (math.pi / 4))
    return q, edge, heading


def assert_same(sim: Simulator, rays: Rays) -> NDArray[np.bool_]:
    q, edge, heading = rays
    qa, ea = q.copy(), edge.copy()
    qb, eb = q.copy(), edge.copy()
    ma = sim.drive(qa, ea, heading)
    mb = sim.drive_every_edge(qb, eb, heading)
    assert np.array_equal(ea, eb), np.flatnonzero(ea != eb)[:5]
    # Bit for bit, not merely close.
    assert np.array_equal(qa.view(np.int64), qb.view(np.int64))
    assert np.array_equal(ma, mb)
    return ma


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(world=worlds(max_cells=40),
       cell=st.sampled_from([None, 1 / 16, 1 / 8, 0.25, 0.5, 1.0, 8.0]),
       seed=st.integers(0, 2**32 - 1))
def test_indexed_drives_match_every_edge_on_random_maps(  # type: ignore[no-untyped-def]
        world, cell, seed):
    # Cells from 1/16 (an edge crosses dozens) to 8 m (one cell holds the whole map).
    cspace, _ = world
    sim = Simulator(cspace, cell)
    moved = assert_same(sim, random_rays(sim, np.random.default_rng(seed), 400))
    assert moved.any()


@pytest.mark.parametrize("name", ["office", "two-holes", "lab", "jagged", "arms"])
def test_indexed_drives_match_every_edge_on_the_shipped_maps(name: str) -> None:
    path = MAPS / f"{name}.yaml"
    sim = Simulator(configuration_space(parse_map(path.read_bytes(), str(path)), 0.05))
    assert_same(sim, random_rays(sim, np.random.default_rng(5), 20_000))


def room(text: str) -> CSpace:
    # A point robot: C is the map itself, its coordinates exact.
    return configuration_space(parse_map("robot_radius: 0\n" + text, "room.yaml"), 0.05)


def drive_one(sim: Simulator, start: tuple[float, float], heading: float
              ) -> tuple[NDArray[np.float64], int]:
    where, edge = sim.locate(start)
    rays = (where[None, :].copy(), np.array([edge], dtype=np.int64), np.array([heading]))
    assert_same(sim, rays)
    q, e = rays[0].copy(), rays[1].copy()
    sim.drive(q, e, rays[2])
    return q[0], int(e[0])


def test_a_hit_beyond_the_cell_does_not_hide_a_nearer_one_in_the_next() -> None:
    # The sloping ceiling passes through the start cell but the ray meets it 2.7 m on; the
    # pillar one cell on is nearer. Stopping at the first cell holding a hit would miss it.
    sim = Simulator(room("outer: [[0, 0], [8, 0], [8, 1.3], [0, 1.05]]\n"
                         "holes: [[[1.0, 1.0], [1.2, 1.0], [1.2, 1.07], [1.0, 1.07]]]\n"), 0.5)
    point, _ = drive_one(sim, (0.0, 1.0), math.atan(0.05))
    assert point == pytest.approx((1.0, 1.05), abs=1e-12)


def test_an_edge_nearly_along_the_ray_is_tested_though_its_cell_is_not_reached() -> None:
    # Edge 0, 11 um long, lies 1.9e-12 rad off the ray and starts 2 um past the grid line
    # x = 47/64; edge 1 crosses the ray 0.6 um before that line. In exact arithmetic edge 1
    # is 3 um nearer; computed as the brute-force kernel computes it, edge 0 is 5 um nearer
    # than it really is, and wins. The walk stops at the grid line, so edge 0 is tested only
    # because every edge within PARALLEL of the ray's direction is. (A random search with
    # that test switched off found this ray.)
    a = np.array([[0.7343769639376836, 0.49932882316787025], [0.7074791396070619,
                  0.5956486119438358], [0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    b = np.array([[0.734387550753283, 0.4993318937307485], [0.7612696561972694,
                  0.40300754590401494], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [0.0, 0.0]])
    e = b - a
    heading = np.array([0.28229108452425106])
    start = np.array([[0.4403444742361321, 0.4140486707565935]])
    none = np.arange(len(a))
    g = edge_grid(a, e, 1 / 64)
    q1, e1 = start.copy(), np.array([-1])
    drive(q1, e1, heading, a, e, none, none, 1e-7)
    q2, e2 = start.copy(), np.array([-1])
    drive_indexed(q2, e2, heading, a, e, none, none, 1e-7, g.origin[0], g.origin[1], g.cell,
                  g.nx, g.ny, g.start, g.items, g.angle, g.order, g.slack)
    assert e1[0] == 0 and e2[0] == 0 and np.array_equal(q1, q2)


SQUARE = ("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\n"
          "holes: [[[1.5, 1.5], [2.5, 1.5], [2.5, 2.5], [1.5, 2.5]]]\n")


@pytest.mark.parametrize(("start", "heading", "end"), [
    # Along the grid line y = 1 (dy is exactly 0), to the east wall, itself on a grid line.
    ((0.0, 1.0), 0.0, (4.0, 1.0)),
    ((0.25, 1.0), 0.0, (4.0, 1.0)),
    # Along the pillar's wall line x = 1.5 from below: the ray grazes its corner.
    ((1.5, 0.0), math.pi / 2, None),
    # Up the diagonal through the grid corners (0.5, 0.5), (1, 1) into the pillar's corner.
    ((0.0, 0.0), math.pi / 4, (1.5, 1.5)),
    ((0.5, 0.5), math.pi / 4, (1.5, 1.5)),
    # From a grid corner inside C through the pillar's corner at another grid corner.
    ((3.0, 3.0), -3 * math.pi / 4, (2.5, 2.5)),
    ((1.0, 3.0), -math.pi / 4, (1.5, 2.5)),
    ((3.5, 0.5), 3 * math.pi / 4, (2.5, 1.5)),
])
@pytest.mark.parametrize("cell", [0.5, 0.25, 1 / 64])
def test_rays_along_grid_lines_and_through_grid_corners(
        start: tuple[float, float], heading: float, end: tuple[float, float] | None,
        cell: float) -> None:
    sim = Simulator(room(SQUARE), cell)
    assert sim.grid.cell == cell and sim.grid.origin[0] % cell == 0
    point, _ = drive_one(sim, start, heading)
    if end is not None:
        assert point == pytest.approx(end, abs=1e-9)


def test_a_start_outside_the_grid_tests_every_edge() -> None:
    sim = Simulator(room(SQUARE), 0.5)
    rays = (np.array([[-3.0, 1.0], [7.0, 7.0]]), np.array([-1, -1], dtype=np.int64),
            np.array([0.0, -3 * math.pi / 4]))
    q = rays[0].copy()
    assert_same(sim, rays)
    sim.drive(q, rays[1].copy(), rays[2])
    assert q[0] == pytest.approx((0.0, 1.0)) and q[1] == pytest.approx((4.0, 4.0))


def test_the_grid_lists_every_edge_near_each_cell() -> None:
    # Against a shapely test of every (cell, edge) pair: an edge within half the padding of
    # a cell is listed there, one further than twice the padding is not.
    sim = Simulator(room("outer: [[0, 0], [5, 0.3], [4.1, 3.7], [0.2, 2.9]]\n"), 0.25)
    g = sim.grid
    pad = 2 * g.slack
    segs = shapely.linestrings(np.stack([sim.a, sim.a + sim.e], axis=1))
    for k in range(g.nx * g.ny):
        ix, iy = k % g.nx, k // g.nx
        x0, y0 = g.origin[0] + ix * g.cell, g.origin[1] + iy * g.cell
        listed = set(g.items[g.start[k]:g.start[k + 1]].tolist())
        inner, outer = (shapely.box(x0 - r, y0 - r, x0 + g.cell + r, y0 + g.cell + r)
                        for r in (pad / 2, 2 * pad))
        assert set(np.flatnonzero(shapely.intersects(inner, segs)).tolist()) <= listed
        assert listed <= set(np.flatnonzero(shapely.intersects(outer, segs)).tolist())
        # Not merely every edge everywhere.
        assert len(listed) <= 2


def test_simulated_outcomes_are_those_of_the_brute_force_drive(
        monkeypatch: pytest.MonkeyPatch) -> None:
    path = MAPS / "two-holes.yaml"
    cspace = configuration_space(parse_map(path.read_bytes(), str(path)), 0.05)
    headings = list(np.random.default_rng(3).uniform(-math.pi, math.pi, 12))
    fast = simulate(cspace, headings, 0.02, (1.0, 1.0), 0.05, trials=3000, seed=2, keep=50)
    monkeypatch.setattr(Simulator, "drive", Simulator.drive_every_edge)
    slow = simulate(cspace, headings, 0.02, (1.0, 1.0), 0.05, trials=3000, seed=2, keep=50)
    assert np.array_equal(fast.final, slow.final) and np.array_equal(fast.paths, slow.paths)
    assert np.array_equal(fast.stuck, slow.stuck)


def test_default_cells_are_powers_of_two_about_four_per_edge() -> None:
    sim = Simulator(room(SQUARE))
    g = sim.grid
    assert math.log2(g.cell) == round(math.log2(g.cell))
    assert len(sim.a) <= g.nx * g.ny <= 64 * len(sim.a)
    tiny = edge_grid(sim.a, sim.e, 1e-9)
    assert tiny.nx * tiny.ny <= 1 << 22
