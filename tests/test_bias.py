"""Plans for a robot whose spin rate is off: the biased belief, and plans that survive it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import blindloc as bl
from blindloc.belief.cell import uniform_prior
from blindloc.cli import main
from blindloc.errors import InputError
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.visibility import visibility_profiles
from blindloc.planning import Settings
from blindloc.planning.state import BIAS_NODES, _Planner
from tests.reference import particle_joint
from tests.strategies import worlds

MAPS = Path(__file__).resolve().parent.parent / "maps"
ROOM = "outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\nholes: [[[1.5, 1.5], [2.5, 1.5], [2, 2.4]]]\n"


@settings(max_examples=10, deadline=None, derandomize=True)
@given(world=worlds(max_cells=40), data=st.data())
def test_the_biased_belief_is_the_mixture_of_particles_of_each_bias(world, data):  # type: ignore[no-untyped-def]
    # Particles of the cell model, each with one of the three biases the planner predicts
    # over (in its proportions): the biased belief must be their histogram, and must differ
    # from the belief that ignores the bias when the turns add up.
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    sigma = data.draw(st.sampled_from([0.01, 0.05]))
    bias_sigma = data.draw(st.sampled_from([0.02, 0.05]))
    headings = [data.draw(st.floats(-math.pi, math.pi)) for _ in range(4)]

    def planned(s: float) -> np.ndarray:
        settings = Settings(sigma=sigma, bias_sigma=s, max_steps=10)
        planner = _Planner(cells, profiles, lambda: None, settings)  # type: ignore[arg-type, return-value]
        b = planner.start(uniform_prior(cells))
        for k, u in enumerate(headings, start=1):
            b = planner.advance(b, u, k)
        return b.p

    n = 10_000
    nodes = tuple((z * bias_sigma, w) for z, w in BIAS_NODES)
    particles = particle_joint(profiles, uniform_prior(cells), headings, sigma, n, seed=1,
                               biases=nodes)
    biased = planned(bias_sigma)
    assert biased.min() >= 0 and biased.sum() == pytest.approx(1, abs=1e-12)
    assert 0.5 * np.abs(biased - particles).sum() < 0.6 * math.sqrt(len(cells) / n) + 0.01


def test_the_bias_moves_the_belief_as_it_moves_robots() -> None:
    # Big turns all one way: a 5% bias turns the last drives by a tenth of a radian, which
    # the biased belief follows and the unbiased one does not.
    cspace = configuration_space(parse_map(ROOM, "room.yaml"), 0.05)
    cells = bl.discretize(cspace)
    profiles = visibility_profiles(cspace, cells)
    headings = [2.2, -2.3, 1.0, -3.0]
    sigma, bias_sigma, n = 0.01, 0.05, 20_000
    particles = particle_joint(profiles, uniform_prior(cells), headings, sigma, n, seed=2,
                               biases=tuple((z * bias_sigma, w) for z, w in BIAS_NODES))

    def planned(s: float) -> np.ndarray:
        planner = _Planner(cells, profiles, lambda: None,  # type: ignore[arg-type, return-value]
                           Settings(sigma=sigma, bias_sigma=s, max_steps=10))
        b = planner.start(uniform_prior(cells))
        for k, u in enumerate(headings, start=1):
            b = planner.advance(b, u, k)
        return b.p

    tv = 0.5 * np.abs(planned(bias_sigma) - particles).sum()
    assert tv < 0.6 * math.sqrt(len(cells) / n) + 0.01
    assert 0.5 * np.abs(planned(0.0) - particles).sum() > 3 * tv


def test_a_plan_for_a_biased_robot_survives_the_bias_the_default_plan_does_not(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    # The lab's default plan ends with a shallow drive that a robot turning 2% too far
    # misses; planned for a 2% bias, the plan ends in a corner that both signs reach.
    def plan(path: Path, *extra: str) -> dict[str, object]:
        code = main(["plan", str(MAPS / "lab.yaml"), "-o", str(path), "-q", "--verify",
                     "4000", *extra])
        assert code == 0
        return json.loads(path.read_text())  # type: ignore[no-any-return]

    def success(path: Path, bias: float, *extra: str) -> float:
        main(["simulate", str(path), "--map", str(MAPS / "lab.yaml"), "--trials", "20000",
              "--seed", "7", f"--bias={bias}", "--json", *extra])
        return float(json.loads(capsys.readouterr()[0])["success"])

    default, robust = tmp_path / "default.json", tmp_path / "robust.json"
    plan(default)
    doc = plan(robust, "--bias-sigma", "0.02")
    assert doc["model"]["bias_sigma"] == 0.02  # type: ignore[index]
    assert success(default, 0.02, "--bias-sigma", "0") < 0.95
    assert min(success(robust, b, "--bias-sigma", "0") for b in (-0.02, 0.0, 0.02)) >= 0.95
    # Simulated as planned (a bias drawn per robot), the plan keeps its promise.
    assert success(robust, 0.0) >= 0.95


@pytest.mark.parametrize(("settings", "says"), [
    ({"bias_sigma": -0.01}, "spin-rate bias sigma must lie in 0..0.1"),
    ({"bias_sigma": 0.2}, "spin-rate bias sigma must lie in 0..0.1"),
    ({"bias_sigma": math.nan}, "spin-rate bias sigma"),
    ({"bias_sigma": 0.02, "model": "paper"}, "needs the joint model"),
])
def test_bad_bias_sigmas_are_refused(settings: dict[str, object], says: str) -> None:
    with pytest.raises(InputError, match=says):
        Settings(**settings)  # type: ignore[arg-type]
