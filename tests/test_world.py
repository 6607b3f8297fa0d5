"""blindloc.world: one loader for every map kind, lazy cached profiles and paths, the API."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import blindloc as bl
from blindloc.belief.cell import step, uniform_prior
from blindloc.belief.joint import joint_prior, joint_step
from blindloc.errors import BlindlocWarning, InputError, MapError
from blindloc.geometry.cells import discretize
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.paths import Geometry, path_graph
from blindloc.geometry.visibility import visibility_profiles
from blindloc.planning import Settings
from blindloc.planning import plan as core_plan
from blindloc.planning.planio import dumps
from blindloc.sim.simulate import simulate as core_simulate
from blindloc.world import load, load_plan, read_map

MAPS = Path(__file__).resolve().parent.parent / "maps"
LAB = MAPS / "lab.yaml"
SQUARE = MAPS / "square.yaml"
ROS = MAPS / "turtlebot3-world" / "map.yaml"


@pytest.fixture(autouse=True)
def _no_user_cache(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg-cache"))


def core_world(path: Path, epsilon: float = 0.05):  # type: ignore[no-untyped-def]
    """The same steps by hand, from the core functions alone."""
    m = parse_map(path.read_bytes(), str(path))
    c = configuration_space(m, epsilon)
    cells = discretize(c)
    return m, c, cells, visibility_profiles(c, cells), Geometry(c, path_graph(c))


def test_load_builds_what_the_core_functions_build() -> None:
    m, c, cells, profiles, _ = core_world(LAB)
    w = load(LAB, cache=False)
    assert w.map.sha256 == m.sha256 and w.map.name == m.name and w.epsilon == 0.05
    np.testing.assert_array_equal(w.cells.start, cells.start)
    np.testing.assert_array_equal(w.cells.end, cells.end)
    for name in ("offsets", "lo", "hi", "target"):
        np.testing.assert_array_equal(getattr(w.profiles, name), getattr(profiles, name))
    assert w.profiles_origin == "computed"
    assert w.profiles is w.profiles       # computed once, then kept


def test_profiles_and_paths_come_back_from_the_cache(tmp_path: Path) -> None:
    first = load(SQUARE, epsilon=0.1, cache=tmp_path)
    assert first.profiles_origin.startswith("computed, cached in ")
    first_graph = first.geometry.graph
    assert len(list(tmp_path.iterdir())) == 2      # profiles and path graph
    again = load(SQUARE, epsilon=0.1, cache=tmp_path)
    assert again.profiles_origin == f"cache {next(tmp_path.glob('visibility-*'))}"
    np.testing.assert_array_equal(again.profiles.target, first.profiles.target)
    np.testing.assert_array_equal(again.geometry.graph.dist, first_graph.dist)


def test_a_corrupt_cache_entry_is_a_warning_and_is_recomputed(tmp_path: Path) -> None:
    load(SQUARE, epsilon=0.1, cache=tmp_path).visibility()
    entry = next(tmp_path.glob("visibility-*"))
    entry.write_bytes(entry.read_bytes()[:100])
    said: list[str] = []
    w = load(SQUARE, epsilon=0.1, cache=tmp_path, warn=said.append)
    assert w.profiles_origin.startswith("computed")
    assert len(said) == 1 and "ignoring the visibility cache" in said[0]
    entry.write_bytes(entry.read_bytes()[:100])
    with pytest.warns(BlindlocWarning, match="ignoring the visibility cache"):
        load(SQUARE, epsilon=0.1, cache=tmp_path).visibility()


def test_the_planners_data_is_cached_and_a_bad_entry_recomputed(tmp_path: Path) -> None:
    w = load(SQUARE, epsilon=0.1, cache=tmp_path)
    params = {"version": 1, "spread": 0.05}
    assert w.get("rooms", params) is None
    w.put("rooms", params, {"label": np.arange(5)})
    np.testing.assert_array_equal(load(SQUARE, epsilon=0.1, cache=tmp_path)
                                  .get("rooms", params)["label"], np.arange(5))
    assert w.get("rooms", {**params, "spread": 0.08}) is None      # other parameters
    assert load(SQUARE, epsilon=0.2, cache=tmp_path).get("rooms", params) is None
    entry = next(tmp_path.glob("planner-*"))
    entry.write_bytes(entry.read_bytes()[:100])
    said: list[str] = []
    again = load(SQUARE, epsilon=0.1, cache=tmp_path, warn=said.append)
    assert again.get("rooms", params) is None
    assert len(said) == 1 and "ignoring the planner cache" in said[0]


def test_no_cache_writes_nothing(tmp_path: Path) -> None:
    w = load(SQUARE, epsilon=0.1, cache=False)
    w.visibility()
    _ = w.geometry
    assert not (tmp_path / "xdg-cache").exists()


def test_every_map_kind_loads(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    geojson = tmp_path / "room.geojson"
    geojson.write_text(json.dumps({"type": "Polygon", "coordinates": [
        [[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]]]}))
    assert load(geojson, cache=False).map.robot_radius == pytest.approx(0.17)
    ros = load(ROS, cache=False)
    assert ros.underlay is not None and ros.underlay.grid.ndim == 2
    assert ros.map.sha256 == read_map(str(ROS)).sha256
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(SQUARE.read_bytes())))
    piped = load("-", cache=False)
    assert piped.map.sha256 == load(SQUARE, cache=False).map.sha256
    assert piped.source == "-" and load(SQUARE, cache=False).underlay is None


@pytest.mark.parametrize(("kwargs", "says"), [
    ({"epsilon": 0.0}, "--epsilon must be a positive"),
    ({"robot_radius": -1.0}, "--robot-radius must be"),
])
def test_bad_values_are_input_errors(kwargs: dict[str, float], says: str) -> None:
    with pytest.raises(InputError, match=says):
        load(SQUARE, cache=False, **kwargs)  # type: ignore[arg-type]


def test_a_missing_map_is_a_map_error(tmp_path: Path) -> None:
    with pytest.raises(MapError, match="nope.yaml: cannot read the map"):
        load(tmp_path / "nope.yaml")


def test_world_plan_is_the_core_plan_and_takes_settings_by_name() -> None:
    _, _, cells, profiles, geometry = core_world(SQUARE)
    by_hand = core_plan(cells, profiles, geometry, Settings(delta=0.01))
    w = load(SQUARE, cache=False)
    mine = w.plan(delta=0.01)
    assert [s.heading for s in mine.steps] == [s.heading for s in by_hand.steps]
    assert mine.probability == by_hand.probability and mine.settings.delta == 0.01
    assert bl.plan(w, Settings(delta=0.01)).steps == mine.steps
    with pytest.raises(InputError, match="not a planner setting"):
        w.plan(deltaa=0.01)


def test_world_simulate_is_the_core_simulation_for_a_plan_or_its_document(
        tmp_path: Path) -> None:
    w = load(SQUARE, cache=False)
    p = w.plan()
    headings = [s.heading for s in p.steps]
    by_hand = core_simulate(w.cspace, headings, 0.01, p.point, 0.05, trials=2000, seed=7)
    mine = w.simulate(p, trials=2000, seed=7)
    assert mine.success == by_hand.success and mine.ci95 == by_hand.ci95
    doc = json.loads(dumps(p, w.map, w.epsilon))
    assert w.simulate(doc, trials=2000, seed=7).success == mine.success
    # Robots localize as the plan predicts (the square's default plan: > 0.95 of them).
    assert mine.success >= 0.95


@pytest.mark.parametrize("model", ["joint", "paper"])
def test_world_track_is_the_stage_loop_written_out(model: str) -> None:
    w = load(LAB, cache=False)
    us = [-1.5708, 0.0, 0.0, 2.0]
    beliefs = w.track(us, 0.02, model)  # type: ignore[arg-type]
    p = uniform_prior(w.cells)
    j = joint_prior(p, 0.02, len(us))
    assert len(beliefs) == len(us) + 1
    for k, u in enumerate(us, start=1):
        if model == "joint":
            j = joint_step(j, w.profiles, u, k, 0.02)
            p = j.marginal()
        else:
            p = step(p, w.profiles, u, k, 0.02)
        np.testing.assert_allclose(beliefs[k], p, atol=1e-15)
        assert beliefs[k].sum() == pytest.approx(1.0, abs=1e-12)


def test_load_plan_refuses_another_map(tmp_path: Path) -> None:
    w = load(SQUARE, cache=False)
    target = tmp_path / "plan.json"
    target.write_text(dumps(w.plan(max_steps=2), w.map, w.epsilon))
    run = load_plan(str(target), str(SQUARE), cache=False)
    assert run.world.map.sha256 == w.map.sha256 and run.model == "joint"
    assert len(run.predicted()) == len(run.headings) + 1
    with pytest.raises(InputError, match="was made for the map 'square'"):
        load_plan(str(target), str(LAB), cache=False)
