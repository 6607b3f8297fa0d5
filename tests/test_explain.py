"""simulate --explain: the model's belief against the simulated robots, stage by stage."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blindloc.cli import main
from blindloc.sim.explain import AT_END, explain, on_cells
from blindloc.world import World
from tests.strategies import worlds

MAPS = Path(__file__).resolve().parents[1] / "maps"


def _gap(cells, x, c):  # type: ignore[no-untyped-def]
    """The distance from point ``x`` to cell ``c``, written out."""
    a, d = cells.start[c], cells.end[c] - cells.start[c]
    t = min(max(float(np.dot(x - a, d) / np.dot(d, d)), 0.0), 1.0)
    return float(np.hypot(*(x - (a + t * d))))


@settings(max_examples=15, deadline=None)
@given(world=worlds(), seed=st.integers(0, 2**32 - 1))
def test_each_point_goes_to_its_nearest_cell_or_to_none(world, seed):  # type: ignore[no-untyped-def]
    # The spatial index against every cell's distance, point by point: points in the open,
    # on the walls' vertices and near them.
    _, cells = world
    rng = np.random.default_rng(seed)
    lo, hi = cells.start.min(axis=0) - 0.2, cells.start.max(axis=0) + 0.2
    vertices = cells.start[rng.integers(0, len(cells.mid), 50)]
    points = np.vstack([rng.uniform(lo, hi, (150, 2)), vertices,
                        vertices + rng.normal(0, cells.epsilon, vertices.shape)])
    which, on, weight = on_cells(cells, points)
    for i, x in enumerate(points):
        gap = min(_gap(cells, x, j) for j in range(len(cells.mid)))
        mine = which == i
        if gap > cells.epsilon + 1e-9:
            assert not mine.any()
        elif gap < cells.epsilon - 1e-9:
            # A vertex two cells share goes to both, half each: the same distance.
            assert weight[mine].sum() == pytest.approx(1.0)
            assert all(_gap(cells, x, c) == pytest.approx(gap, abs=1e-9) for c in on[mine])


def test_robots_on_another_cell_part_wholly_and_are_named_with_their_vertex(
        lab: World) -> None:
    cells = lab.cells
    a, b = 10, 40
    belief = np.zeros(len(cells.mid))
    belief[a] = 1.0
    along = (cells.end[b] - cells.start[b]) / cells.length[b]
    places = np.tile(cells.start[b] + 0.5 * AT_END * along, (200, 1, 1))  # by b's vertex
    places[:50, 0] = cells.mid[b]                                          # and its middle
    (gap,) = explain(cells, [belief], places)
    assert gap.parted == pytest.approx(1.0) and gap.off_walls == 0
    named = {c.cell: c for c in gap.cells}
    assert named[a].model == 1.0 and named[a].physics == 0.0
    assert named[b].physics == pytest.approx(1.0) and named[b].at_ends == pytest.approx(0.75)
    half = 0.5 * AT_END / cells.length[b]
    assert named[b].along == pytest.approx(0.75 * half + 0.25 * 0.5)
    assert cells.length[b] > 4 * AT_END
    # On the vertex itself, to rounding, a robot stands on both cells that meet there: half
    # on each.
    (gap,) = explain(cells, [belief], np.tile(cells.start[b] + 1e-12 * along, (10, 1, 1)))
    shared = {c.cell: c.physics for c in gap.cells if c.physics > 0}
    assert sorted(shared.values()) == [0.5, 0.5] and b in shared


def test_robots_drawn_from_the_model_itself_part_only_by_chance(lab: World) -> None:
    cells = lab.cells
    rng = np.random.default_rng(3)
    belief = rng.dirichlet(np.ones(len(cells.mid)) * 0.3)
    n = 20_000
    cell = rng.choice(len(cells.mid), n, p=belief)
    t = rng.random((n, 1))
    at = cells.start[cell] + t * (cells.end[cell] - cells.start[cell])
    open_ = np.array([[2.5, 1.5]])   # the lab's middle: in the open
    places = np.stack([at, np.vstack([at[:-100], np.tile(open_, (100, 1))])], axis=1)
    first, second = explain(cells, [belief, belief], places)
    # A robot at a vertex two cells share may count on either: the parting is chance's.
    assert first.parted <= 1.3 * first.chance + 0.003
    assert second.off_walls == pytest.approx(100 / n)
    assert second.parted >= 0.5 * 100 / n
    # A model that holds some of its mass in the open (a belief short of 1 on the walls)
    # agrees with robots there: nothing parts but the walls' sampling.
    held = 1 - 100 / n
    (third,) = explain(cells, [belief * held], places[:, 1:])
    assert third.parted <= 1.3 * first.chance + 0.003


def test_simulate_explain_names_the_stages_and_exits_as_simulate_does(
        lab: World, tmp_path: Path) -> None:
    plan = tmp_path / "lab.json"
    assert main(["plan", str(MAPS / "lab.yaml"), "-o", str(plan), "-q", "--no-cache"]) == 0
    text = io.StringIO()
    with redirect_stdout(text):
        code = main(["simulate", str(plan), "--map", str(MAPS / "lab.yaml"), "--explain",
                     "--json", "--trials", "4000", "--no-cache", "-q"])
    doc = json.loads(text.getvalue())
    stages = len(json.loads(plan.read_text())["steps"])
    assert code == (0 if doc["passed"] else 3) and len(doc["explain"]) == stages + 1
    assert all(0 <= g["parted"] <= 1 and len(g["cells"]) <= 5 for g in doc["explain"])
    # Before the first drive the robots stand evenly along the walls, as the model has it.
    first = doc["explain"][0]
    assert first["parted"] <= 1.3 * first["chance"] + 0.005 and first["off_walls"] == 0
    # A goal plan: the stopped drives' stages are left out, and said to be.
    goal = tmp_path / "goal.json"
    assert main(["plan", str(MAPS / "lab.yaml"), "--goal", "3.2,0.2", "-o", str(goal), "-q",
                 "--no-cache"]) in (0, 3)
    steps = json.loads(goal.read_text())["steps"]
    walls = next(k for k, st in enumerate(steps) if st.get("distance") is not None)
    text = io.StringIO()
    with redirect_stdout(text):
        main(["simulate", str(goal), "--map", str(MAPS / "lab.yaml"), "--explain", "--json",
              "--trials", "2000", "--no-cache", "-q"])
    assert len(json.loads(text.getvalue())["explain"]) == walls + 1
    for other in ("--sweep", "--online", "--plot=x.png", "--start=1,1", "--trials=300000"):
        assert main(["simulate", str(plan), "--map", str(MAPS / "lab.yaml"), "--explain",
                     other]) == 1
