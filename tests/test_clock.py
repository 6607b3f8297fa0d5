"""The drive-time model and the belief updated with measured durations."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.interpolate import RegularGridInterpolator

import blindloc as bl
from blindloc.belief.cell import uniform_prior
from blindloc.belief.clock import DriveClock, timed_step
from blindloc.belief.joint import joint_prior, joint_step
from blindloc.belief.rays import SUBHEADINGS, WEIGHTS, _length, ray_targets
from blindloc.belief.track import INCONSISTENT, track, track_timed
from blindloc.cli import main
from blindloc.errors import InputError
from blindloc.geometry.paths import Geometry, path_graph
from blindloc.geometry.visibility import visibility_profiles
from tests.strategies import worlds

MAPS = Path(__file__).resolve().parent.parent / "maps"


def cdf_of(density: object, grid: NDArray[np.float64]) -> NDArray[np.float64]:
    """A density's CDF on a fine grid, by the trapezoid rule (the reference)."""
    f = np.asarray([density(t) for t in grid])  # type: ignore[operator]
    return np.concatenate([[0.0], np.cumsum((f[1:] + f[:-1]) / 2 * np.diff(grid))])


def ks(samples: NDArray[np.float64], grid: NDArray[np.float64],
       cdf: NDArray[np.float64]) -> float:
    """Largest gap between the samples' empirical CDF and ``cdf`` on the grid."""
    empirical = np.searchsorted(np.sort(samples), grid, side="right") / len(samples)
    return float(np.abs(empirical - cdf).max())


@pytest.mark.parametrize("speed_sigma", [0.01, 0.03, 0.1])
@pytest.mark.parametrize("distance", [0.0, 0.4, 3.0, 7.0])
def test_the_duration_density_is_the_law_of_the_drive_time_model(speed_sigma: float,
                                                                 distance: float) -> None:
    clock = DriveClock(speed_sigma=speed_sigma)
    n = 100_000
    samples = clock.sample(np.full(n, distance), np.random.default_rng(11))
    mu = distance / clock.speed + clock.latency
    s = float(clock.spread(np.array([distance]))[0])
    grid = np.linspace(mu - 8 * s, mu + 8 * s + clock.resolution, 4001)
    cdf = cdf_of(lambda t: float(clock.density(t, np.array([distance]))[0]), grid)
    assert cdf[-1] == pytest.approx(1, abs=1e-4)
    # The Kolmogorov bound at 99.9% (one false alarm in a thousand runs of a test).
    assert ks(samples, grid, cdf) < 1.95 / math.sqrt(n)


def test_a_drive_into_the_wall_it_touches_lasts_its_latency_never_less_than_nothing() -> None:
    # An uncalibrated robot's latency may be near 0: its jitter cannot make a duration < 0.
    clock = DriveClock(latency=0.02, latency_sigma=0.05, resolution=0.0)
    got = clock.sample(np.zeros(20_000), np.random.default_rng(3))
    assert got.min() >= 0.0
    # Left of 0 the normal's mass piles at 0; to its right, the law is untouched.
    assert np.mean(got == 0.0) == pytest.approx(0.3446, abs=0.012)
    assert np.median(got) == pytest.approx(0.02, abs=0.002)


@settings(max_examples=10, deadline=None, derandomize=True)
@given(world=worlds(max_cells=40), data=st.data())
def test_ray_targets_are_brute_force_ray_casting(world, data):  # type: ignore[no-untyped-def]
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    geo = Geometry(cspace, path_graph(cspace))
    src = np.array([data.draw(st.integers(0, len(cells) - 1)) for _ in range(8)])
    heading = np.array([data.draw(st.floats(-math.pi, math.pi)) for _ in src])
    target, dist = ray_targets(profiles, cells, src, heading)
    for i, u, t, d in zip(src, heading, target, dist, strict=True):
        if abs(math.cos(u - profiles.normal_angle[i])) < 1e-6:
            continue   # along its own wall: a tie either answer may break
        hit = geo.shoot(cells.mid[i], float(u))
        gap = float(np.hypot(*(hit - cells.mid[i])))
        if gap < 1e-9:
            assert t == -1 and d == 0     # into its own wall: it stays
            continue
        # Which cell the hit lies on: the nearest cell segment (ties at cell ends skipped).
        a, b = cells.start, cells.end
        e = b - a
        s = np.clip(np.einsum("ij,ij->i", hit - a, e) / np.einsum("ij,ij->i", e, e), 0, 1)
        off = np.hypot(*(a + s[:, None] * e - hit).T)
        order = np.argsort(off)
        if off[order[1]] < 1e-7:
            continue
        assert t == order[0]
        assert d == pytest.approx(gap, abs=1e-7)


