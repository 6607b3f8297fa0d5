"""The planner: stage counts and peaks on shipped maps, consistency, determinism, the plan file."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest

from blindloc.belief.cell import entropy, peak, step, uniform_prior
from blindloc.belief.joint import joint_prior, joint_step
from blindloc.errors import InputError
from blindloc.geometry.cells import discretize
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.paths import Geometry, path_graph
from blindloc.geometry.visibility import visibility_profiles
from blindloc.planning import Settings, gathering_cost, plan, top_pairs
from blindloc.planning.planio import dumps, missing_fields
from blindloc.world import load
from blindloc.world.world import VERIFY_TRIALS

MAPS = Path(__file__).resolve().parent.parent / "maps"
WIDE = dict(alphas=(0.02, 0.05, 0.2, 0.3, 0.5), directions=32)
PAPER = dict(model="paper", search="greedy")
BEAM = dict(model="paper", search="beam")


@functools.cache  # pure: each worker builds a map's profiles and path graph once
def prepared(name: str):  # type: ignore[no-untyped-def]
    world = parse_map((MAPS / f"{name}.yaml").read_bytes(), f"{name}.yaml")
    cspace = configuration_space(world, 0.05)
    cells = discretize(cspace)
    return world, cells, visibility_profiles(cspace, cells), Geometry(cspace, path_graph(cspace))


# A prediction is the plan's own word: physics is what the whole 95% interval of its
# simulated success (20,000 robots, as many as the planner verifies with) must reach. The
# joint model's plans reach their floor. The seed's model takes the stages' errors as
# independent and its plans lose up to 4 points to the accumulated one (docs/results.md,
# "Plans in simulation"), so its rows ask what the physics gives them: the square's greedy
# plan 0.95, two-holes 0.95, the lab 0.986, two-holes' beam plan 0.983.
@pytest.mark.parametrize(("name", "extra", "stages", "floor", "physics"), [
    ("square", PAPER, 6, 0.99, 0.94),            # the paper: a 5-stage plan
    ("lab", {**PAPER, **WIDE}, 14, 0.99, 0.98),  # the paper: 10 stages (see docs/results.md)
    # The paper: 34 stages, ~95%. Its Algorithms 2-4 alone stall at 88% here; searching wider
    # takes 20 stages, and ~95% in the physics as in the paper.
    ("two-holes", {**PAPER, **WIDE}, 20, 0.95, 0.94),
    ("square", BEAM, 5, 0.99, 0.99),
    ("lab", BEAM, 10, 0.99, 0.99),
    ("two-holes", BEAM, 34, 0.99, 0.98),
    # The defaults: the joint model, greedy then beam.
    ("square", {}, 6, 0.95, 0.95),
    ("lab", {}, 10, 0.95, 0.95),
    ("two-holes", {}, 40, 0.95, 0.95),
])
def test_plans_localize_shipped_rooms(name, extra, stages, floor, physics):
    world, cells, profiles, geo = prepared(name)
    result = plan(cells, profiles, geo, Settings(delta=round(1 - floor, 9), **extra))
    assert len(result.steps) <= stages
    assert result.probability >= floor and result.localized
    out = load(MAPS / f"{name}.yaml", cache=False).simulate(result, VERIFY_TRIALS, seed=1)
    assert out.ci95[0] >= physics, (out.success, out.ci95)


@pytest.mark.parametrize("search", ["greedy", "beam"])
@pytest.mark.parametrize("model", ["paper", "joint"])
def test_predictions_are_the_belief_of_the_planned_headings(search, model):
    # Each step's recorded entropy and peak are what tracking its headings gives.
    world, cells, profiles, geo = prepared("lab")
    settings = Settings(search=search, model=model)
    result = plan(cells, profiles, geo, settings)
    p = uniform_prior(cells)
    joint = joint_prior(p, 0.01, settings.max_steps)
    prev = 0.0
    for k, st in enumerate(result.steps, start=1):
        if model == "joint":
            joint = joint_step(joint, profiles, st.heading, k, 0.01)
            p = joint.marginal()
        else:
            p = step(p, profiles, st.heading, k, 0.01)
        assert st.entropy == pytest.approx(entropy(p, cells), abs=1e-12)
        assert (st.cell, st.peak) == (peak(p)[0], pytest.approx(peak(p)[1], abs=1e-12))
        assert st.turn == pytest.approx((st.heading - prev + np.pi) % (2 * np.pi) - np.pi)
        prev = st.heading
    # Every subplan lowered the entropy, so the plan ends below the uniform prior's.
    assert result.entropy < entropy(uniform_prior(cells), cells) - 1


def test_a_beam_search_that_stops_gathering_gives_up() -> None:
    # The jagged room's gathering cost keeps creeping down long after the peak stops
    # rising: the search must stop within PROGRESS_WINDOW (10) stages of its best belief,
    # not run on for the patience of the score (it used to run 36 stages).
    world, cells, profiles, geo = prepared("jagged")
    seen: list[int] = []
    result = plan(cells, profiles, geo, Settings(**BEAM),
                  progress=lambda k, h, p: seen.append(k))
    assert not result.localized
    assert len(result.steps) < max(seen) <= len(result.steps) + 10


@pytest.mark.parametrize("search", ["greedy", "beam"])
def test_plans_do_not_depend_on_jobs(search):
    world, cells, profiles, geo = prepared("two-holes")
    one = plan(cells, profiles, geo, Settings(search=search), jobs=1)
    two = plan(cells, profiles, geo, Settings(search=search), jobs=2)
    assert dumps(one, world, 0.05) == dumps(two, world, 0.05)


def test_plan_file_has_every_field_the_format_requires():
    world, cells, profiles, geo = prepared("square")
    doc = json.loads(dumps(plan(cells, profiles, geo, Settings()), world, 0.05))
    assert missing_fields(doc) == []
    assert doc["map"]["sha256"] == world.sha256
    assert doc["result"]["localized"] is True
    assert doc["result"]["probability"] == doc["steps"][-1]["peak"]
    assert missing_fields({"format": "blindloc.plan/1", "steps": [{}]})[:2] == ["map", "model"]


def test_gathering_cost_prefers_mass_side_by_side_over_far_apart():
    world, cells, profiles, geo = prepared("lab")
    d = geo.distances(cells.mid)
    far = int(np.argmax(d[0]))
    near = int(np.argsort(d[0])[1])
    apart, together = np.zeros(len(cells)), np.zeros(len(cells))
    apart[[0, far]] = together[[0, near]] = 0.5
    # Same entropy (two equal lumps); the lumps side by side are closer to meeting.
    assert gathering_cost(together, d, 0.7) < gathering_cost(apart, d, 0.7)
    assert gathering_cost(apart, d, 0.7) == pytest.approx(0.5 * d[0, far] + 0.05 * 0.7)


def test_top_pairs_are_ordered_by_product_then_index():
    p = np.array([0.1, 0.4, 0.1, 0.4])
    assert top_pairs(p, 4) == [(1, 3), (3, 1), (0, 1), (0, 3)]


@pytest.mark.parametrize("bad", [dict(alpha=0.0), dict(alpha=0.6), dict(sigma=-1.0),
                                 dict(delta=1.0), dict(candidates=0), dict(alphas=(0.9,)),
                                 dict(search="wide"), dict(beam_width=0)])
def test_settings_reject_bad_values(bad):
    with pytest.raises(InputError):
        Settings(**bad)


def test_wrap_stays_in_the_half_open_interval():
    from blindloc.planning import wrap

    for a in (np.pi, -np.pi, np.nextafter(np.pi, 4), np.nextafter(-np.pi, -4), 3 * np.pi, 0.0):
        w = wrap(float(a))
        assert -np.pi < w <= np.pi
        assert np.isclose(np.cos(w), np.cos(a)) and np.isclose(np.sin(w), np.sin(a))


@pytest.mark.parametrize("normal", [np.pi / 2, -3.1, 3.1, 0.4])
@pytest.mark.parametrize(("sigma", "stage"), [(0.01, 1), (0.01, 200), (0.3, 10), (0.1, 50)])
def test_adjust_action_fails_at_most_alpha(normal, sigma, stage):
    # The exact chance that a drive fails (the true heading points into the wall), by the
    # wrapped normal, stays within alpha for headings from all around.
    from scipy.special import ndtr

    from blindloc.planning import adjust_action, wrap

    s = sigma * np.sqrt(stage)
    turns = 2 * np.pi * np.arange(-3, 4)
    for u in np.linspace(-np.pi, np.pi, 41):
        v = adjust_action(float(u), normal, stage, sigma, 0.1)
        d = wrap(v - normal)
        inside = np.sum(ndtr((np.pi / 2 - d + turns) / s) - ndtr((-np.pi / 2 - d + turns) / s))
        assert 1 - inside <= 0.1 + 1e-9
        assert -np.pi < v <= np.pi


def test_shoot_along_a_collinear_wall_does_not_stop_midway():
    # A ray running exactly along a hole's edge must not stop on it at rounding noise.
    a = 5.4018
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])

    def r(x: float, y: float) -> list[float]:
        return [float(v) for v in rot @ np.array([x, y])]

    text = (f"outer: {[r(0, 0), r(6, 0), r(6, 4), r(0, 4)]}\n"
            f"holes: [{[r(2, 1), r(2, 3), r(4, 3), r(4, 1)]}]")
    cspace = configuration_space(parse_map(text, "rot.yaml"), 0.1)
    geo = Geometry(cspace, path_graph(cspace))
    for heading in (a, a + 0.0628):
        q = np.array(r(1, 3))
        hit = geo.shoot(q, heading)
        assert cspace.polygon().boundary.distance(shapely_point(hit)) < 1e-6


def shapely_point(p):  # type: ignore[no-untyped-def]
    import shapely

    return shapely.Point(p)


def test_a_known_start_needs_no_plan_and_a_bad_prior_is_refused():
    world, cells, profiles, geo = prepared("square")
    p = np.zeros(len(cells))
    p[7] = 1.0
    result = plan(cells, profiles, geo, Settings(), prior=p)
    assert result.steps == () and result.localized and result.cell == 7
    with pytest.raises(InputError, match="prior"):
        plan(cells, profiles, geo, Settings(), prior=np.ones(len(cells)))


def test_planning_exports_the_public_names():
    import blindloc.planning

    names = {"Settings", "Step", "Plan", "Search", "Model", "Start", "Verified", "plan",
             "plan_map",
             "adjust_action", "adjust_action_joint", "wrap", "top_pairs", "gathering_cost",
             "rooms_search", "auto_searches"}
    assert set(blindloc.planning.__all__) == names
    for name in names:
        assert callable(getattr(blindloc.planning, name))


def _lab_parts() -> tuple[object, object, object, object]:
    world = parse_map((MAPS / "lab.yaml").read_bytes(), "lab.yaml")
    cspace = configuration_space(world, 0.05)
    cells = discretize(cspace)
    return cspace, cells, visibility_profiles(cspace, cells), Geometry(cspace,
                                                                         path_graph(cspace))


def test_a_plan_the_physics_does_not_confirm_is_planned_further() -> None:
    # A fake physics 0.045 worse than the model for plans it gives less than 0.995: the
    # first plan that the model says localizes (0.991) falls short, and the planner must
    # go on until the physics reaches 1 - delta.
    from blindloc.belief.cell import within
    from blindloc.belief.track import track
    from blindloc.planning import Verified

    _, cells, profiles, geometry = _lab_parts()
    claims: list[tuple[int, float]] = []

    def verify(headings: list[float], point: tuple[float, float]) -> Verified:
        belief = track(uniform_prior(cells), profiles, headings, 0.01)[-1]  # type: ignore[arg-type]
        model = within(belief, cells, point, 0.05)  # type: ignore[arg-type]
        claims.append((len(headings), model))
        short = 0.045 if model < 0.995 else 0.002
        return Verified(trials=20_000, seed=1, success=model - short,
                        ci95=(model - short - 0.003, model - short + 0.003))

    made = plan(cells, profiles, geometry, Settings(), verify=verify)  # type: ignore[arg-type]
    assert made.localized and made.verified is not None
    assert made.verified.success >= 0.95 and made.probability >= 0.995
    assert len(claims) >= 2 and claims[0][1] < 0.995   # the first claim was not enough
    # A physics that never confirms: the planner stops, says so, and records the verdict.
    never = plan(cells, profiles, geometry, Settings(search="greedy"),  # type: ignore[arg-type]
                 verify=lambda h, q: Verified(trials=10, seed=1, success=0.0, ci95=(0.0, 0.3)))
    assert not never.localized and never.verified is not None
    assert never.verified.success == 0.0


def test_a_start_from_anywhere_tries_other_first_drives() -> None:
    # A physics that fails every plan starting with the least-entropy first drive: the
    # planner must find one that starts with another candidate and holds.
    from blindloc.planning import Verified
    from blindloc.planning.state import _Planner

    _, cells, profiles, geometry = _lab_parts()
    s = Settings(start="anywhere")
    ranked = _Planner(cells, profiles, geometry, s).first_headings()  # type: ignore[arg-type]
    firsts: list[float] = []

    def verify(headings: list[float], point: tuple[float, float]) -> Verified:
        firsts.append(headings[0])
        ok = headings[0] != ranked[0]
        return Verified(trials=100, seed=1, success=0.99 if ok else 0.5,
                        ci95=(0.98, 1.0) if ok else (0.4, 0.6))

    made = plan(cells, profiles, geometry, s, verify=verify)  # type: ignore[arg-type]
    assert made.localized and made.steps[0].heading == ranked[1]
    assert firsts[0] == ranked[0] and ranked[1] in firsts
