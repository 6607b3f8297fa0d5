"""The closed loop's compiled inner loops against their references written out.

Diffusion, the traced rays of a drive, the drive-time density, the lookahead's merged rays
and its scores: each fast path against the slow form of what it computes, on random maps and
random beliefs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blindloc._clock_kernels import merge_rays, outcome_scores, timed_beliefs
from blindloc.belief.clock import DriveClock, diffuse
from blindloc.belief.joint import JointBelief, _kernel
from blindloc.belief.rays import entries, pieces
from blindloc.geometry.visibility import visibility_profiles
from blindloc.planning.mixture import Mixture
from tests.reference import literal_rays, mixture_density, plain_scores, shifted_sum
from tests.strategies import worlds


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 6), st.integers(4, 90), st.booleans(), st.booleans(),
       st.floats(0.001, 0.2), st.integers(0, 2**32 - 1))
def test_diffusion_is_the_sum_of_the_masses_shifted_by_every_tap(
        cells: int, bins: int, circular: bool, exact: bool, sigma: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    nb = bins if circular else int(rng.integers(1, bins + 1))
    first = 0 if circular else int(rng.integers(0, bins - nb + 1))
    mass = rng.random((cells, nb)) * (rng.random((cells, nb)) < 0.4)
    width = float(rng.uniform(0.002, 0.05))
    belief = JointBelief(mass=mass, width=width, centre=bins // 2, circular=circular,
                         first=first, bins=bins, exact_zero=exact)
    got, lo = diffuse(belief, sigma)
    kernel = _kernel(sigma, width, exact)
    reach = (len(kernel) - 1) // 2
    want_lo = 0 if circular else max(first - reach, 0)
    hi = bins - 1 if circular else min(first + nb - 1 + reach, bins - 1)
    want = shifted_sum(mass, first, want_lo, hi, bins, circular, kernel)
    want[want < 1e-12] = 0.0
    assert lo == want_lo
    np.testing.assert_array_equal(got, want)
    # Nothing is lost: the mass is only moved.
    assert got.sum() == pytest.approx(want.sum())


def _by_ray(rays: list[tuple[int, int, int, float, float, float]]
            ) -> dict[tuple[int, int, int], tuple[float, float, float]]:
    """Per (source, target, bin): the weight, its mean length and its mean within."""
    out: dict[tuple[int, int, int], list[float]] = {}
    for s, t, b, w, d, a in rays:
        acc = out.setdefault((s, t, b), [0.0, 0.0, 0.0])
        acc[0] += w
        acc[1] += w * d
        acc[2] += w * a
    return {k: (w, d / w if w > 0 else 0.0, a / w if w > 0 else 0.0)
            for k, (w, d, a) in out.items()}


def _random_mass(world, data, most_bins):  # type: ignore[no-untyped-def]
    """A random map's cells and profiles, a seed, and a sparse mass over up to so many bins."""
    cspace, cells = world
    seed = data.draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed + 1)
    nb = int(rng.integers(1, most_bins + 1))
    mass = rng.random((len(cells), nb)) * (rng.random((len(cells), nb)) < 0.3)
    return cells, visibility_profiles(cspace, cells), seed, mass