@settings(max_examples=10, deadline=None, derandomize=True)
@given(world=worlds(max_cells=40), data=st.data())
def test_a_pairs_duration_likelihood_matches_drives_through_its_heading_bin(world, data):  # type: ignore[no-untyped-def]
    # One (source cell, interval) pair, one heading bin of the joint model in it: the
    # model's likelihood against robots anywhere along the source cell driving at headings
    # uniform over the bin, each ray met with the target cell's line by shapely and timed
    # by the drive-time model.
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    i = data.draw(st.integers(0, len(cells) - 1))
    lo, hi, tgt = profiles.intervals(i)
    if len(lo) == 0:
        return
    j = data.draw(st.integers(0, len(lo) - 1))
    width = min(0.005, (hi[j] - lo[j]) / 2)
    centre = lo[j] + width / 2 + data.draw(st.floats(0, 1)) * (hi[j] - lo[j] - width)
    clock = DriveClock(speed_sigma=0.03)
    rng = np.random.default_rng(3)
    n = 20_000
    a, b = cells.start[int(tgt[j])], cells.end[int(tgt[j])]
    line = shapely.LineString([a - 1e3 * (b - a), b + 1e3 * (b - a)])
    grid_u = np.linspace(centre - width / 2, centre + width / 2, 9)
    grid_s = np.linspace(0, 1, 9)

    def length(s: float, u: float) -> float:
        p = cells.start[i] + s * (cells.end[i] - cells.start[i])
        ray = shapely.LineString([p, p + 1e3 * np.array([math.cos(u), math.sin(u)])])
        hit = shapely.intersection(ray, line)
        return float(np.hypot(*(np.asarray(hit.coords[0]) - p)))

    # The length is bilinear enough over one bin and one cell to interpolate on a grid.
    table = np.array([[length(s, u) for u in grid_u] for s in grid_s])
    us = centre + width * (rng.random(n) - 0.5)
    ss = rng.random(n)
    lengths = RegularGridInterpolator((grid_s, grid_u), table)(np.column_stack([ss, us]))
    samples = clock.sample(lengths, rng)
    dist, within = _length(cells, np.full(3, i), np.full(3, int(tgt[j])),
                           np.array([centre + x * width for x in SUBHEADINGS]))
    grid = np.linspace(samples.min() - 0.2, samples.max() + 0.2, 3001)
    cdf = cdf_of(lambda t: float(np.dot(WEIGHTS, clock.density(t, dist, within))), grid)
    assert ks(samples, grid, cdf) < 1.95 / math.sqrt(n) + 0.002


def test_an_uninformative_clock_gives_the_joint_step_or_spills_beside_it() -> None:
    world = bl.load(MAPS / "lab.yaml", cache=False)
    profiles, cells = world.profiles, world.cells
    vague = DriveClock(latency=0.0, latency_sigma=1e6)
    b = joint_prior(uniform_prior(cells), 0.02, 5)
    timed = b
    for k, u in enumerate([1.2, -2.0, 0.3], start=1):
        b = joint_step(b, profiles, u, k, 0.02)
        spilled, _ = timed_step(timed, profiles, cells, u, 0.02, 3.0, vague)
        timed, _ = timed_step(timed, profiles, cells, u, 0.02, 3.0, vague, spill=False)
        assert timed.mass.sum() == pytest.approx(1, abs=1e-9)
        assert spilled.mass.sum() == pytest.approx(1, abs=1e-9)
        assert 0.5 * np.abs(b.marginal() - timed.marginal()).sum() < 1e-6
        # Robots off their cell's midpoint land beside the midpoint's target: a little.
        assert 0 < 0.5 * np.abs(b.marginal() - spilled.marginal()).sum() < 0.2


@pytest.mark.parametrize("model", ["joint", "paper"])
def test_measured_durations_concentrate_the_belief_on_the_robots_cell(model: str) -> None:
    # Seeded robots of the physics, timed by the drive-time model: the belief given their
    # durations puts most of its mass where each robot is, far more than without them.
    world = bl.load(MAPS / "office.yaml", cache=False)
    cells, profiles = world.cells, world.profiles
    headings = [-1.8, 2.7, 0.4, -0.9, 1.9]
    clock = DriveClock(speed_sigma=0.03)
    plan = {"steps": [{"heading": u, "turn": 0.0} for u in headings],
            "model": {"sigma": 0.01}, "result": {"point": [0.0, 0.0]}}
    # 15 robots: the timed belief holds 0.66-0.67 near them (0.68-0.71 over 30), 0.017 blind.
    out = world.simulate(plan, 15, 5, keep=15)
    rng = np.random.default_rng(6)
    blind = track(uniform_prior(cells), profiles, headings, 0.01, model)[-1]  # type: ignore[arg-type]
    on_timed, on_blind = [], []
    for path in out.paths:
        durations = clock.sample(np.hypot(*np.diff(path, axis=0).T), rng)
        got = track_timed(uniform_prior(cells), profiles, cells, headings, list(durations),
                          clock, 0.01, model)  # type: ignore[arg-type]
        assert got.inconsistent is None and all(e > 0 for e in got.evidence)
        near = np.hypot(*(cells.mid - path[-1]).T) <= 2 * world.epsilon
        on_timed.append(got.beliefs[-1][near].sum())
        on_blind.append(blind[near].sum())
    assert np.mean(on_timed) > 0.6
    assert np.mean(on_timed) > 10 * np.mean(on_blind)


