"""Triangular expansion: its triangulation, its edges against shapely, profiles with and without."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings

from blindloc.geometry import expansion, visibility
from blindloc.geometry.cells import Cells, discretize
from blindloc.geometry.cspace import CSpace, configuration_space
from blindloc.geometry.expansion import seen_edges, triangulate
from blindloc.geometry.maps import parse_map
from blindloc.geometry.visibility import MIN_WIDTH, _profiles, visibility_profiles
from blindloc.world import load
from tests.reference import all_pieces
from tests.strategies import worlds

ROOT = Path(__file__).resolve().parent.parent
MAPS = [*sorted(ROOT.glob("maps/*.yaml")), ROOT / "maps" / "turtlebot3-world" / "map.yaml"]
IDS = [p.parent.name if p.name == "map.yaml" else p.stem for p in MAPS]


def built(path: Path):  # type: ignore[no-untyped-def]
    w = load(path, 0.05, cache=False)
    return w.cspace, w.cells


def angle(m, p1, p2) -> float:  # type: ignore[no-untyped-def]
    """The angle segment p1 p2 takes seen from m."""
    a, b = np.arctan2(*(p1 - m)[::-1]), np.arctan2(*(p2 - m)[::-1])
    return float(abs((b - a + np.pi) % (2 * np.pi) - np.pi))


def assert_same_profiles(fast, slow) -> None:  # type: ignore[no-untyped-def]
    """The same intervals and targets, bounds within 1e-12 rad; slivers may differ.

    A sliver (under 1e-11 rad) is a ray that grazes a vertex within rounding, where which
    edge it meets first is a matter of the last bit: each way of asking may answer another.
    """
    def wide(p):  # type: ignore[no-untyped-def]
        keep = p.hi - p.lo > 1e-11
        return p.source[keep], p.target[keep], p.lo[keep], p.hi[keep]

    for x, y in zip(wide(fast)[:2], wide(slow)[:2], strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(wide(fast)[2:], wide(slow)[2:], strict=True):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
    m = len(fast)
    width = [np.bincount(p.source * m + p.target, weights=p.hi - p.lo, minlength=m * m)
             for p in (fast, slow)]
    np.testing.assert_allclose(width[0], width[1], rtol=0, atol=1e-11)


@pytest.mark.parametrize("path", MAPS, ids=IDS)
def test_triangulation_is_of_c_with_each_edge_once(path):
    cspace, _ = built(path)
    tri = triangulate(cspace)
    assert tri is not None
    a, b, _ = cspace.edges()
    # Counter-clockwise triangles that tile C: their areas add up to its area.
    d1, d2 = tri.xy[:, 1] - tri.xy[:, 0], tri.xy[:, 2] - tri.xy[:, 0]
    area = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / 2
    assert np.all(area > 0)
    assert area.sum() == pytest.approx(cspace.polygon().area, rel=1e-12)
    # Each edge of C is the side the triangulation says, in C's direction.
    t, k = tri.edge_triangle, tri.edge_side
    np.testing.assert_array_equal(tri.xy[t, k], a)
    np.testing.assert_array_equal(tri.xy[t, (k + 1) % 3], b)
    np.testing.assert_array_equal(tri.edge[t, k], np.arange(len(a)))
    assert np.count_nonzero(tri.edge >= 0) == len(a)
    # Inner sides are shared: walking across and back returns, the same two corners reversed.
    inner = tri.across >= 0
    assert np.array_equal(inner, tri.edge < 0)
    tt, kk = np.nonzero(inner)
    u, v = tri.across[tt, kk], tri.across_side[tt, kk]
    np.testing.assert_array_equal(tri.across[u, v], tt)
    np.testing.assert_array_equal(tri.across_side[u, v], kk)
    np.testing.assert_array_equal(tri.xy[u, v], tri.xy[tt, (kk + 1) % 3])


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(world=worlds())
def test_seen_edges_hold_every_edge_shapely_sees(world):  # type: ignore[no-untyped-def]
    """Every cell the literal reference finds visible lies on an edge the expansion returns."""
    cspace, cells = world
    tri = triangulate(cspace)
    assert tri is not None
    pieces = all_pieces(cspace, cells)
    for i in range(len(cells)):
        near = seen_edges(tri, cells.mid[i], float(cells.normal_angle[i]), int(cells.edge[i]))
        assert np.all(np.diff(near) > 0) and int(cells.edge[i]) not in near
        # Pieces seen edge-on (along the source's own wall, say) take no heading: skip them.
        visible = {int(cells.edge[j]) for j, parts in pieces[i].items()
                   if sum(angle(cells.mid[i], p1, p2) for p1, p2 in parts) > MIN_WIDTH}
        assert visible <= set(near.tolist()), f"source cell {i}"


def walked(cspace, cells):  # type: ignore[no-untyped-def]
    """Profiles among the edges the walk hands each source, whatever the map's size."""
    tri = triangulate(cspace)
    assert tri is not None
    return _profiles(cspace, cells, tri)


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(world=worlds(max_cells=120))
def test_profiles_among_seen_edges_equal_those_among_all(world):  # type: ignore[no-untyped-def]
    cspace, cells = world
    assert_same_profiles(walked(cspace, cells), _profiles(cspace, cells, None))


