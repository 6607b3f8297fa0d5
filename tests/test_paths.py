"""Shortest paths, ray shooting and AdjustAction against brute force and the paper's bisection."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import shortest_path
from scipy.special import ndtr

from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.paths import Geometry, path_graph
from blindloc.planning import adjust_action
from tests.strategies import worlds


def brute_distance(cspace, q1, q2):  # type: ignore[no-untyped-def]
    """Dijkstra over every vertex of C plus q1, q2; visibility by shapely on C grown 1 um."""
    if np.array_equal(q1, q2):
        return 0.0   # a dense csgraph reads a 0-length edge as none
    pts = np.vstack([cspace.vertices, q1, q2])
    n = len(pts)
    grown = cspace.polygon().buffer(1e-6, join_style="mitre")
    w = np.full((n, n), np.inf)
    for a in range(n):
        for b in range(a + 1, n):
            if grown.covers(shapely.LineString([pts[a], pts[b]])):
                w[a, b] = w[b, a] = float(np.hypot(*(pts[a] - pts[b])))
    np.fill_diagonal(w, 0)
    return shortest_path(np.where(np.isinf(w), 0, w), method="D", directed=False)[n - 2, n - 1]


@settings(max_examples=25, deadline=None)
@given(world=worlds(max_cells=40), data=st.data())
def test_shortest_paths_match_brute_force(world, data):  # type: ignore[no-untyped-def]
    cspace, cells = world
    geo = Geometry(cspace, path_graph(cspace))
    for _ in range(4):
        i = data.draw(st.integers(0, len(cells) - 1))
        j = data.draw(st.integers(0, len(cells) - 1))
        # Cell midpoints (a hair off slanted walls) and points along cells.
        t = data.draw(st.floats(0, 1))
        q1 = cells.mid[i]
        q2 = cells.start[j] + t * (cells.end[j] - cells.start[j])
        length, leg_end = geo.route(q1, q2)
        assert length == pytest.approx(brute_distance(cspace, q1, q2), abs=1e-6)
        if leg_end is not None and length > 0:
            # The first leg starts an optimal path: leg + rest of the way = the whole way.
            rest, _ = geo.route(leg_end, q2)
            assert float(np.hypot(*(leg_end - q1))) + rest == pytest.approx(length, abs=1e-6)


@settings(max_examples=15, deadline=None)
@given(world=worlds(max_cells=30), data=st.data())
def test_all_pair_distances_match_brute_force(world, data):  # type: ignore[no-untyped-def]
    cspace, cells = world
    geo = Geometry(cspace, path_graph(cspace))
    d = geo.distances(cells.mid)
    assert np.array_equal(d, d.T) and np.all(np.diag(d) == 0)
    for _ in range(5):
        i = data.draw(st.integers(0, len(cells) - 1))
        j = data.draw(st.integers(0, len(cells) - 1))
        expected = 0.0 if i == j else brute_distance(cspace, cells.mid[i], cells.mid[j])
        assert d[i, j] == pytest.approx(expected, abs=1e-6)


def test_path_around_a_pillar_bends_at_its_corner():
    world = parse_map("outer: [[0, 0], [6, 0], [6, 4], [0, 4]]\n"
                      "holes: [[[2, 1], [4, 1], [4, 3], [2, 3]]]")
    cspace = configuration_space(world, 0.1)
    geo = Geometry(cspace, path_graph(cspace))
    q1, q2 = np.array([1.0, 2.0]), np.array([5.0, 2.0])
    length, end = geo.route(q1, q2)
    assert length == pytest.approx(2 * math.hypot(1, 1) + 2)
    assert end is not None and tuple(end) in {(2.0, 1.0), (2.0, 3.0)}
    # In plain sight: straight there.
    assert geo.first_leg(q1, np.array([1.0, 4.0])) == pytest.approx(math.pi / 2)


@settings(max_examples=25, deadline=None)
@given(world=worlds(max_cells=60), data=st.data())
def test_shoot_ray_matches_shapely(world, data):  # type: ignore[no-untyped-def]
    cspace, cells = world
    geo = Geometry(cspace, path_graph(cspace))
    poly = cspace.polygon()
    for _ in range(5):
        i = data.draw(st.integers(0, len(cells) - 1))
        u = data.draw(st.floats(-math.pi, math.pi))
        q = cells.mid[i]
        hit = geo.shoot(q, u)
        c = math.cos(u - cells.normal_angle[i])
        if abs(c) < 1e-6:
            continue    # grazing its own wall: either answer is right
        if c < 0:
            assert np.array_equal(hit, q)    # into its own wall: stays
            continue
        d = np.array([math.cos(u), math.sin(u)])
        far = shapely.LineString([q + 1e-9 * d, q + 100 * d])
        pts = shapely.get_coordinates(far.intersection(poly.boundary))
        expect = pts[np.argmin(np.hypot(*(pts - q).T))]
        np.testing.assert_allclose(hit, expect, atol=1e-7)


def paper_adjust(u, x1, x2, stage, sigma, alpha, zeta=1e-12):  # type: ignore[no-untyped-def]
    """Algorithm 2 as printed: bisection between u and the inward normal."""
    n = np.array([-(x2 - x1)[1], (x2 - x1)[0]])       # interior on the left of x1 -> x2
    normal = math.atan2(n[1], n[0])
    s = sigma * math.sqrt(stage)

    def fail(v: float) -> float:   # the error that points into the wall: |v + E - normal| > pi/2
        d = (v - normal + math.pi) % (2 * math.pi) - math.pi
        return float(ndtr((-math.pi / 2 - d) / s) + 1 - ndtr((math.pi / 2 - d) / s))

    d = (u - normal + math.pi) % (2 * math.pi) - math.pi
    lo, hi = (d, 0.0) if d < 0 else (0.0, d)     # offsets from the normal, towards u
    if fail(normal + d) <= alpha:
        return u
    good, bad = 0.0, d
    while abs(bad - good) > zeta:
        mid = (good + bad) / 2
        if fail(normal + mid) <= alpha:
            good = mid
        else:
            bad = mid
    assert lo <= good <= hi
    return normal + good


@pytest.mark.parametrize("u", [0.0, 0.3, 1.4, 1.56, 1.5707, -1.2, -1.57, 3.0])
@pytest.mark.parametrize("stage", [1, 10, 200])
@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.3])
def test_adjust_action_closed_form_equals_bisection(u, stage, alpha):
    x1, x2 = np.array([0.0, 0.0]), np.array([1.0, 0.0])   # a floor: normal points up
    sigma = 0.01
    fast = adjust_action(u + math.pi / 2 - math.pi / 2, math.pi / 2, stage, sigma, alpha)
    slow = paper_adjust(u, x1, x2, stage, sigma, alpha)
    wrap = (fast - slow + math.pi) % (2 * math.pi) - math.pi
    # The closed form ignores the near tail (below 1e-30 here): the same to zeta-ish.
    assert abs(wrap) < 1e-9


def test_adjust_action_keeps_headings_already_safe():
    assert adjust_action(1.0, math.pi / 2, 5, 0.01, 0.1) == pytest.approx(1.0)
    # Parallel to the wall: pushed into the cone of pi/2 - s * Phi^-1(0.9) around the normal.
    out = adjust_action(0.0, math.pi / 2, 4, 0.01, 0.1)
    assert out == pytest.approx(math.pi / 2 - (math.pi / 2 - 0.02 * 1.2815515655446004))
