"""The closed loop: headings chosen from the belief the clock has sharpened."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import blindloc as bl
from blindloc._kernels import timed_beliefs
from blindloc.belief import uniform_prior
from blindloc.cli import main
from blindloc.clock import DriveClock, _ring_neighbours, ray_targets
from blindloc.errors import InputError
from blindloc.joint import joint_prior
from blindloc.online import Policy, choose, lookahead, outcomes, simulate_online

MAPS = Path(__file__).resolve().parent.parent / "maps"


def test_the_closed_loop_localizes_the_office_in_a_fraction_of_the_open_loop_stages() -> None:
    # The default open-loop plan needs 26 stages here (45 at delta 0.01); timed drives and
    # a heading chosen per stage need a handful, and the robots are where they believe.
    world = bl.load(MAPS / "office.yaml", cache=False)
    rows: list[tuple[int, dict[str, float | int]]] = []
    out = simulate_online(world.physics, world.cells, world.profiles, 0.01,
                          DriveClock(speed_sigma=0.03), Policy(delta=0.01), trials=4, seed=2,
                          log=lambda r, row: rows.append((r, row)))
    assert out.localized.all() and out.success.all()
    assert np.median(out.stages) <= 8
    # The log: every stage of every robot, its peak rising to 1 - delta at the last.
    assert len(rows) == int(out.stages.sum())
    last = [row for r, row in rows if row["stage"] == out.stages[r]]
    assert all(float(row["peak"]) >= 0.99 for row in last)


def test_simulate_online_reports_stages_beside_the_plans(capsys: pytest.CaptureFixture[str],
                                                         tmp_path: Path) -> None:
    plan = tmp_path / "lab.json"
    assert main(["plan", str(MAPS / "lab.yaml"), "-o", str(plan), "-q", "--verify", "0"]) == 0
    code = main(["simulate", str(plan), "--map", str(MAPS / "lab.yaml"), "--online",
                 "--trials", "4", "--json"])
    report = json.loads(capsys.readouterr()[0])
    assert code == (0 if report["passed"] else 3)
    assert report["trials"] == 4 and report["open_loop_stages"] == 6
    assert report["stages_median"] < report["open_loop_stages"]
    assert report["success"] == 1.0
    code = main(["simulate", str(plan), "--map", str(MAPS / "lab.yaml"), "--online",
                 "--sweep"])
    assert code == 1 and "--online starts robots along the walls" in capsys.readouterr()[1]


def test_bad_policies_are_refused() -> None:
    with pytest.raises(InputError, match="delta"):
        Policy(delta=0)
    with pytest.raises(InputError, match="peak, entropy or reach"):
        Policy(score="mean")  # type: ignore[arg-type]


def test_the_lookahead_predicts_beliefs_and_the_drive_that_localizes() -> None:
    # A robot known to be on one cell, an exact clock: every sampled duration leaves a
    # belief (each column sums to 1) on the cell the ray from its midpoint reaches, or
    # beside it for robots off the midpoint that land past its ends.
    world = bl.load(MAPS / "lab.yaml", cache=False)
    cells, profiles = world.cells, world.profiles
    mass = np.zeros(len(cells))
    mass[40] = 1.0
    belief = joint_prior(mass, 1e-4, 4)
    spread, errors = lookahead(belief, 1e-4)
    clock = DriveClock(speed_sigma=0.0, latency_sigma=0.0, resolution=0.0, outlier=0.0)
    rng = np.random.default_rng(3)
    prev, nxt = _ring_neighbours(cells)
    # Off the walls' directions: a drive along its own wall splits at any sigma.
    for u in np.linspace(-np.pi, np.pi, 16, endpoint=False) + 0.1:
        post = outcomes(spread, errors, belief.width, float(u), profiles, cells, clock, 8, rng)
        assert post is not None
        np.testing.assert_allclose(post.sum(axis=0), 1.0)
        target, _ = ray_targets(profiles, cells, np.array([40]), np.array([u]))
        where = 40 if target[0] < 0 else int(target[0])
        near = [where, int(prev[where]), int(nxt[where])]
        assert (post[near].sum(axis=0) > 0.99).all()
        assert post[where].sum() > post[near[1:]].sum()
    # From the uniform prior, the chosen first drive is the one whose sampled durations
    # most often localize: no other candidate's do so more often.
    prior = joint_prior(uniform_prior(cells), 0.01, 4)
    policy = Policy(headings=8, samples=32)
    u = choose(prior, profiles, cells, 0.01, DriveClock(), policy, np.random.default_rng(4))
    spread, errors = lookahead(prior, 0.01)
    reach = {}
    for c in range(8):
        v = 2 * np.pi * c / 8 - np.pi
        post = outcomes(spread, errors, prior.width, v, profiles, cells, DriveClock(), 32,
                        np.random.default_rng(5))
        assert post is not None
        reach[v] = float((post.max(axis=0) >= 0.99).mean() + post.max(axis=0).mean())
    assert reach[u] >= max(reach.values()) - 0.25


def test_simulate_online_takes_the_lookahead_score(capsys: pytest.CaptureFixture[str],
                                                   tmp_path: Path) -> None:
    plan = tmp_path / "lab.json"
    assert main(["plan", str(MAPS / "lab.yaml"), "-o", str(plan), "-q", "--verify", "0"]) == 0
    code = main(["simulate", str(plan), "--map", str(MAPS / "lab.yaml"), "--online",
                 "--lookahead", "peak", "--trials", "2", "--json", "-q"])
    report = json.loads(capsys.readouterr()[0])
    assert code == 0 and report["lookahead"] == "peak" and report["success"] == 1.0
    for args, message in ((["--online", "--lookahead", "mean"], "--lookahead must be reach"),
                          (["--lookahead", "peak"], "it needs --online")):
        code = main(["simulate", str(plan), "--map", str(MAPS / "lab.yaml"), *args])
        err = capsys.readouterr()[1]
        assert code == 1 and message in err and "Traceback" not in err


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 40), st.integers(1, 12), st.sampled_from([0.0, 0.01, 0.2]),
       st.integers(0, 2**32 - 1))
def test_the_compiled_outcome_beliefs_are_the_dense_formula(groups: int, samples: int,
                                                           outlier: float, seed: int) -> None:
    # The lookahead's kernel against the formula written out: every group's rough duration
    # density at every sampled duration, outliers added, summed per cell and normalized.
    rng = np.random.default_rng(seed)
    clock = DriveClock(speed_sigma=float(rng.uniform(0, 0.1)), outlier=outlier)
    cells = 6
    target = np.sort(rng.integers(0, cells, groups))
    weight = rng.random(groups)
    dist, within = rng.uniform(0, 8, groups), rng.uniform(0, 0.05, groups)
    seconds = clock.sample(rng.uniform(0, 8, samples), rng)
    mean, var = clock.rough(dist, within)
    normal = np.exp(-0.5 * (seconds[None, :] - mean[:, None]) ** 2 / var[:, None]) / \
        np.sqrt(2 * math.pi * var[:, None])
    dense = weight[:, None] * ((1 - outlier) * normal + outlier / clock.horizon)
    want = np.zeros((cells, samples))
    np.add.at(want, target, dense)
    total = want.sum(axis=0)
    want = np.where(total > 0, want / np.where(total > 0, total, 1.0), 0.0)
    got = timed_beliefs(target, weight, mean, var, seconds, outlier, clock.horizon, cells,
                        40.0 if outlier > 0 else math.inf)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
