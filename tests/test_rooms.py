"""Funnels (transitions, expected stages, rooms, corners) and the rooms search built on them."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

from blindloc.belief.cell import step, uniform_prior
from blindloc.geometry.cells import discretize
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.paths import Geometry, path_graph
from blindloc.geometry.visibility import visibility_profiles
from blindloc.planning import Settings, plan
from blindloc.planning.rooms import corner_cells, rooms
from blindloc.planning.stages import CAP, expected_stages, transitions
from blindloc.sim.simulate import simulate
from tests.strategies import worlds

MAPS = Path(__file__).resolve().parent.parent / "maps"
CIRCLE = [2 * math.pi * h / 64 for h in range(64)]


@functools.cache  # pure: each worker builds a map's profiles and path graph once
def prepared(name: str):  # type: ignore[no-untyped-def]
    world = parse_map((MAPS / f"{name}.yaml").read_bytes(), f"{name}.yaml")
    cspace = configuration_space(world, 0.05)
    cells = discretize(cspace)
    return cspace, cells, visibility_profiles(cspace, cells), Geometry(cspace, path_graph(cspace))


@settings(max_examples=25, deadline=None)
@given(world=worlds(max_cells=50), data=st.data())
def test_transitions_move_mass_as_one_belief_stage_does(world, data):  # type: ignore[no-untyped-def]
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    u = data.draw(st.floats(-math.pi, math.pi))
    s = data.draw(st.sampled_from([0.01, 0.05, 0.2]))
    (t,) = transitions(profiles, [u], s)
    assert np.allclose(np.asarray(t.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert t.min() >= 0
    p = uniform_prior(cells)
    # A belief stage at k = 1 has error N(0, sigma^2): the same law, moved by the same cells.
    assert np.abs(t.T @ p - step(p, profiles, u, 1, s)).max() < 1e-7


def test_expected_stages_of_a_chain_with_retries() -> None:
    # Cell 0 reaches the goal (cell 2) through cell 1; each drive succeeds with chance 1/4
    # (else the robot stays), so each leg takes 4 stages on average. A second heading
    # jumps from 0 straight to the goal with chance 1/10: worse than 8.
    q = 0.25
    a = csr_matrix(np.array([[1 - q, q, 0], [0, 1 - q, q], [0, 0, 1.0]]))
    b = csr_matrix(np.array([[0.9, 0, 0.1], [0, 1.0, 0], [0, 0, 1.0]]))
    goal = np.array([[False], [False], [True]])
    v = expected_stages([a, b], goal)
    assert v[:, 0] == pytest.approx([8.0, 4.0, 0.0], abs=1e-3)
    # Without the first heading, cell 1 cannot reach the goal: capped, and cell 0 takes 10.
    v = expected_stages([a, b], goal, allow=np.array([[False], [True]]))
    assert v[:, 0] == pytest.approx([10.0, CAP, 0.0], abs=1e-3)


def plain_value_iteration(matrices, goal, sweeps, keep=None):  # type: ignore[no-untyped-def]
    """The textbook Bellman iteration, V = 1 + min_u T_u V, cells outside ``keep`` held at
    CAP: the reference."""
    v = np.where(goal, 0.0, CAP)
    dense = np.stack([t.toarray() for t in matrices])  # one product per sweep, all headings
    for _ in range(sweeps):
        last = v
        v = np.minimum(1 + (dense @ v).min(axis=0), CAP)
        if keep is not None:
            v = np.where(keep[:, None], v, CAP)
        v[goal] = 0.0
        if np.array_equal(v, last):  # a fixed point: further sweeps change nothing
            break
    return v


@settings(max_examples=10, deadline=None)
@given(world=worlds(max_cells=40), data=st.data())
def test_expected_stages_match_plain_value_iteration(world, data):  # type: ignore[no-untyped-def]
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    matrices = transitions(profiles, CIRCLE[::4], data.draw(st.sampled_from([0.05, 0.2])))
    target = data.draw(st.integers(0, len(cells) - 1))
    goal = np.zeros((len(cells), 1), dtype=bool)
    goal[target] = True
    fast = expected_stages(matrices, goal, tol=1e-9, iterations=100_000)
    slow = plain_value_iteration(matrices, goal, 20_000)
    assert np.abs(fast - slow).max() < 1e-3 * max(1.0, float(slow.max()))


def test_corners_of_a_square_are_its_four_corners() -> None:
    world = parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\n", "square.yaml")
    cells = discretize(configuration_space(world, 0.05))
    found = corner_cells(cells)
    assert found.sum() == 8
    ends = np.concatenate([cells.start[found], cells.end[found]])
    corners = {(round(x), round(y)) for x, y in ends if min(x, 4 - x) < 1e-9 and
               min(y, 4 - y) < 1e-9}
    assert corners == {(0, 0), (4, 0), (4, 4), (0, 4)}


def traced_square(side: float, angle: float, pixel: float) -> tuple[Polygon, Polygon]:
    """A square turned by ``angle``, and its outline traced from pixels: four staircases."""
    c, s = math.cos(angle), math.sin(angle)
    square = Polygon([(2 + x * c - y * s, 2 + x * s + y * c) for x, y in
                      [(-side / 2, -side / 2), (side / 2, -side / 2), (side / 2, side / 2),
                       (-side / 2, side / 2)]])
    x0, y0, x1, y1 = square.bounds
    xs = np.arange(math.floor(x0 / pixel), math.ceil(x1 / pixel))
    rows = []
    for j in range(math.floor(y0 / pixel), math.ceil(y1 / pixel)):
        inside = xs[shapely.contains_xy(square, (xs + 0.5) * pixel, (j + 0.5) * pixel)]
        if len(inside):
            rows.append(box(inside.min() * pixel, j * pixel, (inside.max() + 1) * pixel,
                            (j + 1) * pixel))
    return orient(shapely.simplify(shapely.union_all(rows), 0)), square


def left_turns(cells) -> NDArray[np.float64]:  # type: ignore[no-untyped-def]
    """The turn between each cell and the next one on its ring (the old corner test)."""
    d = (cells.end - cells.start) / cells.length[:, None]
    after = np.roll(np.arange(len(cells)), -1)
    return np.arctan2(d[:, 0] * d[after, 1] - d[:, 1] * d[after, 0],
                      np.einsum("ij,ij->i", d, d[after]))


@pytest.mark.parametrize(("pixel", "radius", "angle"),
                         [(0.01, 0.0, 0.15), (0.02, 0.0, 0.5), (0.05, 0.17, 0.3)])
def test_corners_of_a_square_traced_from_pixels_are_its_four_corners(
        pixel: float, radius: float, angle: float) -> None:
    traced, square = traced_square(3.0, angle, pixel)
    text = f"robot_radius: {radius}\nouter: {np.asarray(traced.exterior.coords)[:-1].tolist()}"
    cells = discretize(configuration_space(parse_map(text, "traced.yaml"), 0.05))
    corners = np.asarray(square.buffer(-radius, join_style="mitre").exterior.coords)[:-1]
    distance = np.linalg.norm(cells.mid[:, None] - corners[None], axis=2)
    # The walls are staircases: dozens of sharp left turns far from any corner.
    assert np.sum((left_turns(cells) > 0.2) & (distance.min(axis=1) > 0.4)) > 20
    found = corner_cells(cells)
    # None of them is a corner; the cells nearest each true corner are, and the rest of
    # what is found lies within the reach of the net turn (3 R = 0.3 m) of one.
    assert found[np.argmin(distance, axis=0)].all()
    assert distance[found].min(axis=1).max() < 0.35


# A room with a dead end narrower than the reach (two corners 6 cm apart, as in two-holes),
# a one-pixel step in the south wall, a bend of 0.1 rad in the east wall and sharp corners.
CORNERS = [(0, 0), (6, 0.02), (5.8, 4), (3.06, 4.5), (3, 4.5), (1.5, 4)]
NOT_CORNERS = [(2, 0), (2, 0.02), (6, 2), (3.06, 4), (3, 4)]
ROOM = [(0, 0), (2, 0), (2, 0.02), (6, 0.02), (6, 2), (5.8, 4), (3.06, 4), (3.06, 4.5),
        (3, 4.5), (3, 4), (1.5, 4)]


def test_corners_are_the_sharp_net_turns() -> None:
    text = f"outer: {[list(p) for p in ROOM]}"
    cells = discretize(configuration_space(parse_map(text, "room.yaml"), 0.05))
    found = corner_cells(cells)
    after = np.roll(np.arange(len(cells)), -1)
    at = {(round(x, 6), round(y, 6)) for x, y in cells.end[found & found[after]].tolist()}
    assert at == {(float(x), float(y)) for x, y in CORNERS}
    # The step turns left by 90 degrees: the old test would call it a corner.
    step = np.flatnonzero(np.all(np.isclose(cells.end, [2, 0]), axis=1))
    assert left_turns(cells)[step] > 1.5
    assert not at & {(float(x), float(y)) for x, y in NOT_CORNERS}


def test_one_room_is_one_room() -> None:
    _, cells, profiles, _ = prepared("lab")
    assert not rooms(cells, transitions(profiles, CIRCLE, 0.05)).any()


def test_the_office_has_its_three_rooms() -> None:
    _, cells, profiles, _ = prepared("office")
    label = rooms(cells, transitions(profiles, CIRCLE, 0.05))
    x, y = cells.mid.T
    # The walls: x = 5 splits off the west room, y = 4.5 splits the east part in two.
    truth = np.where(x < 5.0, 0, np.where(y < 4.5, 1, 2))
    assert label.max() == 2
    main = []
    for r in range(3):
        # Each room found is one true room, to a few cells at the doorway jambs.
        share = np.bincount(truth[label == r], cells.length[label == r], minlength=3)
        assert share.max() >= 0.98 * share.sum()
        main.append(int(np.argmax(share)))
    assert sorted(main) == [0, 1, 2]


def test_rooms_are_deterministic() -> None:
    _, cells, profiles, _ = prepared("two-holes")
    moves = transitions(profiles, CIRCLE, 0.05)
    assert np.array_equal(rooms(cells, moves), rooms(cells, moves))


def test_rooms_search_localizes_and_the_simulation_agrees() -> None:
    # The office, where greedy pair merging and the gathering beam stall (docs/results.md),
    # is checked the same way by the test of its default plan below.
    cspace, cells, profiles, geo = prepared("two-holes")
    result = plan(cells, profiles, geo, Settings(search="rooms"))
    assert result.localized and len(result.steps) <= 60
    out = simulate(cspace, [s.heading for s in result.steps], 0.01, result.point, 0.05,
                   trials=20_000, seed=1)
    assert out.success >= 0.95
    assert abs(out.success - result.probability) <= max(0.01, out.half_width)


@settings(max_examples=10, deadline=None)
@given(world=worlds(max_cells=40), data=st.data())
def test_expected_stages_within_some_cells_match_value_iteration(world, data):  # type: ignore[no-untyped-def]
    cspace, cells = world
    profiles = visibility_profiles(cspace, cells)
    matrices = transitions(profiles, CIRCLE[::4], 0.1)
    keep = np.array(data.draw(st.lists(st.booleans(), min_size=len(cells),
                                       max_size=len(cells))))
    target = data.draw(st.integers(0, len(cells) - 1))
    keep[target] = True
    goal = np.zeros((len(cells), 1), dtype=bool)
    goal[target] = True
    fast = expected_stages(matrices, goal, tol=1e-9, iterations=100_000, keep=keep)
    slow = plain_value_iteration(matrices, goal, 20_000, keep)
    assert np.all(fast[~keep] == CAP)
    assert np.abs(fast - slow).max() < 1e-3 * max(1.0, float(slow.max()))


class DictStore:
    """A planning store in memory that counts what it is asked for."""

    def __init__(self) -> None:
        self.kept: dict[str, dict[str, NDArray[np.float64]]] = {}
        self.hits = 0

    def get(self, name, params):  # type: ignore[no-untyped-def]
        found = self.kept.get(f"{name} {sorted(params.items())}")
        self.hits += found is not None
        return found

    def put(self, name, params, arrays):  # type: ignore[no-untyped-def]
        self.kept[f"{name} {sorted(params.items())}"] = arrays


def test_a_second_plan_reuses_the_rooms_data(monkeypatch: pytest.MonkeyPatch) -> None:
    cspace, cells, profiles, geo = prepared("two-holes")
    store = DictStore()
    first = plan(cells, profiles, geo, Settings(search="rooms"), store=store)
    assert {k.split()[0] for k in store.kept} >= {"rooms", "room-stages", "corners-stay-0"} \
        or len(store.kept) >= 3
    import blindloc.planning.rooms as module

    def refuse(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise AssertionError("transitions recomputed although they were stored")

    monkeypatch.setattr(module, "transitions", refuse)
    again = plan(cells, profiles, geo, Settings(search="rooms"), store=store)
    assert store.hits >= 3
    assert [s.heading for s in again.steps] == [s.heading for s in first.steps]
    assert again.probability == first.probability


def test_a_large_map_runs_the_rooms_search_alone_without_the_path_geometry(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import blindloc.planning.state as state

    monkeypatch.setattr(state, "LARGE", 100)
    cspace, cells, profiles, _ = prepared("office")

    def no_geometry():  # type: ignore[no-untyped-def]
        raise AssertionError("a large map's plan built the path geometry")

    phases: list[str] = []
    result = plan(cells, profiles, no_geometry, Settings(), phase=phases.append)
    assert result.localized
    assert phases and all(p.startswith("rooms search") for p in phases)
    assert any("sweep" in p for p in phases) and any("beam width 10" in p for p in phases)
    assert not any("gathering" in p for p in phases)   # no all-pairs distances at scale
    out = simulate(cspace, [s.heading for s in result.steps], 0.01, result.point, 0.05,
                   trials=10_000, seed=1)
    assert out.success >= 0.95


def test_a_map_of_several_rooms_is_planned_by_the_rooms_search_first() -> None:
    cspace, cells, profiles, geo = prepared("office")
    phases: list[str] = []
    result = plan(cells, profiles, geo, Settings(delta=0.01), phase=phases.append)
    assert phases[0].startswith("rooms search")
    # The room must hold more than 1 - delta before the corner phase: then 0.99 is reached.
    assert result.localized and result.probability >= 0.99
    assert not any(p.startswith("greedy") or p.startswith("beam") for p in phases)
    # The rooms search alone made it, and the physics agrees with what it promises.
    out = simulate(cspace, [s.heading for s in result.steps], 0.01, result.point, 0.05,
                   trials=20_000, seed=1)
    assert out.success >= 0.99 - out.half_width
    assert abs(out.success - result.probability) <= max(0.01, out.half_width)
