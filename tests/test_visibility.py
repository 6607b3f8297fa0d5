"""Visibility profiles against hand-computed angles, shapely visibility and brute-force rays."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings

from blindloc.geometry.cells import discretize
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.visibility import visibility_profiles
from tests.reference import all_pieces, brute_force_hits
from tests.strategies import worlds

MAPS = sorted(Path(__file__).parent.parent.glob("maps/*.yaml"))


def load(path: Path, epsilon: float = 0.05):  # type: ignore[no-untyped-def]
    cspace = configuration_space(parse_map(path.read_bytes(), str(path)), epsilon)
    cells = discretize(cspace)
    return cspace, cells, visibility_profiles(cspace, cells)


def test_square_profile_by_hand():
    cspace = configuration_space(parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]"), 0.5)
    cells = discretize(cspace)
    lo, hi, target = visibility_profiles(cspace, cells).intervals(0)
    # From (0.5, 0): the right wall's cell ends, the top wall's, then the left wall's.
    bounds = [0.0] + [np.arctan2(y, 3.5) for y in (1, 2, 3, 4)] \
        + [np.arctan2(4, x - 0.5) for x in (3, 2, 1, 0)] \
        + [np.arctan2(y, -0.5) for y in (3, 2, 1)] + [np.pi]
    np.testing.assert_allclose(lo, bounds[:-1], atol=1e-15)
    np.testing.assert_allclose(hi, bounds[1:], atol=1e-15)
    assert target.tolist() == list(range(4, 16))


@settings(max_examples=80, deadline=None)
@given(world=worlds())
def test_profiles_match_shapely_visibility(world):  # type: ignore[no-untyped-def]
    """Per source and target, the angular width of the profile equals the visible pieces'."""
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    assert profiles.check(len(cells)) is None
    pieces = all_pieces(cspace, cells)
    for i in range(len(cells)):
        lo, hi, target = profiles.intervals(i)
        fast = np.bincount(target, weights=hi - lo, minlength=len(cells))
        slow = np.zeros(len(cells))
        m = cells.mid[i]
        for j, parts in pieces[i].items():
            for p1, p2 in parts:
                a = np.arctan2(*(p1 - m)[::-1])
                b = np.arctan2(*(p2 - m)[::-1])
                slow[j] += abs((b - a + np.pi) % (2 * np.pi) - np.pi)
        np.testing.assert_allclose(fast, slow, atol=1e-9, err_msg=f"source cell {i}")
        # Every inward heading hits some cell: the profile covers the whole half-plane.
        assert (hi - lo).sum() == pytest.approx(np.pi, abs=1e-9)


@pytest.mark.parametrize("path", MAPS, ids=[p.stem for p in MAPS])
def test_shipped_profiles_are_sound(path):
    _, cells, profiles = load(path)
    assert profiles.check(len(cells)) is None
    widths = np.bincount(profiles.source, weights=profiles.hi - profiles.lo, minlength=len(cells))
    np.testing.assert_allclose(widths, np.pi, atol=1e-9)
    assert not np.any(profiles.target == profiles.source)


@pytest.mark.parametrize("name", ["two-holes", "office", "jagged"])
def test_monte_carlo_rays_land_where_the_profile_says(name):
    path = next(p for p in MAPS if p.stem == name)
    cspace, cells, profiles = load(path)
    rng = np.random.default_rng(7)
    for i in rng.choice(len(cells), size=3, replace=False):
        lo, hi, target = profiles.intervals(int(i))
        phi = profiles.normal_angle[i]
        n = 4000
        headings = phi + rng.normal(0.3, 0.5, size=n)  # some point into the wall: they stay
        truth = brute_force_hits(cspace, cells, int(i), headings)
        # Predicted frequencies from the profile: the Gaussian mass of each interval.
        from scipy.special import ndtr

        predicted = np.zeros(len(cells))
        np.add.at(predicted, target, ndtr((hi - phi - 0.3) / 0.5) - ndtr((lo - phi - 0.3) / 0.5))
        predicted[i] += 1 - predicted.sum()
        observed = np.bincount(truth, minlength=len(cells)) / n
        se = np.sqrt(predicted * (1 - predicted) / n)
        assert np.all(np.abs(observed - predicted) <= 5 * se + 2 / n), f"source {i}"
        # Pointwise: each sampled ray's cell is its interval's target.
        rel = (headings - phi + np.pi) % (2 * np.pi) - np.pi + phi
        k = np.searchsorted(hi, rel)
        inside = (k < len(hi)) & (lo[np.minimum(k, len(lo) - 1)] < rel)
        fast = np.where(inside, target[np.minimum(k, len(target) - 1)], i)
        assert np.mean(fast == truth) >= 0.999


