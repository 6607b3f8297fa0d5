"""A robot put down anywhere: the exact push-forward of the area density, and the heading error.

The references are the physics itself: robots drawn uniformly by area in C (or along its
boundary), each with its own heading error, driven by the simulator's exact ray casting.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, note, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.special import ndtri
from shapely.geometry import box

from blindloc.belief.cell import step, uniform_prior
from blindloc.belief.interior import anywhere_belief, check_initial_sigma, landing_areas
from blindloc.belief.joint import joint_prior, joint_step
from blindloc.belief.track import track
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells, discretize
from blindloc.geometry.cspace import CSpace, configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.visibility import visibility_profiles
from blindloc.sim.simulate import Simulator
from tests.strategies import worlds

SQUARE = "outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\nrobot_radius: 0.0"


def _square(epsilon: float = 0.25) -> tuple[CSpace, Cells]:
    cspace = configuration_space(parse_map(SQUARE, "square.yaml"), epsilon)
    return cspace, discretize(cspace)


def test_landing_areas_of_a_square_are_the_hand_solved_ones() -> None:
    # Heading theta in (0, pi/4) in the 4 x 4 square: a point (x, y) reaches the top wall
    # iff y + (4 - x) tan(theta) > 4. Seen back from the top wall at x the ray runs to the
    # left wall, x / cos(theta) long, and the strip it sweeps is sin(theta) wide per metre
    # of wall: density x tan(theta). Seen back from the right wall at height y it runs
    # min(4 / cos(theta), y / sin(theta)) to the left or bottom wall, times cos(theta).
    _, cells = _square()
    theta = 0.3
    areas = landing_areas(cells, [theta])[:, 0]
    top = np.isclose(cells.mid[:, 1], 4)
    right = np.isclose(cells.mid[:, 0], 4)
    x0, x1 = cells.start[top, 0], cells.end[top, 0]
    np.testing.assert_allclose(areas[top], math.tan(theta) * np.abs(x1**2 - x0**2) / 2,
                               atol=1e-12)
    y0, y1 = np.minimum(cells.start[right, 1], cells.end[right, 1]), \
        np.maximum(cells.start[right, 1], cells.end[right, 1])
    knee = 4 * math.tan(theta)

    def primitive(y: NDArray[np.float64]) -> NDArray[np.float64]:
        # The integral of min(4, y / tan(theta)) dy from 0.
        return np.where(y <= knee, y * y / (2 * math.tan(theta)), knee * 2 + 4 * (y - knee))

    np.testing.assert_allclose(areas[right], primitive(y1) - primitive(y0), atol=1e-12)
    assert areas[~(top | right)].max() == 0
    assert areas.sum() == pytest.approx(16, abs=1e-12)
    # Straight up, every cell of the top wall gets the column below it.
    up = landing_areas(cells, [math.pi / 2])[:, 0]
    np.testing.assert_allclose(up[top], 4 * cells.length[top], atol=1e-12)


def test_a_start_region_counts_only_the_area_inside_it() -> None:
    _, cells = _square()
    region = box(1.0, 1.0, 2.0, 3.0)
    up = landing_areas(cells, [math.pi / 2], region)[:, 0]
    # Straight up from the 1 x 2 box: the top wall's cells over x in [1, 2], 2 m deep.
    top = np.isclose(cells.mid[:, 1], 4)
    over = np.clip(np.minimum(np.maximum(cells.start[:, 0], cells.end[:, 0]), 2)
                   - np.maximum(np.minimum(cells.start[:, 0], cells.end[:, 0]), 1), 0, None)
    np.testing.assert_allclose(up[top], 2 * over[top], atol=1e-12)
    assert up.sum() == pytest.approx(2, abs=1e-12)
    slanted = landing_areas(cells, [0.4, 2.0, -2.7], region)
    np.testing.assert_allclose(slanted.sum(axis=0), 2, atol=1e-12)


def _cell_of(cells: Cells, q: NDArray[np.float64], edge: NDArray[np.int64],
             sim: Simulator) -> NDArray[np.int64]:
    """The cell each robot on edge ``edge`` at ``q`` stands on."""
    first = cells.edge_first[edge]
    n = cells.edge_first[edge + 1] - first
    t = np.hypot(*(q - sim.a[edge]).T) / sim.length[edge]
    return np.asarray(first + np.clip(np.floor(t * n).astype(np.int64), 0, n - 1))


def _family_z(cells: int) -> float:
    """|z| that one of ``cells`` independent cells exceeds by chance once in 1,000 maps."""
    return float(ndtri(1 - 0.001 / (2 * cells)))


def _landings(cspace: CSpace, cells: Cells, heading: float, spread: float, n: int,
              seed: int, region: object = None) -> NDArray[np.float64]:
    sim = Simulator(cspace)
    rng = np.random.default_rng(seed)
    q, edge = sim.area_starts(n, rng, region)  # type: ignore[arg-type]
    moved = sim.drive(q, edge, heading + spread * rng.standard_normal(n))
    assert moved.all()   # from the interior every drive reaches a wall
    return np.bincount(_cell_of(cells, q, edge, sim), minlength=len(cells)) / n


# The same maps every run (derandomized): a statistical bound that holds on a fixed set of
# maps and robots cannot fail by chance on the next CI run.
@settings(max_examples=15, deadline=None, derandomize=True)
@given(world=worlds(max_cells=40), data=st.data())
def test_push_forward_matches_robots_put_down_anywhere(world, data):  # type: ignore[no-untyped-def]
    # Within 3 standard errors per cell, counted for the family: with 40 to 60 cells a
    # single cell beyond 3 standard errors is expected in one map of ten by chance alone,
    # so the bound is the one a cell exceeds once in 1,000 maps (about 4.1 sigma).
    cspace, cells = world
    heading = data.draw(st.floats(-math.pi, math.pi))
    sigma = data.draw(st.sampled_from([0.01, 0.1]))
    initial = data.draw(st.sampled_from([0.0, 0.05]))
    p = anywhere_belief(cells, heading, sigma, initial, stages=5).marginal()
    assert p.sum() == pytest.approx(1, abs=1e-12) and p.min() >= 0
    n = 200_000
    f = _landings(cspace, cells, heading, math.hypot(sigma, initial), n, seed=3)
    se = np.sqrt(np.maximum(p * (1 - p), 1 / n) / n)
    z = np.abs(f - p) / se
    worst = int(np.argmax(z))
    note(f"cell {worst} of {len(cells)}: {f[worst]:.6g} landed, {p[worst]:.6g} predicted, "
         f"{cells.length[worst]:.4g} m long, from {cells.start[worst]} to {cells.end[worst]}")
    assert z[worst] <= _family_z(len(cells))


def test_push_forward_within_a_region_matches_robots_put_down_there() -> None:
    cspace, cells = _square(0.125)
    region = box(0.5, 2.5, 1.5, 3.5)
    p = anywhere_belief(cells, 2.2, 0.05, region=region).marginal()
    n = 200_000
    f = _landings(cspace, cells, 2.2, 0.05, n, seed=5, region=region)
    se = np.sqrt(np.maximum(p * (1 - p), 1 / n) / n)
    assert np.max(np.abs(f - p) / se) <= _family_z(len(cells))
    # The robots left of the box never reach the right wall: none land on it.
    assert p[np.isclose(cells.mid[:, 0], 4)].sum() == 0


def test_heading_quadrature_converges() -> None:
    # The push-forward is exact per heading; only the heading error is integrated
    # numerically. Finer bins must not move it.
    _, cells = _square(0.125)
    coarse = anywhere_belief(cells, 0.7, 0.02, 0.05).marginal()
    fine = anywhere_belief(cells, 0.7, 0.02, 0.05, bins_per_sigma=8).marginal()
    assert np.abs(coarse - fine).sum() < 1e-6


def _robots(cspace: CSpace, cells: Cells, headings: list[float], sigma: float,
            initial: float, n: int, seed: int, anywhere: bool) -> NDArray[np.float64]:
    """Final cells of n robots of the physics: accumulated error plus an initial one."""
    sim = Simulator(cspace)
    rng = np.random.default_rng(seed)
    q, edge = sim.area_starts(n, rng) if anywhere else sim.uniform_starts(n, rng)
    error = initial * rng.standard_normal(n)
    for u in headings:
        error = error + sigma * rng.standard_normal(n)
        sim.drive(q, edge, u + error)
    return np.bincount(_cell_of(cells, q, edge, sim), minlength=len(cells)) / n


@pytest.mark.parametrize("anywhere", [False, True], ids=["boundary", "anywhere"])
def test_the_initial_heading_error_in_both_models_matches_robots(anywhere: bool) -> None:
    # One stage: both models are exact for it (up to the joint model's bins and the
    # midpoint of each cell), so each must match the robots' histogram. The belief must
    # also differ from the one that ignores the initial error, or the test proves nothing.
    cspace, cells = _square(0.125)
    profiles = visibility_profiles(cspace, cells)
    headings = [2.6] if anywhere else [0.9, 2.6]
    sigma, initial, n = 0.02, 0.15, 400_000
    robots = _robots(cspace, cells, headings, sigma, initial, n, seed=2, anywhere=anywhere)
    start = "anywhere" if anywhere else "boundary"
    joint = track(uniform_prior(cells), profiles, headings, sigma, "joint", start=start,
                  initial_sigma=initial, cells=cells)[-1]
    blind = track(uniform_prior(cells), profiles, headings, sigma, "joint", start=start,
                  cells=cells)[-1]
    tv = 0.5 * np.abs(joint - robots).sum()
    assert tv < 0.01
    assert 0.5 * np.abs(blind - robots).sum() > 3 * tv
    if anywhere:
        paper = track(uniform_prior(cells), profiles, headings, sigma, "paper",
                      start=start, initial_sigma=initial, cells=cells)[-1]
        assert 0.5 * np.abs(paper - robots).sum() < 0.01


def test_the_paper_model_adds_the_initial_variance() -> None:
    cspace, cells = _square(0.25)
    profiles = visibility_profiles(cspace, cells)
    p = uniform_prior(cells)
    # Stage 3 with an initial sigma S is stage k' = 3 + S^2 / sigma^2 without one.
    with_initial = step(p, profiles, 1.1, 3, 0.02, initial=0.04)
    np.testing.assert_allclose(with_initial, step(p, profiles, 1.1, 7, 0.02), atol=1e-13)


def test_the_joint_prior_spreads_the_initial_error_over_its_bins() -> None:
    p = np.full(4, 0.25)
    prior = joint_prior(p, 0.01, 10, initial=0.05)
    assert prior.mass.sum() == pytest.approx(1, abs=1e-12)
    e = prior.errors()
    w = prior.mass.sum(axis=0)
    assert float(w @ e) == pytest.approx(0, abs=1e-12)
    # The bins' variance is S^2 plus the uniform-within-a-bin width^2 / 12.
    assert float(w @ e**2) == pytest.approx(0.05**2 + prior.width**2 / 12, rel=0.02)
    np.testing.assert_allclose(prior.marginal(), p)


def test_a_joint_belief_from_anywhere_steps_on_like_robots() -> None:
    # Several stages, accumulated error: the joint model after a start from anywhere.
    cspace, cells = _square(0.125)
    profiles = visibility_profiles(cspace, cells)
    headings = [0.4, 2.8, -1.9, 1.2]
    sigma, n = 0.05, 200_000
    belief = anywhere_belief(cells, headings[0], sigma, 0.05, stages=len(headings))
    for k, u in enumerate(headings[1:], start=2):
        belief = joint_step(belief, profiles, u, k, sigma)
    robots = _robots(cspace, cells, headings, sigma, 0.05, n, seed=4, anywhere=True)
    assert 0.5 * np.abs(belief.marginal() - robots).sum() < 0.02


@pytest.mark.parametrize("value", [-0.01, math.nan, math.inf, 0.6])
def test_bad_initial_sigmas_are_refused(value: float) -> None:
    with pytest.raises(InputError, match="initial heading sigma"):
        check_initial_sigma(value)