def the_default_against_the_other_way(cspace: CSpace, cells: Cells,
                                      monkeypatch: pytest.MonkeyPatch) -> bool:
    """Check visibility_profiles against the way it did not take; return whether it walked.

    A spy on the triangulation tells which way the default went: the walk when it asked for
    one and got it, every edge otherwise.
    """
    got: list[object] = []
    real = visibility.triangulate

    def spy(c):  # type: ignore[no-untyped-def]
        got.append(real(c))
        return got[-1]

    monkeypatch.setattr(visibility, "triangulate", spy)
    default = visibility_profiles(cspace, cells)
    walks = bool(got) and got[0] is not None
    assert walks == (len(cspace.edges()[0]) >= visibility.EXPANSION_EDGES)
    other = _profiles(cspace, cells, None) if walks else walked(cspace, cells)
    assert_same_profiles(default, other)
    return walks


@pytest.mark.parametrize("path", MAPS, ids=IDS)
def test_shipped_profiles_among_seen_edges_equal_those_among_all(path, monkeypatch):
    # A bound may move by rounding where an unseen vertex lay within 1e-12 rad of it
    # (two-holes: one bound, by 2e-15 rad). Every shipped map has fewer than
    # EXPANSION_EDGES edges of C (turtlebot3 415), so here the default tests every edge
    # and the walk is the other side.
    cspace, cells = built(path)
    the_default_against_the_other_way(cspace, cells, monkeypatch)


#: Pixel rows and columns of the Willow Garage grid kept: 10 m x 10 m of open floor along a
#: glass wall the laser saw through in spikes, with furniture that leaves holes in C.
WILLOW_CROP = (slice(340, 440), slice(320, 420))


def test_a_willow_garage_crop_walks_and_its_profiles_equal_those_among_all(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The shipped maps stay below EXPANSION_EDGES; a piece of a real building above it is
    # where the default walks, and where a walk that loses an edge on a cluttered map
    # would show.
    from PIL import Image

    source = ROOT / "maps" / "willow-garage"
    with Image.open(source / "map.pgm") as img:
        Image.fromarray(np.asarray(img)[WILLOW_CROP]).save(tmp_path / "map.pgm")
    (tmp_path / "map.yaml").write_text((source / "map.yaml").read_text())
    cspace, cells = built(tmp_path / "map.yaml")
    assert len(cspace.edges()[0]) >= 1.2 * visibility.EXPANSION_EDGES
    assert len(cspace.rings) > 3
    assert the_default_against_the_other_way(cspace, cells, monkeypatch)


def test_a_source_sees_few_of_a_large_maps_edges():
    # Output-sensitive by construction, checked by counting, not timing: a source of the
    # turtlebot3 world is handed a small part of C's edges.
    cspace, cells = built(MAPS[-1])
    tri = triangulate(cspace)
    assert tri is not None
    counts = [len(seen_edges(tri, cells.mid[i], float(cells.normal_angle[i]),
                             int(cells.edge[i]))) for i in range(0, len(cells), 7)]
    assert np.mean(counts) < len(cspace.edges()[0]) / 4


def test_a_triangulation_that_misses_an_edge_falls_back_to_every_edge(monkeypatch):
    room = ("outer: [[0, 0], [4, 0], [4, 1], [2, 1], [2, 3], [0, 3]]\n"
            "holes: [[[0.5, 0.5], [1, 0.5], [1, 1.5], [0.5, 1.5]]]")
    cspace = configuration_space(parse_map(room, "room.yaml"), 0.1)
    cells = discretize(cspace)
    whole = shapely.constrained_delaunay_triangles(cspace.polygon())
    expected = _profiles(cspace, cells, None)
    assert_same_profiles(walked(cspace, cells), expected)
    # One triangle short: C is not covered and an edge of C is no side.
    short = shapely.GeometryCollection(list(shapely.get_parts(whole))[1:])
    monkeypatch.setattr(expansion.shapely, "constrained_delaunay_triangles", lambda _: short)
    assert triangulate(cspace) is None
    monkeypatch.setattr(visibility, "EXPANSION_EDGES", 0)
    assert_same_profiles(visibility_profiles(cspace, cells), expected)


def test_a_walk_past_its_step_cap_returns_every_edge(monkeypatch):
    cspace, cells = built(MAPS[0])
    tri = triangulate(cspace)
    assert tri is not None
    real = expansion._expand
    monkeypatch.setattr(expansion, "_expand", lambda *args: real(*args[:-1], 1))
    near = seen_edges(tri, cells.mid[0], float(cells.normal_angle[0]), int(cells.edge[0]))
    everything = np.arange(len(cspace.edges()[0]))
    np.testing.assert_array_equal(near, everything[everything != cells.edge[0]])
    assert_same_profiles(_profiles(cspace, cells, tri), _profiles(cspace, cells, None))


def test_a_large_c_walks_and_a_small_one_tests_every_edge(monkeypatch):
    cspace, cells = built(MAPS[0])
    calls: list[int] = []
    real = visibility.triangulate

    def spy(c):  # type: ignore[no-untyped-def]
        calls.append(1)
        return real(c)

    monkeypatch.setattr(visibility, "triangulate", spy)
    small = visibility_profiles(cspace, cells)
    assert calls == []
    monkeypatch.setattr(visibility, "EXPANSION_EDGES", len(cspace.edges()[0]))
    assert_same_profiles(visibility_profiles(cspace, cells), small)
    assert calls == [1]
