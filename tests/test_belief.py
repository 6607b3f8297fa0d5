"""The fast belief step against the literal Algorithm 1, and its invariants."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import ndtr

from blindloc.belief.cell import entropy, peak, point_prior, region_prior, step, uniform_prior
from blindloc.errors import InputError
from blindloc.geometry.cells import discretize
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.visibility import visibility_profiles
from tests.reference import all_pieces, literal_step
from tests.strategies import worlds

SQUARE = "outer: [[0, 0], [4, 0], [4, 4], [0, 4]]"


def square(epsilon: float = 0.5):  # type: ignore[no-untyped-def]
    cspace = configuration_space(parse_map(SQUARE, "square.yaml"), epsilon)
    cells = discretize(cspace)
    return cspace, cells, visibility_profiles(cspace, cells)


@settings(max_examples=60, deadline=None)
@given(world=worlds(), seed=st.integers(0, 2**32 - 1),
       headings=st.lists(st.floats(-4, 4, allow_nan=False), min_size=1, max_size=3),
       stage=st.integers(1, 400), sigma=st.sampled_from([0.01, 0.03, 0.1, 0.3]))
def test_fast_step_equals_literal_algorithm_1(world, seed, headings, stage, sigma):  # type: ignore[no-untyped-def]
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    pieces = all_pieces(cspace, cells)
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(len(cells)) * 0.5)
    for u in headings:
        fast = step(p, profiles, u, stage, sigma)
        slow = literal_step(cspace, cells, p, u, stage, sigma, pieces)
        np.testing.assert_allclose(fast, slow, atol=1e-9, rtol=0)
        assert abs(fast.sum() - 1.0) < 1e-12
        assert fast.min() >= 0
        p = fast


@settings(max_examples=60, deadline=None)
@given(world=worlds(max_cells=120), seed=st.integers(0, 2**32 - 1),
       u=st.floats(-np.pi, np.pi), stage=st.integers(1, 10**6),
       sigma=st.sampled_from([0.0, 1e-6, 0.01, 1.0]))
def test_mass_is_conserved(world, seed, u, stage, sigma):  # type: ignore[no-untyped-def]
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    p = np.random.default_rng(seed).dirichlet(np.ones(len(cells)))
    out = step(p, profiles, u, stage, sigma)
    assert abs(out.sum() - 1.0) < 1e-12
    assert np.all(out >= 0)
    assert np.all(p == np.random.default_rng(seed).dirichlet(np.ones(len(cells))))  # untouched


def test_square_golden_step_upward():
    # 16 cells of 1 m; a drive straight up moves each bottom cell to the top cell above it,
    # while half of each side cell's mass slides up along its wall into the corner cell.
    _, cells, profiles = square()
    p = step(uniform_prior(cells), profiles, np.pi / 2, 1, 1e-3)
    expect = np.zeros(16)
    expect[[8, 11]] = 1 / 16 + 1 / 16 + 4 / 32   # corner cells: own + below + side halves
    expect[[9, 10]] = 1 / 16 + 1 / 16
    expect[4:8] = expect[12:16] = 1 / 32
    np.testing.assert_allclose(p, expect, atol=1e-12)


def test_square_golden_partial_visibility():
    # From the bottom-left cell's midpoint (0.5, 0), heading straight up: the top cell above
    # ([0, 1] on the top wall) is seen between the corner directions computed by hand.
    _, cells, profiles = square()
    s = 0.2
    p = np.zeros(16)
    p[0] = 1
    out = step(p, profiles, np.pi / 2, 1, s)
    lo, hi = np.arctan2(4, 0.5), np.arctan2(4, -0.5)
    expect = ndtr((hi - np.pi / 2) / s) - ndtr((lo - np.pi / 2) / s)
    assert out[11] == pytest.approx(expect, abs=1e-13)
    # What points into the robot's own wall stays: the tails beyond 0 and pi.
    stay = ndtr((0 - np.pi / 2) / s) + 1 - ndtr((np.pi - np.pi / 2) / s)
    assert out[0] == pytest.approx(stay, abs=1e-13)


def test_step_moves_mass_where_physics_says():
    # A point mass on the left wall driven east lands on the right wall at the same height.
    _, cells, profiles = square()
    p = point_prior(cells, (0.0, 2.5))
    out = step(p, profiles, 0.0, 1, 0.01)
    i, mass = peak(out)
    assert cells.mid[i].tolist() == [4.0, 2.5]
    assert mass > 0.999


def test_uniform_prior_is_length_over_perimeter():
    cspace = configuration_space(parse_map("outer: [[0, 0], [3, 0], [3, 1], [0, 1]]"), 0.4)
    cells = discretize(cspace)
    p = uniform_prior(cells)
    np.testing.assert_allclose(p, cells.length / 8.0)
    assert cells.length.min() < cells.length.max()  # unequal cells, so the test means something


def test_region_prior_puts_mass_inside_the_region_only():
    from shapely.geometry import box

    _, cells, _ = square()
    p = region_prior(cells, box(0.5, -0.1, 1.25, 0.1))   # bottom wall, x in [0.5, 1.25]
    np.testing.assert_allclose(p[:4], [2 / 3, 1 / 3, 0, 0], atol=1e-12)
    assert p[4:].sum() == 0
    with pytest.raises(InputError, match="start region"):
        region_prior(cells, box(1, 1, 2, 2))


def test_entropy_true_and_paper():
    _, cells, _ = square(0.25)   # 32 cells of 0.5 m
    p = uniform_prior(cells)
    # Uniform over a 16 m boundary: h = log(16) for the true differential entropy, while the
    # paper's eq. (6) weighs -P log P by the cell length: 0.5 * log(32).
    assert entropy(p, cells) == pytest.approx(np.log(16.0), abs=1e-12)
    assert entropy(p, cells, "paper") == pytest.approx(0.5 * np.log(32.0), abs=1e-12)
    q = np.zeros(32)
    q[3] = 1
    assert entropy(q, cells) == pytest.approx(np.log(0.5), abs=1e-12)  # a 0.5 m uniform density
    assert entropy(q, cells, "paper") == 0.0
    with pytest.raises(InputError):
        entropy(p, cells, "shannon")  # type: ignore[arg-type]


def test_peak_breaks_ties_by_lowest_index():
    assert peak(np.array([0.25, 0.5, 0.25, 0.5])) == (1, 0.5)


def test_stage_must_be_positive():
    _, cells, profiles = square()
    with pytest.raises(InputError, match="stage"):
        step(uniform_prior(cells), profiles, 0.0, 0, 0.01)


def test_kernel_normal_cdf_matches_scipy():
    from blindloc._kernels import normal_cdf

    x = np.concatenate([np.linspace(-12, 12, 200001), np.random.default_rng(3).normal(0, 4, 10**5),
                        [-9.0, 9.0, -np.inf, np.inf, 0.0]])
    np.testing.assert_allclose(normal_cdf(x), ndtr(x), rtol=0, atol=1e-15)


@pytest.mark.parametrize("stage", [1, 10, 2000, 10**5])
def test_window_and_full_paths_agree(stage):
    # Small s takes the windowed kernel, large s the full wrapped-normal path; both must match
    # the literal algorithm, so compare them across the switch-over on one map.
    cspace, cells, profiles = square(0.25)
    from tests.reference import literal_step

    p = np.random.default_rng(stage).dirichlet(np.ones(len(cells)))
    fast = step(p, profiles, 0.7, stage, 0.01)
    slow = literal_step(cspace, cells, p, 0.7, stage, 0.01)
    np.testing.assert_allclose(fast, slow, atol=1e-10, rtol=0)


@pytest.mark.parametrize("sigma", [0.5, 4.0])
def test_huge_heading_spread_is_the_wrapped_normal(sigma):
    # s = sigma * sqrt(k) of 8.5 and 40 rad: the uniform closed form, checked against the
    # literal algorithm's own wrapped normal.
    cspace, cells, profiles = square(0.25)
    p = np.random.default_rng(5).dirichlet(np.ones(len(cells)))
    fast = step(p, profiles, 1.1, 289 if sigma == 0.5 else 100, sigma)
    slow = literal_step(cspace, cells, p, 1.1, 289 if sigma == 0.5 else 100, sigma)
    np.testing.assert_allclose(fast, slow, atol=1e-12, rtol=0)


@pytest.mark.parametrize("sigma", [float("nan"), float("inf"), -0.1])
def test_sigma_must_be_finite_and_non_negative(sigma):
    _, cells, profiles = square()
    with pytest.raises(InputError, match="sigma"):
        step(uniform_prior(cells), profiles, 0.0, 1, sigma)


@pytest.mark.parametrize(("name", "cell", "u", "stage"), [
    ("two-holes", 40, 1.2, 9), ("office", 500, -2.0, 30), ("jagged", 100, 0.4, 4)])
def test_step_matches_monte_carlo_physics(name, cell, u, stage):
    # A robot on one cell, rotated to u with the accumulated error of stage k, drives until
    # it bumps: the step's distribution is the histogram of brute-force shapely rays.
    from pathlib import Path

    from blindloc.geometry.visibility import visibility_profiles
    from tests.reference import brute_force_hits

    path = Path(__file__).parent.parent / "maps" / f"{name}.yaml"
    cspace = configuration_space(parse_map(path.read_bytes(), str(path)), 0.05)
    cells = discretize(cspace)
    profiles = visibility_profiles(cspace, cells)
    sigma = 0.05
    p = np.zeros(len(cells))
    p[cell] = 1.0
    predicted = step(p, profiles, u, stage, sigma)
    rng = np.random.default_rng(stage)
    n = 6000
    headings = u + rng.normal(0, sigma * np.sqrt(stage), n)
    observed = np.bincount(brute_force_hits(cspace, cells, cell, headings),
                           minlength=len(cells)) / n
    se = np.sqrt(predicted * (1 - predicted) / n)
    assert np.all(np.abs(observed - predicted) <= 5 * se + 2 / n)
    assert predicted.max() < 0.999   # the case spreads over several cells
