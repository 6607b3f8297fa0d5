"""Configuration space: erosion, arcs cut to size, ring orientation, degenerate vertices."""

from __future__ import annotations

from pathlib import Path
from unittest.mock import patch

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, event, given, settings
from shapely.geometry import LinearRing, Point, Polygon

import blindloc.geometry.cspace as cspace_module
from blindloc.errors import MapError
from blindloc.geometry.cells import discretize
from blindloc.geometry.cspace import MERGE_FRACTION, configuration_space
from blindloc.geometry.maps import parse_map
from tests.strategies import near_duplicate_maps

MAPS = sorted(Path(__file__).parent.parent.glob("maps/*.yaml"))
PILLAR = """
robot_radius: 0.17
outer: [[0, 0], [5, 0], [5, 4], [0, 4]]
holes: [[[2, 1.5], [3, 1.5], [3, 2.5], [2, 2.5]]]
"""


def arc_edges(world, cspace):  # type: ignore[no-untyped-def]
    """Lengths of the edges of C whose both ends lie on a circle of radius r around a vertex."""
    centres = np.concatenate([world.outer, *world.holes])
    a, b, _ = cspace.edges()
    da = np.abs(np.linalg.norm(a[:, None] - centres[None], axis=2) - world.robot_radius) < 1e-7
    db = np.abs(np.linalg.norm(b[:, None] - centres[None], axis=2) - world.robot_radius) < 1e-7
    on_arc = np.any(da & db, axis=1)
    return np.hypot(*(b - a).T)[on_arc]


@pytest.mark.parametrize("epsilon", [0.02, 0.05, 0.1])
def test_arcs_become_segments_between_half_epsilon_and_epsilon(epsilon):
    world = parse_map(PILLAR, "pillar.yaml")
    cspace = configuration_space(world, epsilon)
    lengths = arc_edges(world, cspace)
    # Four round corners around the pillar, quarter circles of radius 0.17 cut into n equal
    # chords, n = ceil(arc / epsilon).
    n = np.ceil(0.17 * np.pi / 2 / epsilon)
    assert len(lengths) == 4 * n
    np.testing.assert_allclose(lengths, 2 * 0.17 * np.sin(np.pi / 4 / n), rtol=1e-9)
    assert lengths.max() <= epsilon + 1e-12
    assert lengths.min() >= epsilon / 2 * 0.99   # chord of an arc of at least epsilon / 2
    # No sliver cells: the cell count is what the perimeter asks for, plus a cell per edge.
    cells = discretize(cspace)
    assert len(cells) <= cells.perimeter / (2 * epsilon) + len(cells.edge_first)


@pytest.mark.parametrize("path", MAPS, ids=[p.stem for p in MAPS])
def test_shipped_cspaces_are_normalized(path):
    world = parse_map(path.read_bytes(), str(path))
    cspace = configuration_space(world, 0.05)
    poly = cspace.polygon()
    assert poly.is_valid
    assert LinearRing(cspace.rings[0]).is_ccw
    assert all(not LinearRing(h).is_ccw for h in cspace.rings[1:])
    cells = discretize(cspace)
    # The interior is on the left of every edge: a step along the inward normal is inside.
    probes = shapely.points(cells.mid + 1e-6 * cells.normal)
    assert shapely.contains(poly, probes).all()
    # No sub-millimetre slivers anywhere, and cells no longer than 2 epsilon.
    assert cells.length.min() > 1e-3
    assert cells.length.max() <= 0.1 + 1e-12
    # C is the true erosion up to the arc approximation: the sagitta of an epsilon-long chord.
    sagitta = world.robot_radius * (1 - np.cos(0.05 / world.robot_radius / 2)) \
        if world.robot_radius else 0.0
    exact = world.polygon().buffer(-world.robot_radius, quad_segs=256) if world.robot_radius \
        else world.polygon()
    assert poly.hausdorff_distance(exact) < sagitta + 1e-4
    assert abs(poly.area - exact.area) < 1e-3 * exact.area


