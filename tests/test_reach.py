"""Goals anywhere: corner pushes, drives the clock stops, and the quadrature that predicts them."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import shapely

from blindloc.cli import main
from blindloc.errors import InputError
from blindloc.planning import Settings, quadrature, reach
from blindloc.planning import onward as onward_mod
from blindloc.robot import oi
from blindloc.robot.emulator import Emulator, Pose, PtyServer
from blindloc.sim.simulate import Simulator, Stopping
from blindloc.world import World
from tests.test_robot import FakeClock, virtual_link

CREATE2 = oi.MODELS["create2"]

MAPS = Path(__file__).resolve().parents[1] / "maps"


def test_the_corners_are_the_concave_vertices_with_the_cells_that_touch_them(lab: World) -> None:
    found = reach.corners(lab.cspace, lab.cells)
    # The lab's C: four room corners, two each side of the pillar notch, the L's inner
    # corner, the alcove's two and the corner at the foot of the L (the pillar's own
    # corners and the L's outer one are convex).
    assert len(found) == 9
    for c in found:
        a, b = c.cells
        assert np.allclose(lab.cells.end[a], c.point) and np.allclose(lab.cells.start[b], c.point)
        # The free space lies left of both walls: a step into the corner's bisector is in C.
        into = np.asarray(c.out) - np.asarray(c.into)
        probe = np.asarray(c.point) + 0.01 * into / np.hypot(*into)
        assert lab.cspace.polygon().contains(shapely.Point(probe))


def test_pushes_gather_the_robots_of_a_corners_cells_at_its_vertex(lab: World) -> None:
    sim = Simulator(lab.physics, snap=lab.snap)
    c = min(reach.corners(lab.cspace, lab.cells), key=lambda c: math.dist(c.point, (4.83, 0.17)))
    p = np.zeros(len(lab.cells))
    p[list(c.cells)] = 0.5
    sd = 0.06
    robots = quadrature.draw(sim, lab.cells, p, None, sd, seed=1, n=4000)
    before = np.hypot(*(robots.q - np.asarray(c.point)).T)
    assert np.median(before) > 0.03   # spread along the two cells
    places = quadrature.play(sim, robots, tuple(reach._pushes(c, reach.tilt(sd), 2)), 0.01,
                        Stopping(), seed=2)
    after = np.hypot(*(places[-1] - np.asarray(c.point)).T)
    # Each push lands tan(tilt) as far from the vertex; a heading error past the tilt
    # leaves a robot where it was (about 1 in 700 per push here).
    assert np.quantile(after, 0.99) < 1e-3 and np.mean(after < 0.05) > 0.995


@pytest.mark.parametrize("goal", [(3.2, 0.2), (4.4, 1.2)], ids=["mid-wall", "open"])
def test_a_goal_plans_prediction_is_what_the_physics_gives(lab: World,
                                                           goal: tuple[float, float]) -> None:
    # The whole plan simulated (localizing from a uniform start, pushes, stopped drives)
    # against the endgame's quadrature from the model's belief.
    made = lab.plan(Settings(goal=goal), verify=20_000)
    assert made.point == goal and made.verified is not None
    stopped = [st.distance for st in made.steps if st.distance is not None]
    assert stopped and all(d > 0 for d in stopped)
    v = made.verified
    assert abs(made.probability - v.success) <= max(0.01, 2 * (v.ci95[1] - v.ci95[0]) / 2)
    doc = json.loads(lab.plan_json(made))
    assert doc["result"]["point"] == list(goal) and doc["model"]["speed_sigma"] == 0.03
    assert [st.get("distance") for st in doc["steps"]] == [st.distance for st in made.steps]
    # The document simulates as the plan does.
    again = lab.simulate(doc, 20_000, 1)
    assert again.success == pytest.approx(v.success, abs=1e-12)
    if goal == (3.2, 0.2):
        # 0.73 m along the wall from the corner at (2.47, 0.17): the stops' spread alone
        # (the best n, sqrt(2 * 3% * 0.73 m * 1 cm) = 2.1 cm along) allows about 0.94.
        assert v.success >= 0.9


def test_a_speed_known_only_to_a_spread_is_in_the_prediction_and_in_the_physics(
        lab: World) -> None:
    # A closed loop's learnt speed, 2% uncertain: each robot's stopped drives all go one
    # factor 1 + b too far, b ~ N(0, 0.02^2). The quadrature and the whole plan simulated
    # draw it alike, and 0.73 m along the wall it costs the goal several hundredths.
    # The quadrature's 4,096 robots have a std. dev. of their own (0.005 at 0.88).
    made = lab.plan(Settings(goal=(3.2, 0.2), stopping=Stopping(speed_sd=0.02)), verify=20_000)
    v = made.verified
    assert v is not None and abs(made.probability - v.success) <= 0.015
    assert made.probability < 0.92 and v.success < 0.92
    with pytest.raises(InputError, match="speed factor's spread"):
        Stopping(speed_sd=-0.01)


def test_the_goal_plan_of_a_closed_loop_carries_its_speed_estimates_spread() -> None:
    o = onward_mod.Onward(np.ones(4) / 4, 0.3, 0.01, 0.02, -0.05, 0.015)
    s = onward_mod.onward_settings(o, Settings(goal=(1.0, 1.0)))
    assert s.stopping.speed_sd == 0.015 and s.stopping.speed_sigma == Stopping().speed_sigma
    assert (s.initial_heading, s.initial_sigma) == (0.3, 0.01)
    # Commanded for the estimated speed: 5% slow, so told 1/0.95 as far.
    plan = SimpleNamespace(steps=[SimpleNamespace(turn=0.5, distance=1.9),
                                  SimpleNamespace(turn=-1.0, distance=None)])
    assert onward_mod.commands(plan, o) == [(0.5 / 1.02, pytest.approx(1.9 / 0.95)),  # type: ignore[arg-type]
                                            (-1.0 / 1.02, None)]


def test_executing_a_goal_plan_drives_the_emulator_to_the_goal(
        lab: World, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    # blindloc plan --goal, then blindloc execute on the emulated robot: a heading error,
    # a 3% speed error and a latency, as the nominal profile says.
    plan, log = tmp_path / "plan.json", tmp_path / "run.jsonl"
    goal = (3.2, 0.2)
    assert main(["plan", str(MAPS / "lab.yaml"), "--goal", "3.2,0.2", "-o", str(plan), "-q",
                 "--verify", "0", "--no-cache"]) in (0, 3)
    clock = FakeClock()
    monkeypatch.setattr("blindloc.cli.robot.SystemClock", lambda: clock)
    emu = Emulator(lab.physics, Pose(1.0, 0.17, 0.0), CREATE2, sigma=0.01, seed=4,
                   speed_sigma=0.03, latency=0.1, latency_sigma=0.05, snap=lab.snap)
    server = PtyServer(emu, clock.now, 115200).start()
    virtual_link(clock, server, monkeypatch)
    try:
        code = main(["execute", str(plan), "--port", server.path, "--yes", "--log", str(log),
                     "-q"])
        server.settle()
    finally:
        server.close()
    assert code == 0, capsys.readouterr().err
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    doc = json.loads(plan.read_text())
    stopped = [r for r, st in zip(rows, doc["steps"], strict=True) if "distance" in st]
    # The stopped drives ran their time and met no wall.
    assert stopped and all(r["bumps"] == 0 and r["drive_s"] == pytest.approx(r["stop_s"], abs=1e-3)
                           for r in stopped), json.dumps(stopped)
    assert math.hypot(emu.pose.x - goal[0], emu.pose.y - goal[1]) <= 2 * 0.05


def test_localize_drives_on_to_the_goal_with_the_rates_it_learnt(
        lab: World, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    # An uncalibrated robot (it spins 7% fast) localizes from the map alone, then drives
    # on to a point in the open, 0.6 m from the east wall: its turns are only right if it
    # uses the spin rate it learnt, and the last leg only if it knows its heading error.
    clock = FakeClock()
    monkeypatch.setattr("blindloc.cli.closed.SystemClock", lambda: clock)
    emu = Emulator(lab.physics, Pose(1.0, 0.17, 0.0), CREATE2, sigma=0.01, seed=6,
                   rate_error=0.07, speed_sigma=0.03, latency=0.1,
                   latency_sigma=0.05, snap=lab.snap)
    server = PtyServer(emu, clock.now, 115200).start()
    virtual_link(clock, server, monkeypatch)
    log = tmp_path / "run.jsonl"
    goal = (4.4, 1.2)
    try:
        code = main(["localize", str(MAPS / "lab.yaml"), "--port", server.path, "--yes",
                     "--log", str(log), "--goal", "4.4,1.2", "-q"])
        server.settle()
    finally:
        server.close()
    assert code in (0, 3), capsys.readouterr().err
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    onward = [r for r in rows if r.get("record") == "goal"]
    final = [r for r in rows if r.get("record") == "goal-final"]
    assert onward and any("stop_s" in r for r in onward) and final
    assert final[0]["goal"] == list(goal) and final[0]["predicted"] > 0.7
    assert math.hypot(emu.pose.x - goal[0], emu.pose.y - goal[1]) <= 2 * 0.05


def test_simulate_online_drives_the_localized_robots_on_to_the_goal(
        capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["simulate", str(MAPS / "lab.yaml"), "--online", "--goal", "3.0,0.2",
                 "--trials", "4", "--seed", "2", "--json", "--spin-prior", "0",
                 "--speed-prior", "0", "--no-cache", "-q"])
    report = json.loads(capsys.readouterr()[0])
    assert report["goal"] == [3.0, 0.2] and report["goal_stages_median"] > 0
    assert report["reached"] >= 0.75 and code == (0 if report["passed"] else 3)
    # Without --online the option is refused.
    assert main(["simulate", str(MAPS / "lab.yaml"), "--goal", "3.0,0.2"]) == 1


def test_execute_online_of_a_goal_plan_drives_on_to_its_goal(
        lab: World, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    plan, log = tmp_path / "plan.json", tmp_path / "run.jsonl"
    assert main(["plan", str(MAPS / "lab.yaml"), "--goal", "3.0,0.2", "-o", str(plan), "-q",
                 "--verify", "0", "--no-cache"]) in (0, 3)
    clock = FakeClock()
    monkeypatch.setattr("blindloc.cli.robot.SystemClock", lambda: clock)
    emu = Emulator(lab.physics, Pose(4.83, 1.5, 0.0), CREATE2, sigma=0.01, seed=8,
                   speed_sigma=0.03, latency=0.1, latency_sigma=0.05, snap=lab.snap)
    server = PtyServer(emu, clock.now, 115200).start()
    virtual_link(clock, server, monkeypatch)
    try:
        # The rates known: the test is of the drive on, not of learning them.
        code = main(["execute", str(plan), "--online", "--map", str(MAPS / "lab.yaml"),
                     "--port", server.path, "--yes", "--log", str(log), "-q",
                     "--spin-prior", "0", "--speed-prior", "0"])
        server.settle()
    finally:
        server.close()
    assert code == 0, capsys.readouterr().err
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r for r in rows if r.get("record") == "goal"]
    assert math.hypot(emu.pose.x - 3.0, emu.pose.y - 0.2) <= 2 * 0.05
