"""The joint belief over (cell, accumulated heading error) against particles and simulation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from blindloc.belief.cell import step, uniform_prior
from blindloc.belief.joint import JointBelief, joint_prior, joint_step
from blindloc.errors import InputError
from blindloc.geometry.cells import discretize
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.visibility import visibility_profiles
from blindloc.planning import Settings, adjust_action, adjust_action_joint, plan_map
from blindloc.sim.simulate import simulate
from tests.reference import literal_joint_step, particle_joint
from tests.strategies import worlds

MAPS = Path(__file__).resolve().parent.parent / "maps"


@settings(max_examples=20, deadline=None)
@given(world=worlds(max_cells=40), data=st.data())
def test_joint_belief_matches_particles_of_the_same_model(world, data):  # type: ignore[no-untyped-def]
    # Particles on cell midpoints, each carrying its own accumulated error: the joint
    # belief's marginal must be their histogram, up to Monte Carlo noise and binning.
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    sigma = data.draw(st.sampled_from([0.01, 0.05, 0.2]))
    headings = [data.draw(st.floats(-math.pi, math.pi)) for _ in range(4)]
    p = uniform_prior(cells)
    joint = joint_prior(p, sigma, len(headings))
    for k, u in enumerate(headings, start=1):
        joint = joint_step(joint, profiles, u, k, sigma)
    assert joint.mass.min() >= 0 and joint.mass.sum() == pytest.approx(1, abs=1e-12)
    n = 10_000
    particles = particle_joint(profiles, p, headings, sigma, n, seed=1)
    # The total variation of n particles from their law is below sqrt(cells / n) / 2 on
    # average (and the bins' discretization adds a little).
    tv = 0.5 * np.abs(joint.marginal() - particles).sum()
    assert tv < 0.6 * math.sqrt(len(cells) / n) + 0.01


def test_joint_and_paper_models_agree_for_one_stage_and_differ_later() -> None:
    world = parse_map((MAPS / "lab.yaml").read_bytes(), "lab.yaml")
    cspace = configuration_space(world, 0.05)
    cells = discretize(cspace)
    profiles = visibility_profiles(cspace, cells)
    p = uniform_prior(cells)
    joint = joint_step(joint_prior(p, 0.01, 10), profiles, 1.0, 1, 0.01)
    paper = step(p, profiles, 1.0, 1, 0.01)
    # One stage: both are N(0, sigma^2); only the binning differs.
    assert np.abs(joint.marginal() - paper).sum() < 2e-3
    for k, u in enumerate([-0.5, 2.2, -2.9, 0.4], start=2):
        joint = joint_step(joint, profiles, u, k, 0.01)
        paper = step(paper, profiles, u, k, 0.01)
    assert np.abs(joint.marginal() - paper).sum() > 0.02


def test_error_travels_with_the_mass() -> None:
    # After one wide stage, the robots that reached a wall to the left of the heading carry
    # a positive (counter-clockwise) error, those to the right a negative one.
    world = parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\n", "square.yaml")
    cspace = configuration_space(world, 0.05)
    cells = discretize(cspace)
    profiles = visibility_profiles(cspace, cells)
    start = np.zeros(len(cells))
    start[int(np.argmin(np.hypot(*(cells.mid - [0.0, 2.0]).T)))] = 1.0
    joint = joint_step(joint_prior(start, 0.3, 1), profiles, 0.0, 1, 0.3)
    e = joint.errors()
    east = (cells.mid[:, 0] > 3.99)
    upper = east & (cells.mid[:, 1] > 2.5)
    lower = east & (cells.mid[:, 1] < 1.5)
    mean = [float((joint.mass[rows] * e).sum() / joint.mass[rows].sum()) for rows in
            (upper, lower)]
    assert mean[0] > 0.1 and mean[1] < -0.1


def test_joint_adjust_action_is_the_closed_form_for_a_fresh_error() -> None:
    errors = np.array([-0.01, 0.0, 0.01])
    weights = np.array([0.0, 1.0, 0.0])
    for u in (0.0, 1.2, 1.5, -1.56, 3.0):
        ours = adjust_action_joint(u, 0.0, errors, weights, 0.05, 0.1)
        assert ours == pytest.approx(adjust_action(u, 0.0, 1, 0.05, 0.1), abs=1e-6)
    # A robot known to be turned 0.3 rad counter-clockwise must aim that much clockwise.
    weights = np.array([0.0, 0.0, 1.0])
    biased = adjust_action_joint(1.55, 0.0, np.array([0.0, 0.1, 0.3]), weights, 0.05, 0.1)
    assert biased == pytest.approx(adjust_action(1.55, 0.0, 1, 0.05, 0.1) - 0.3, abs=1e-6)


def test_joint_belief_refuses_a_window_outside_its_grid() -> None:
    # The compiled stage trusts these bounds (numba does not check indices).
    with pytest.raises(InputError):
        JointBelief(mass=np.ones((2, 3)) / 6, width=0.1, centre=1, circular=False, first=5,
                    bins=7)
    with pytest.raises(InputError):
        JointBelief(mass=np.ones((2, 3)) / 6, width=0.1, centre=1, circular=True, first=0,
                    bins=7)


def test_joint_prior_refuses_bad_values() -> None:
    with pytest.raises(InputError):
        joint_prior(np.ones(3) / 3, 0.0, 5)
    with pytest.raises(InputError):
        joint_prior(np.ones(3) / 3, 0.01, 5, bins_per_sigma=0.1)


@pytest.mark.parametrize("name", ["square", "lab"])
def test_joint_predictions_match_simulation_with_accumulated_errors(name: str) -> None:
    world = parse_map((MAPS / f"{name}.yaml").read_bytes(), f"{name}.yaml")
    result = plan_map(world, 0.05, Settings(model="joint"))
    cspace = configuration_space(world, 0.05)
    out = simulate(cspace, [s.heading for s in result.steps], 0.01, result.point, 0.05,
                   trials=20_000, seed=1)
    assert abs(out.success - result.probability) <= max(0.01, out.half_width)
    assert result.localized and out.success >= 0.95


def _whole_grid(belief: JointBelief) -> NDArray[np.float64]:
    full = np.zeros((belief.mass.shape[0], belief.bins))
    full[:, belief.first:belief.first + belief.mass.shape[1]] = belief.mass
    return full


@settings(max_examples=25, deadline=None)
@given(world=worlds(max_cells=30), data=st.data())
def test_joint_step_matches_the_literal_stage(world, data):  # type: ignore[no-untyped-def]
    # Stage by stage from the same belief: the compiled stage (windowed, kernel truncated,
    # tiny masses pruned, intervals walked in order) against the model written out whole.
    # sigma = 1 makes a coarse circular grid that the kernel wraps more than once.
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    sigma = data.draw(st.sampled_from([0.01, 0.05, 0.3, 1.0]))
    p = np.asarray(data.draw(st.lists(st.floats(0.0, 1.0), min_size=len(cells),
                                      max_size=len(cells))))
    assume(p.sum() > 0.1)
    joint = joint_prior(p / p.sum(), sigma, 4)
    for k in range(1, 5):
        u = data.draw(st.floats(-math.pi, math.pi))
        expected = literal_joint_step(_whole_grid(joint), joint.width, joint.centre,
                                      joint.circular, joint.exact_zero, profiles, u, sigma)
        joint = joint_step(joint, profiles, u, k, sigma)
        assert np.abs(_whole_grid(joint) - expected).sum() < 1e-5
        assert joint.mass.sum() == pytest.approx(1.0, abs=1e-12)