def test_collinear_and_duplicate_vertices_are_removed():
    world = parse_map("outer: [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [0, 2], [0, 1]]")
    cspace = configuration_space(world, 0.1)
    assert len(cspace.rings[0]) == 4
    assert {tuple(p) for p in cspace.rings[0].tolist()} == {(0, 0), (2, 0), (2, 2), (0, 2)}


def test_point_robot_keeps_the_map():
    world = parse_map("outer: [[0, 0], [0, 3], [3, 3], [3, 0]]\n"
                      "holes: [[[1, 1], [2, 1], [1.5, 2]]]")
    cspace = configuration_space(world, 0.1)
    assert cspace.polygon().equals(world.polygon())
    assert LinearRing(cspace.rings[0]).is_ccw and not LinearRing(cspace.rings[1]).is_ccw


def test_erosion_that_splits_the_room_names_the_pieces():
    dumbbell = ("robot_radius: 0.2\nouter: [[0, 0], [2, 0], [2, 0.9], [3, 0.9], [3, 0], [5, 0],"
                " [5, 2], [3, 2], [3, 1.2], [2, 1.2], [2, 2], [0, 2]]")
    with pytest.raises(MapError, match=r"2 pieces.*#0 area [\d.]+ m\^2.*#1 area"):
        configuration_space(parse_map(dumbbell, "dumbbell.yaml"), 0.05)


def test_radius_that_leaves_nothing():
    with pytest.raises(MapError, match="no free space"):
        configuration_space(parse_map("robot_radius: 1\nouter: [[0, 0], [1, 0], [1, 1]]"), 0.05)


def test_tiny_arc_becomes_a_mitre_not_a_sliver():
    # A nearly straight corner (a 2-degree bend) gives an arc much shorter than epsilon / 2.
    bend = np.deg2rad(2)
    outer = [[0, 0], [3, 0], [3 + 3 * np.cos(bend), 3 * np.sin(bend)], [6, 3], [0, 3]]
    text = "robot_radius: 0.17\nouter: " + str([[float(x), float(y)] for x, y in outer])
    world = parse_map(text, "bend.yaml")
    cspace = configuration_space(world, 0.05)
    edges = np.hypot(*np.diff(np.vstack([cspace.rings[0], cspace.rings[0][:1]]), axis=0).T)
    assert edges.min() > 0.5
    assert Point(3, 0.17).distance(cspace.polygon().boundary) < 1e-3


@pytest.mark.parametrize("epsilon", [0.01, 0.03, 0.05])
@pytest.mark.parametrize("path", MAPS, ids=[p.stem for p in MAPS])
def test_no_sliver_cells_at_any_epsilon(path, epsilon):
    # Where arcs meet arcs or walls no partial chord may survive as a millimetre cell.
    cells = discretize(configuration_space(parse_map(path.read_bytes(), str(path)), epsilon))
    assert cells.length.min() >= 0.4 * epsilon


def test_too_many_cells_is_refused():
    from blindloc.errors import InputError

    cspace = configuration_space(parse_map("outer: [[0, 0], [2000, 0], [2000, 2000]]"), 1e-3)
    with pytest.raises(InputError, match="raise --epsilon"):
        discretize(cspace)


def edge_lengths(cspace):  # type: ignore[no-untyped-def]
    a, b, _ = cspace.edges()
    return np.hypot(*(b - a).T)