def _widths_by_target(profiles, cells, i):  # type: ignore[no-untyped-def]
    lo, hi, target = profiles.intervals(i)
    return np.bincount(target, weights=hi - lo, minlength=len(cells))


@pytest.mark.parametrize("name", ["two-holes", "arms", "jagged", "lab"])
def test_shipped_profiles_match_shapely_visibility(name):
    # The thin corridor of two-holes, the arms' narrow mouths, the teeth of jagged: on sampled
    # cells of each shipped map, every target's angular width equals shapely's visible pieces.
    import shapely

    from tests.reference import visible_pieces

    path = next(p for p in MAPS if p.stem == name)
    cspace, cells, profiles = load(path)
    poly = cspace.polygon()
    shapely.prepare(poly)
    rng = np.random.default_rng(11)
    chosen = list(rng.choice(len(cells), size=6, replace=False))
    if name == "two-holes":   # cells on the walls of the 4 cm corridor (C's strip x 3.17..3.21)
        corridor = np.flatnonzero((cells.mid[:, 0] > 3.16) & (cells.mid[:, 0] < 3.22))
        assert len(corridor) >= 4
        chosen += list(corridor[:: max(1, len(corridor) // 6)])
    for i in chosen:
        m = cells.mid[i]
        slow = np.zeros(len(cells))
        for j, parts in visible_pieces(cspace, cells, int(i), poly).items():
            for p1, p2 in parts:
                a, b = np.arctan2(*(p1 - m)[::-1]), np.arctan2(*(p2 - m)[::-1])
                slow[j] += abs((b - a + np.pi) % (2 * np.pi) - np.pi)
        np.testing.assert_allclose(_widths_by_target(profiles, cells, int(i)), slow, atol=1e-9,
                                   err_msg=f"{name} cell {i}")


@pytest.mark.parametrize("shift", [0.0, 0.01, 0.03, 0.07, 0.13])
def test_pillar_exactly_one_diameter_from_a_wall(shift):
    # The robot just fits under the pillar: rounding must neither leave a slit whose cells
    # see nothing, nor let a drive pass through the pillar. Physics, not C, is the judge:
    # the disk's straight path to each interval's landing point keeps r from the pillar.
    import shapely
    from shapely.geometry import LineString, Polygon

    y0 = 1.0 + shift
    pillar = [[1, y0 + 0.34], [2, y0 + 0.34], [2, y0 + 1.2], [1, y0 + 1.2]]
    text = (f"robot_radius: 0.17\nouter: [[0, {y0}], [3, {y0}], [3, {y0 + 2}], [0, {y0 + 2}]]"
            f"\nholes: [{pillar}]")
    cspace = configuration_space(parse_map(text, "pillar.yaml"), 0.1)
    cells = discretize(cspace)
    profiles = visibility_profiles(cspace, cells)
    assert profiles.check(len(cells)) is None
    block = Polygon(pillar)
    near = np.flatnonzero(shapely.distance(shapely.points(cells.mid), block) < 0.5)
    for i in near:
        lo, hi, target = profiles.intervals(int(i))
        m = cells.mid[i]
        for a, b, t in zip(lo, hi, target, strict=True):
            u = (a + b) / 2
            d = np.array([np.cos(u), np.sin(u)])
            s0, e = cells.start[t], cells.end[t] - cells.start[t]
            den = d[0] * e[1] - d[1] * e[0]
            reach = ((s0 - m)[0] * e[1] - (s0 - m)[1] * e[0]) / den
            path = LineString([m, m + reach * d])
            # Arcs of C are chords, inside the true circle by at most their sagitta.
            assert path.distance(block) > 0.17 * np.cos(0.1 / 0.34) - 1e-6, (i, u, t)


def test_far_from_the_origin_profiles_are_the_same():
    # A room at (1e5, 1e5) sees, from every cell, each other cell under the same angles as
    # the same room at the origin (up to the coordinates' rounding, ~1e-11 m there).
    import re

    room = ("outer: [[0, 0], [4, 0], [4, 1], [2, 1], [2, 3], [0, 3]]\n"
            "holes: [[[0.5, 0.5], [1, 0.5], [1, 1.5], [0.5, 1.5]]]")
    shifted = re.sub(r"\[([\d.]+), ([\d.]+)\]",
                     lambda m: f"[{float(m[1]) + 1e5}, {float(m[2]) + 1e5}]", room)
    widths = []
    for text in (room, shifted):
        cspace = configuration_space(parse_map(text, "room.yaml"), 0.1)
        cells = discretize(cspace)
        profiles = visibility_profiles(cspace, cells)
        assert profiles.check(len(cells)) is None
        key = profiles.source * len(cells) + profiles.target
        widths.append(np.bincount(key, weights=profiles.hi - profiles.lo,
                                  minlength=len(cells) ** 2))
    np.testing.assert_allclose(widths[0], widths[1], atol=1e-8)