def test_an_impossible_duration_is_an_inconsistency_not_a_belief() -> None:
    world = bl.load(MAPS / "square.yaml", cache=False)
    got = track_timed(uniform_prior(world.cells), world.profiles, world.cells, [0.3, 2.0],
                      [5.0, 900.0], DriveClock())
    assert got.inconsistent == 2 and got.evidence[1] < INCONSISTENT
    assert len(got.beliefs) == 2 and np.all(np.isfinite(got.beliefs[-1]))
    with pytest.raises(InputError, match="one per stage"):
        track_timed(uniform_prior(world.cells), world.profiles, world.cells, [0.3], [1.0, 2.0],
                    DriveClock())
    with pytest.raises(InputError, match="speed must be > 0"):
        DriveClock(speed=0)


def test_track_with_durations_follows_a_timed_robot_and_flags_an_impossible_drive(
        capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    # A seeded robot in the lab, its drives timed by the drive-time model: the command's
    # last belief is on the robot's cell; the same durations as execute --log lines on
    # stdin give the same rows; a drive of 900 s in the lab is an inconsistency (exit 6).
    world = bl.load(MAPS / "lab.yaml", cache=False)
    headings = [-1.767, 2.749, -1.374, 0.393]
    plan = {"steps": [{"heading": u, "turn": 0.0} for u in headings],
            "model": {"sigma": 0.01}, "result": {"point": [0.0, 0.0]}}
    path = world.simulate(plan, 1, 9, keep=1).paths[0]
    seconds = DriveClock().sample(np.hypot(*np.diff(path, axis=0).T), np.random.default_rng(2))
    args = ["track", str(MAPS / "lab.yaml"), "--headings", ",".join(map(str, headings)),
            "--json"]
    assert main([*args, "--durations", ",".join(f"{t:.4f}" for t in seconds)]) == 0
    rows = [json.loads(line) for line in capsys.readouterr()[0].splitlines()]
    assert [r["duration"] for r in rows] == [round(float(t), 4) for t in seconds]
    assert np.hypot(*(np.asarray(rows[-1]["point"]) - path[-1])) <= 2 * world.epsilon
    assert rows[-1]["peak"] > 0.5 and all(r["evidence"] > 0 for r in rows)
    log = "".join(json.dumps({"stage": k, "drive_s": round(float(t), 4), "bumps": 3}) + "\n"
                  for k, t in enumerate(seconds, start=1))
    monkeypatch.setattr("sys.stdin", io.StringIO(log))
    assert main([*args, "--durations", "-"]) == 0
    assert [json.loads(line) for line in capsys.readouterr()[0].splitlines()] == rows
    bad = ",".join(f"{t:.4f}" for t in seconds[:2]) + ",900,3"
    assert main([*args, "--durations", bad]) == 6
    out, err = capsys.readouterr()
    assert len(out.splitlines()) == 2 and "stage 3: a drive of 900 s" in err
    assert "Traceback" not in err


@pytest.mark.parametrize(("extra", "says"), [
    (["--durations", "1,2"], "2 durations for 3 headings"),
    (["--durations", "1,-2,3"], "stage 2's duration must be >= 0"),
    (["--durations", "1,2,3", "--speed-sigma", "0.9"], "--speed-sigma must be a fraction"),
    (["--durations", "1,2,3", "--drive-speed", "0"], "--drive-speed must lie in"),
    (["--durations", "1,2,3", "--latency", "-1"], "--latency must be a number of seconds"),
])
def test_track_duration_mistakes_are_one_line(capsys: pytest.CaptureFixture[str],
                                              extra: list[str], says: str) -> None:
    code = main(["track", str(MAPS / "square.yaml"), "--headings", "0.3,1,2", *extra])
    err = capsys.readouterr()[1]
    assert code == 1 and says in err and "Traceback" not in err