@settings(max_examples=25, deadline=None)
@given(world=worlds(max_cells=40), data=st.data())
def test_traced_rays_are_every_ray_written_out(world, data):  # type: ignore[no-untyped-def]
    cells, profiles, seed, mass = _random_mass(world, data, 12)
    spill = data.draw(st.booleans())
    rng = np.random.default_rng(seed)
    nb = mass.shape[1]
    width = float(rng.uniform(0.005, 0.3))
    offsets = float(rng.uniform(-math.pi, math.pi)) + (np.arange(nb) - nb // 2) * width
    p = pieces(mass, offsets, width, profiles, cells, spill)
    got = _by_ray(list(zip(p.source.tolist(), p.target.tolist(), p.column.tolist(),
                           p.weight.tolist(), p.distance.tolist(), p.within.tolist(),
                           strict=True)))
    want = _by_ray(literal_rays(mass, offsets, width, profiles, cells, spill))
    heavy = {k for k, v in want.items() if v[0] > 1e-12} | \
        {k for k, v in got.items() if v[0] > 1e-12}
    for k in heavy:
        assert k in got and k in want, k
        for x, y in zip(got[k], want[k], strict=True):
            assert x == pytest.approx(y, rel=1e-9, abs=1e-12), k
    # Every (cell, bin)'s mass is carried somewhere, and only once.
    assert p.weight.sum() == pytest.approx(mass.sum())
    # The same mass given as its entries is traced alike.
    q = pieces(entries(mass), offsets, width, profiles, cells, spill)
    np.testing.assert_array_equal(q.weight, p.weight)


@settings(max_examples=80, deadline=None)
@given(st.floats(0.05, 0.5), st.floats(0, 0.2), st.floats(0, 0.3), st.floats(0, 0.1),
       st.sampled_from([0.0, 0.015, 0.08]), st.floats(0, 6), st.floats(0, 0.3),
       st.floats(-0.5, 1.5))
def test_the_duration_density_is_its_parts_convolved(speed: float, speed_sigma: float,
                                                     latency: float, latency_sigma: float,
                                                     resolution: float, distance: float,
                                                     within: float, where: float) -> None:
    clock = DriveClock(speed=speed, speed_sigma=speed_sigma, latency=latency,
                       latency_sigma=latency_sigma, resolution=resolution)
    mean = distance / speed + latency
    spread = float(clock.spread(np.array([distance]))[0])
    # From before the earliest to past the latest duration the drive could take.
    lo = mean - within / speed - 4 * spread
    hi = mean + within / speed + resolution + 4 * spread
    t = lo + where * (hi - lo)
    got = float(clock.density(t, np.array([distance]), np.array([within]))[0])
    want = mixture_density(t, distance, within, speed, speed_sigma, latency, latency_sigma,
                           resolution)
    peak = 1 / (math.sqrt(2 * math.pi) * spread)
    # The reference's midpoint grid: exact to a small share of the normal's peak.
    assert abs(got - want) <= 2e-3 * peak + 1e-9


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 300), st.integers(1, 30), st.integers(0, 2**32 - 1))
def test_merged_rays_are_the_rays_grouped_by_cell_and_millimetre(rays: int, cells: int,
                                                                 seed: int) -> None:
    rng = np.random.default_rng(seed)
    cell = rng.integers(0, cells, rays)
    distance = np.round(rng.uniform(0, 0.02, rays), 4)
    weight, within = rng.random(rays), rng.uniform(0, 0.05, rays)
    mm = np.round(distance * 1000).astype(np.int64)
    got = merge_rays(cell, mm, weight, distance, within, cells)
    groups: dict[tuple[int, int], list[int]] = {}
    for k in range(rays):
        groups.setdefault((int(cell[k]), int(mm[k])), []).append(k)
    keys = sorted(groups)
    assert got[0].tolist() == [c for c, _ in keys]
    for g, key in enumerate(keys):
        ks = groups[key]
        w = weight[ks].sum()
        assert got[1][g] == pytest.approx(w)
        assert got[2][g] == pytest.approx((weight[ks] * distance[ks]).sum() / w)
        assert got[3][g] == pytest.approx((weight[ks] * within[ks]).sum() / w)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 60), st.integers(1, 40), st.sampled_from([0.0, 0.01]),
       st.integers(0, 2**32 - 1))