# A shaken outline is often no valid polygon, and rejected: that filtering is the design.
@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.filter_too_much])
@given(case=near_duplicate_maps())
def test_near_duplicate_vertices_are_merged(case):  # type: ignore[no-untyped-def]
    world, epsilon = case
    tol = MERGE_FRACTION * epsilon
    try:
        with patch.object(cspace_module, "MERGE_FRACTION", 0.0):
            raw = configuration_space(world, epsilon)
        cspace = configuration_space(world, epsilon)
    except MapError:
        assume(False)   # the erosion split the room: nothing to merge
        raise
    event("had edges to merge" if edge_lengths(raw).min() < tol else "had none")
    poly, before = cspace.polygon(), raw.polygon()
    assert poly.is_valid
    assert LinearRing(cspace.rings[0]).is_ccw
    assert all(not LinearRing(h).is_ccw for h in cspace.rings[1:])
    # Every hole is still there, each still where it was, and no edge (no cell) is short.
    assert len(cspace.rings) == len(raw.rings)
    for ring, old in zip(cspace.rings[1:], raw.rings[1:], strict=True):
        assert Polygon(ring).hausdorff_distance(Polygon(old)) <= tol
    assert edge_lengths(cspace).min() >= tol
    assert discretize(cspace).length.min() >= tol
    # The boundary moved by less than the tolerance, so the area by less than that strip.
    assert poly.hausdorff_distance(before) <= tol
    assert abs(poly.area - before.area) <= tol * before.length


# A square whose corner (4, 0) is cut by a 4 mm chamfer, shorter than epsilon / 20 = 5 mm.
# A thin triangular hole reaches to half a millimetre of the east wall, inside the sliver that
# merging the chamfer into its midpoint, or into its south end, would cut off: those merges
# would cross the hole. Merging it into its north end moves only the south wall.
CHAMFER = """
outer: [[0, 0], [3.9972, 0], [4, 0.0028], [4, 4], [0, 4]]
holes: [[[3.9995, 0.5], [3.5, 0.4], [3.5, 0.6]]{south}]
"""
SOUTH_HOLE = ", [[3.0, 0.0005], [2.9, 0.5], [3.1, 0.5]]"


def test_a_merge_that_would_cross_a_hole_is_done_another_way():
    world = parse_map(CHAMFER.format(south=""), "chamfer.yaml")
    # The merges the hole rules out: C would cross it.
    for q in [(3.9986, 0.0014), (3.9972, 0)]:
        naive = Polygon([(0, 0), q, (4, 4), (0, 4)], [world.holes[0]])
        assert not naive.is_valid
    cspace = configuration_space(world, 0.1)
    assert cspace.polygon().is_valid and len(cspace.rings) == 2
    assert {tuple(p) for p in cspace.rings[0].tolist()} == {(0, 0), (4, 0.0028), (4, 4),
                                                            (0, 4)}
    assert np.array_equal(cspace.rings[1], world.holes[0])
    assert edge_lengths(cspace).min() >= 0.005


def test_a_merge_every_way_of_which_crosses_a_hole_is_skipped():
    # A second hole, half a millimetre from the south wall, rules out the north end too.
    world = parse_map(CHAMFER.format(south=SOUTH_HOLE), "chamfer.yaml")
    cspace = configuration_space(world, 0.1)
    assert cspace.polygon().is_valid and len(cspace.rings) == 3
    assert np.array_equal(cspace.rings[0], world.outer)
    assert cspace.polygon().equals(world.polygon())


def test_a_merge_may_not_sweep_a_hole_out_of_c():
    # As above at epsilon 1 (tolerance 5 cm), with a 4 cm chamfer and a hole that lies wholly
    # in the slivers the midpoint or the south end would cut off: no edge would cross it.
    text = ("outer: [[0, 0], [3.97, 0], [4, 0.03], [4, 4], [0, 4]]\n"
            "holes: [[[3.995, 0.25], [3.99, 0.3], [3.995, 0.35]]]")
    world = parse_map(text, "sliver.yaml")
    hole = Polygon(world.holes[0])
    for q in [(3.985, 0.015), (3.97, 0)]:
        assert not Polygon([(0, 0), q, (4, 4), (0, 4)]).contains(hole)
    cspace = configuration_space(world, 1.0)
    assert len(cspace.rings) == 2 and cspace.polygon().is_valid
    assert Polygon(cspace.rings[0]).contains(hole)
    assert {tuple(p) for p in cspace.rings[0].tolist()} == {(0, 0), (4, 0.03), (4, 4), (0, 4)}