def test_the_lookahead_scores_are_those_of_the_dense_beliefs(groups: int, samples: int,
                                                             outlier: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    clock = DriveClock(outlier=outlier)
    cells = 9
    target = np.sort(rng.integers(0, cells, groups))
    weight = rng.random(groups)
    mean, var = clock.rough(rng.uniform(0, 5, groups), rng.uniform(0, 0.05, groups))
    seconds = clock.sample(rng.uniform(0, 5, samples), rng)
    length = rng.uniform(0.05, 0.1, cells)
    cut = 40.0 if outlier > 0 else math.inf
    post = timed_beliefs(target, weight, mean, var, seconds, outlier, clock.horizon, cells,
                         cut)
    top, h = outcome_scores(target, weight, mean, var, seconds, outlier, clock.horizon,
                            length, cut, True)
    np.testing.assert_allclose(top, post.max(axis=0), rtol=1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        dense = np.where(post > 0, post * np.log(post / length[:, None]), 0.0).sum(axis=0)
    np.testing.assert_allclose(h, dense, rtol=1e-9, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 5), st.floats(-40, 40), st.integers(0, 2**32 - 1))
def test_a_mixtures_entries_are_its_dense_masses(parts: int, turned: float, seed: int
                                                 ) -> None:
    # Some parts store every cell's row, some only a few cells' (a belief the clock has
    # sharpened): the entries and each spin node's are those of the dense masses added.
    rng = np.random.default_rng(seed)
    cells, width = 7, 0.01
    rows = []
    for _ in range(parts):
        nb = int(rng.integers(1, 30))
        dense = rng.random() < 0.5
        m = rng.random((cells, nb)) * (rng.random((cells, nb)) < (0.9 if dense else 0.05))
        kept = None if rng.random() < 0.5 else np.flatnonzero(rng.random(cells) < 0.5)
        if kept is not None:
            m[np.setdiff1d(np.arange(cells), kept)] = 0.0
        rows.append((float(rng.random()), m if kept is None else m[kept],
                     int(rng.integers(0, 40)), float(rng.choice([-0.1, 0.0, 0.2])), kept))
    mix = Mixture(rows, width, 60, cells, DriveClock())
    mass, errors = mix.at(turned)
    e, got_errors = mix.entries(turned)
    want = entries(mass)
    np.testing.assert_array_equal(got_errors, errors)
    np.testing.assert_array_equal(e.rows, want.rows)
    np.testing.assert_array_equal(e.cols, want.cols)
    np.testing.assert_array_equal(e.weight, want.weight)
    for w, b, held, spin_errors in mix.by_spin(turned):
        group = [(m if r is None else _dense(m, r, cells), f)
                 for _, m, f, bias, r in rows if bias == b]
        lo = min(f for _, f in group)
        total = np.zeros((cells, max(f + m.shape[1] for m, f in group) - lo))
        for m, f in group:
            total[:, f - lo:f - lo + m.shape[1]] += m
        want = entries(total)
        assert w == pytest.approx(sum(wi for wi, _, _, bias, _ in rows if bias == b))
        np.testing.assert_array_equal(held.rows, want.rows)
        np.testing.assert_array_equal(held.cols, want.cols)
        np.testing.assert_array_equal(held.weight, want.weight)
        shift = int(round(b * turned / width))
        np.testing.assert_allclose(spin_errors, (lo + shift + np.arange(total.shape[1]) - 60)
                                   * width)


def _dense(m: np.ndarray, rows: np.ndarray, cells: int) -> np.ndarray:
    out = np.zeros((cells, m.shape[1]))
    out[rows] = m
    return out


@settings(max_examples=15, deadline=None)
@given(world=worlds(max_cells=40), data=st.data())
def test_the_lookahead_picks_the_heading_the_plain_scores_rank_first(world, data):  # type: ignore[no-untyped-def]
    # The same random draws, the candidates scored by the dense formula: the compiled
    # lookahead picks the first of the best (ties aside), as the policy says.
    from blindloc.planning.lookahead import Policy, choose_from

    cells, profiles, seed, spread = _random_mass(world, data, 30)
    nb = spread.shape[1]
    spread /= max(spread.sum(), 1e-300)
    errors = (np.arange(nb) - nb // 2) * 0.01
    policy = Policy(headings=12, samples=16)
    clock = DriveClock()
    # SHORT_SHARE aside: every candidate may win.
    import blindloc.planning.lookahead as la

    saved = la.SHORT_SHARE
    la.SHORT_SHARE = 1.0
    try:
        got = choose_from(lambda u: (spread, errors), 0.01, profiles, cells, clock, policy,
                          np.random.default_rng(seed))
    finally:
        la.SHORT_SHARE = saved
    scores = plain_scores(spread, errors, 0.01, policy.headings, policy.samples,
                          policy.localized_at, profiles, cells, clock,
                          np.random.default_rng(seed))
    known = [s for s in scores if s is not None]
    if not known:
        return
    best = max(known)
    picked = scores[int(round((got + math.pi) / (2 * math.pi) * policy.headings))]
    assert picked is not None and picked >= best - 1e-9
