"""The Monte Carlo simulator: its drives against ray shooting, its statistics, its command."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.patches import StepPatch
from PIL import Image

import blindloc.sim.simulate as simmod
from blindloc.belief.cell import within
from blindloc.cli import main
from blindloc.errors import InputError
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.paths import Geometry, path_graph
from blindloc.planning import Settings, plan_map
from blindloc.planning.planio import dumps
from blindloc.sim.simulate import Simulator, simulate, wilson
from blindloc.world import load
from tests.strategies import worlds

MAPS = Path(__file__).resolve().parent.parent / "maps"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
SQUARE = "outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\n"


@settings(max_examples=30, deadline=None)
@given(world=worlds(max_cells=40), data=st.data())
def test_drives_match_ray_shooting(world, data):  # type: ignore[no-untyped-def]
    # Brute force: Geometry.shoot decides "into the wall" with shapely, the kernel with the
    # normals of the wall (both walls, at a corner) it stands on.
    cspace, cells = world
    geo = Geometry(cspace, path_graph(cspace))
    sim = Simulator(cspace)
    starts, edges = [], []
    for _ in range(6):
        if data.draw(st.booleans()):
            i = data.draw(st.integers(0, len(cells) - 1))
            starts.append(cells.mid[i])
            edges.append(int(cells.edge[i]))
        else:
            # A vertex: the robot stands in a corner, on two walls.
            e = data.draw(st.integers(0, len(sim.a) - 1))
            starts.append(sim.a[e])
            edges.append(e)
    q = np.array(starts, dtype=np.float64)
    edge = np.array(edges, dtype=np.int64)
    heading = np.array([data.draw(st.floats(-np.pi, np.pi)) for _ in starts])
    # A heading exactly along a wall is a tie the two tests may break either way: turn it a
    # little off every wall.
    wall = np.arctan2(sim.e[:, 1], sim.e[:, 0])
    for _ in range(10):
        along = np.any(np.abs(np.sin(heading[:, None] - wall[None, :])) <= 1e-9, axis=1)
        heading[along] += 1e-3
    expected = np.array([geo.shoot(p, float(h)) for p, h in zip(q, heading, strict=True)])
    moved = sim.drive(q, edge, heading)
    assert np.allclose(q, expected, atol=1e-6)
    assert np.array_equal(moved, np.hypot(*(expected - np.array(starts)).T) > 1e-9)


def test_without_noise_every_robot_drives_straight_to_the_wall() -> None:
    cspace = configuration_space(parse_map(SQUARE, "square.yaml"), 0.05)
    out = simulate(cspace, [0.0], sigma=0.0, target=(4.0, 2.0), radius=0.05, trials=2000,
                   seed=3, keep=2000)
    start, end = out.paths[:, 0], out.paths[:, 1]
    west = start[:, 0] < 1e-9
    on_wall = np.isclose(start[:, 1], 0) | np.isclose(start[:, 1], 4) | np.isclose(start[:, 0], 4)
    # From the west wall straight east; on the other three walls the heading points into
    # (or along) the wall, so the robot stays.
    assert np.allclose(end[west & ~on_wall], np.c_[np.full((west & ~on_wall).sum(), 4.0),
                                                     start[west & ~on_wall, 1]])
    assert np.array_equal(end[on_wall], start[on_wall])
    assert out.stuck[0] == pytest.approx(on_wall.mean())
    assert out.stuck[0] == pytest.approx(0.75, abs=0.04)   # three walls of four


def test_results_do_not_depend_on_chunking(monkeypatch: pytest.MonkeyPatch) -> None:
    cspace = configuration_space(parse_map((MAPS / "lab.yaml").read_bytes(), "lab.yaml"), 0.05)
    headings = [1.0, -2.0, 0.3, 2.8]
    one = simulate(cspace, headings, 0.01, (1.0, 1.0), 0.05, trials=500, seed=7)
    monkeypatch.setattr(simmod, "CHUNK", 7)
    two = simulate(cspace, headings, 0.01, (1.0, 1.0), 0.05, trials=500, seed=7)
    assert np.array_equal(one.final, two.final) and np.array_equal(one.stuck, two.stuck)
    other = simulate(cspace, headings, 0.01, (1.0, 1.0), 0.05, trials=500, seed=8)
    assert not np.array_equal(one.final, other.final)


def test_independent_errors_match_the_seed_model_on_the_square() -> None:
    # The seed's belief update assumes independent errors of variance k sigma^2: simulated
    # with that assumption, the plan's prediction must fall inside the Monte Carlo interval.
    world = parse_map(SQUARE, "square.yaml")
    result = plan_map(world, 0.05, Settings(delta=0.01, model="paper", search="greedy"))
    cspace = configuration_space(world, 0.05)
    headings = [s.heading for s in result.steps]
    out = simulate(cspace, headings, 0.01, result.point, 0.05, trials=20_000, seed=1,
                   independent=True)
    lo, hi = out.ci95
    assert lo <= result.probability <= hi
    # Accumulated errors (the real physics) do worse than the model predicts here.
    real = simulate(cspace, headings, 0.01, result.point, 0.05, trials=20_000, seed=1)
    assert real.ci95[1] < result.probability


def test_a_start_point_inside_moves_at_once_and_outside_is_refused() -> None:
    cspace = configuration_space(parse_map(SQUARE, "square.yaml"), 0.05)
    out = simulate(cspace, [0.5], 0.01, (4.0, 3.0), 0.05, trials=100, start=(2.0, 2.0))
    assert out.stuck[0] == 0 and np.allclose(out.final[:, 0], 4.0)
    with pytest.raises(InputError, match="outside the free space"):
        simulate(cspace, [0.5], 0.01, (4.0, 3.0), 0.05, trials=10, start=(5.0, 2.0))


def test_a_stopped_drive_ends_where_the_clock_says_or_at_a_wall_first() -> None:
    # The square is 4 m across (C: its own walls, radius 0). From (1, 2) east: 3 m to the
    # wall. A stop after 1 m ends at x = 2 spread by the speed error (3% of 1 m) and the
    # stop's spread; one after 5 m meets the wall first and ends on it.
    cspace = configuration_space(parse_map(SQUARE, "square.yaml"), 0.05)
    stop = simmod.Stopping(speed_sigma=0.03, spread=0.004)
    out = simulate(cspace, [0.0, 0.0], 0.0, (2.0, 2.0), 0.05, trials=20_000, seed=2,
                   start=(1.0, 2.0), distances=[1.0, None], stopping=stop, keep=20_000)
    x = out.paths[:, 1, 0]
    assert np.allclose(out.paths[:, 1, 1], 2.0)
    assert float(np.mean(x)) == pytest.approx(2.0 + 0.03**2, abs=2e-3)
    assert float(np.std(x)) == pytest.approx(np.hypot(0.03, 0.004), rel=0.05)
    # The second stage drives to the bump from wherever the first one stopped.
    assert np.allclose(out.final, [4.0, 2.0])
    far = simulate(cspace, [0.0], 0.0, (4.0, 2.0), 0.05, trials=1000, seed=2,
                   start=(1.0, 2.0), distances=[5.0], stopping=stop)
    assert far.success == 1.0 and np.allclose(far.final, [4.0, 2.0])
    # Plans without stopped drives draw nothing more: their runs do not change.
    plain = simulate(cspace, [0.3, 2.0], 0.01, (2.0, 2.0), 0.05, trials=300, seed=4)
    none = simulate(cspace, [0.3, 2.0], 0.01, (2.0, 2.0), 0.05, trials=300, seed=4,
                    distances=[None, None], stopping=stop)
    assert np.array_equal(plain.final, none.final)
    with pytest.raises(InputError, match="one distance"):
        simulate(cspace, [0.0], 0.0, (2.0, 2.0), 0.05, trials=10, distances=[-1.0])


def test_wilson_interval() -> None:
    lo, hi = wilson(50, 100)
    assert (lo, hi) == (pytest.approx(0.4038, abs=1e-4), pytest.approx(0.5962, abs=1e-4))
    assert wilson(0, 10)[0] == 0 and wilson(10, 10)[1] == pytest.approx(1)
    assert wilson(10, 10)[0] == pytest.approx(0.7225, abs=1e-4)


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, ANSI.sub("", out), ANSI.sub("", err)


@pytest.fixture(scope="module")
def lab_plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    world = parse_map((MAPS / "lab.yaml").read_bytes(), str(MAPS / "lab.yaml"))
    path = tmp_path_factory.mktemp("plan") / "lab-plan.json"
    path.write_text(dumps(plan_map(world, 0.05, Settings(search="beam")), world, 0.05))
    return path


def test_simulate_json_reports_the_fields_and_exits_on_delta(
        capsys: pytest.CaptureFixture[str], lab_plan: Path) -> None:
    code, out, _ = run(capsys, "simulate", lab_plan, "--map", MAPS / "lab.yaml", "--trials",
                       2000, "--json", "--independent-errors")
    doc = json.loads(out)
    for key in ("trials", "success", "ci95", "predicted", "stuck", "seed"):
        assert key in doc
    assert doc["trials"] == 2000 and len(doc["stuck"]) == doc["stages"]
    assert code == (0 if doc["success"] >= 1 - doc["delta"] else 3)
    # A noisier robot fails more often, and the exit code says so.
    code, out, _ = run(capsys, "simulate", lab_plan, "--map", MAPS / "lab.yaml", "--trials",
                       2000, "--json", "--noise-scale", 8)
    assert json.loads(out)["success"] < doc["success"] and code == 3


def test_simulate_is_reproducible_and_prints_a_table(capsys: pytest.CaptureFixture[str],
                                                    lab_plan: Path) -> None:
    args = ("simulate", lab_plan, "--map", MAPS / "lab.yaml", "--trials", 500, "--seed", 4)
    first, second = run(capsys, *args, "--json")[1], run(capsys, *args, "--json")[1]
    assert first == second
    code, out, _ = run(capsys, *args)
    assert "predicted by the plan" in out and "success" in out


@pytest.mark.parametrize(("make", "says"), [
    (lambda p: p.write_text("{not json"), "not JSON"),
    (lambda p: p.write_text('{"format": "blindloc.plan/1"}'), "missing or wrong: map"),
    (lambda p: None, "cannot read the plan"),
])
def test_simulate_bad_plan_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                       make, says) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "plan.json"
    make(path)
    code, out, err = run(capsys, "simulate", path, "--map", MAPS / "lab.yaml")
    assert code == 1 and out == "" and says in err and len(err.strip().splitlines()) == 1


def test_simulate_refuses_another_map(capsys: pytest.CaptureFixture[str],
                                      lab_plan: Path) -> None:
    code, _, err = run(capsys, "simulate", lab_plan, "--map", MAPS / "square.yaml")
    assert code == 1 and "was made for the map 'lab'" in err


def test_render_writes_the_panels_asked_for(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                            lab_plan: Path) -> None:
    from PIL import Image

    from blindloc.render import figure_pixels

    out = tmp_path / "lab.png"
    code, _, err = run(capsys, "render", MAPS / "lab.yaml", "--plan", lab_plan, "-o", out,
                       "--stages", "0,2,4", "--trajectories", 3)
    assert code == 0 and "3 panels" in err
    with Image.open(out) as image:
        assert image.format == "PNG" and image.size == figure_pixels(3, 100, True)
        assert len(image.convert("RGB").getcolors(1 << 20) or []) > 10
    gif = tmp_path / "lab.gif"
    assert run(capsys, "render", MAPS / "lab.yaml", "--plan", lab_plan, "-o", gif)[0] == 0
    stages = len(json.loads(lab_plan.read_text())["steps"])
    with Image.open(gif) as image:
        assert image.format == "GIF" and 1 < image.n_frames <= stages + 1
    svg = tmp_path / "map.svg"
    assert run(capsys, "render", MAPS / "office.yaml", "-o", svg)[0] == 0
    assert svg.read_text().lstrip().startswith(("<?xml", "<svg"))


@pytest.mark.parametrize(("args", "says"), [
    (["--stages", "0,99"], "outside 0.."),
    (["--stages", "two"], "not a stage number"),
    (["-o", "x.jpg"], "must end in .png, .svg or .gif"),
    (["--animate", "-o", "x.png"], "name the output *.gif"),
])
def test_render_bad_values_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                        lab_plan: Path, args: list[str], says: str) -> None:
    if "-o" not in args:
        args = [*args, "-o", str(tmp_path / "x.png")]
    code, out, err = run(capsys, "render", MAPS / "lab.yaml", "--plan", lab_plan, *args)
    assert code == 1 and out == "" and says in err and len(err.strip().splitlines()) == 1


def test_render_png_to_stdout(lab_plan: Path) -> None:
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "blindloc.cli", "render", str(MAPS / "lab.yaml"),
                           "--plan", str(lab_plan), "-o", "-", "-q"], capture_output=True,
                          env={"PATH": "/usr/bin:/bin", "HOME": str(lab_plan.parent)},
                          check=False)
    assert done.returncode == 0 and done.stdout.startswith(b"\x89PNG\r\n\x1a\n")


def test_a_start_typed_a_hair_outside_the_wall_still_drives(lab_plan: Path) -> None:
    # 0.5 um below the south wall of the lab's C: the robot is snapped onto the wall, so
    # the first planned drive is not spent on the last half micron.
    world = parse_map((MAPS / "lab.yaml").read_bytes(), "lab.yaml")
    cspace = configuration_space(world, 0.05)
    doc = json.loads(lab_plan.read_text())
    headings = [s["heading"] for s in doc["steps"]]
    target = tuple(doc["result"]["point"])
    exact = simulate(cspace, headings, 0.01, target, 0.05, trials=200, start=(1.0, 0.17))
    off = simulate(cspace, headings, 0.01, target, 0.05, trials=200, start=(1.0, 0.1699995))
    assert exact.success == off.success and np.allclose(exact.final, off.final, atol=1e-5)


def test_a_sharp_spike_does_not_let_a_robot_through_its_wall() -> None:
    # A 0.05 degree spike: a robot 0.6 um from its tip (outside the corner tolerance) must
    # still hit the near wall, 0.5 nm above it, when it drives across the spike.
    spike = "outer: [[-2, 0], [10, 0], [0, 0.00873], [0, 1], [12, 1], [12, 3], [-2, 3]]\n"
    cspace = configuration_space(parse_map(spike, "spike.yaml"), 0.05)
    sim = Simulator(cspace)
    q = np.array([[10 - 6e-7, 0.0]])
    edge = np.array([0], dtype=np.int64)
    edge[0] = int(np.argmin(np.hypot(*(sim.a - [-2.0, 0.0]).T)))
    sim.drive(q, edge, np.array([np.pi / 2]))
    assert q[0, 1] < 1e-8
    assert cspace.polygon().buffer(1e-6).covers(
        shapely.LineString([(10 - 6e-7, 0.0), tuple(q[0])]))


@pytest.mark.parametrize(("field", "value", "says"), [
    (("model", "epsilon"), "0.05", "model.epsilon must be a finite number"),
    (("model", "sigma"), None, "model.sigma must be a finite number"),
    (("planner", "delta"), 2, "planner.delta must be a finite number in (0, 1]"),
    (("result", "probability"), "high", "result.probability"),
    (("result", "point"), [True, False], "result.point[0]"),
    (("model",), "paper", "model must be an object"),
    (("steps",), 5, "steps must be a list, got 5"),
    (("steps",), [1, 2], "steps[0] must be an object, got 1"),
    (("steps", 0, "turn"), [1], "steps[0].turn must be a finite number in [-6.28319, 6.28319]"),
    (("steps", 1, "turn"), "x", "steps[1].turn must be a finite number"),
    (("steps", 0, "heading"), 10**400, "steps[0].heading must be a finite number"),
    (("planner", "max_steps"), "40", "planner.max_steps must be an integer"),
    (("map", "options"), {"region": [10**400, 0]}, "map.options.region[0]"),
    (("initial_heading",), {"a": 1}, "initial_heading must be a finite number"),
])
def test_simulate_badly_typed_plan_fields_are_one_line(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, lab_plan: Path,
        field: tuple[str, ...], value: object, says: str) -> None:
    doc = json.loads(lab_plan.read_text())
    where = doc
    for key in field[:-1]:
        where = where[key]
    where[field[-1]] = value
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    code, out, err = run(capsys, "simulate", path, "--map", MAPS / "lab.yaml")
    assert code == 1 and out == "" and says in err and len(err.strip().splitlines()) == 1


def test_simulate_huge_heading_and_values_out_of_range(capsys: pytest.CaptureFixture[str],
                                                       tmp_path: Path, lab_plan: Path) -> None:
    text = lab_plan.read_text()
    doc = json.loads(text)
    path = tmp_path / "huge.json"
    path.write_text(text.replace(json.dumps(doc["steps"][0]["heading"]), "1" + "0" * 400, 1))
    code, _, err = run(capsys, "simulate", path, "--map", MAPS / "lab.yaml")
    assert code == 1 and "steps[0].heading" in err
    for args, says in ((["--seed", -1], "--seed must be >= 0"),
                       (["--trials", 10**10], "--trials must lie in"),
                       (["--sigma", 5, "--noise-scale", 100], "at most 10 radians"),
                       (["--plot", tmp_path / "no" / "p.png"], "no such directory")):
        code, out, err = run(capsys, "simulate", lab_plan, "--map", MAPS / "lab.yaml", *args)
        assert code == 1 and out == "" and says in err, args


def test_simulate_plot_agrees_with_the_report(capsys: pytest.CaptureFixture[str],
                                              tmp_path: Path, lab_plan: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    # Spies that pass through: what the command hands the figure, and the figure it encodes.
    import blindloc.render as render

    handed: list[tuple[np.ndarray, ...]] = []
    encoded: list[tuple[Figure, bytes]] = []
    real_plot, real_encode = render.distance_plot, render._encode

    def plot(*args: Any, **kwargs: Any) -> bytes:
        handed.append(tuple(np.asarray(a, dtype=np.float64) for a in args))
        return real_plot(*args, **kwargs)

    def encode(fig: Figure, *args: Any) -> bytes:
        encoded.append((fig, real_encode(fig, *args)))
        return encoded[-1][1]

    monkeypatch.setattr(render, "distance_plot", plot)
    monkeypatch.setattr(render, "_encode", encode)
    path = tmp_path / "d.png"
    code, out, _ = run(capsys, "simulate", lab_plan, "--map", MAPS / "lab.yaml", "--trials",
                       1000, "--json", "--plot", path, "--model", "paper")
    doc = json.loads(out)
    assert doc["prediction"] == {"model": "paper", "recomputed": True}
    (cell_distance, mass, observed, radius), = handed
    ((fig, image),) = encoded
    # An image of the figure's size, not blank: the predicted outline and the observed
    # fill (35% over white) both cover many pixels.
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size == (600, 350)
        rgb = np.asarray(im.convert("RGB")).astype(int)

    def pixels(colour: tuple[float, ...]) -> int:
        return int((np.abs(rgb - np.round(colour)).max(axis=2) <= 8).sum())

    red, blue = np.array(to_rgb("#d62728")) * 255, np.array(to_rgb("#1f77b4")) * 255
    assert pixels(tuple(red)) > 300 and pixels(tuple(0.35 * blue + 0.65 * 255)) > 1000
    # Its data are the report's: the simulated robots' distances (their share within the
    # radius is the reported success), and the paper model's belief over the cells' distances
    # from the plan's target (its mass within the radius is the reported prediction).
    assert radius == pytest.approx(doc["radius"]) and len(observed) == doc["trials"]
    assert np.mean(observed <= radius) == doc["success"]
    assert np.quantile(observed, [0.5, 0.9, 0.99]).tolist() == \
        [doc["distance"][q] for q in ("p50", "p90", "p99")]
    world = load(MAPS / "lab.yaml", cache=False)
    cells, plan_doc = world.cells, json.loads(lab_plan.read_text())
    target = tuple(plan_doc["result"]["point"])
    np.testing.assert_allclose(cell_distance, np.hypot(*(cells.mid - target).T), atol=1e-12)
    headings = [step["heading"] for step in plan_doc["steps"]]
    np.testing.assert_allclose(mass, world.track(headings, doc["sigma"], "paper")[-1],
                               atol=1e-12)
    assert within(mass, cells, target, doc["radius"]) == pytest.approx(doc["predicted"],
                                                                      abs=1e-12)
    # And the figure draws those data: each curve is its histogram over the plot's bins, the
    # dashed line stands at the radius, the legend quotes the report.
    (ax,) = fig.axes
    curves = {p.get_label().split()[0]: p.get_data() for p in ax.patches
              if isinstance(p, StepPatch)}
    edges = curves["observed,"].edges
    assert edges[0] == pytest.approx(radius / 20) and np.all(np.diff(np.log(edges)) > 0)
    assert edges[-1] > max(observed.max(), cell_distance.max())
    np.testing.assert_allclose(curves["observed,"].values, np.histogram(
        np.clip(observed, edges[0], edges[-1]), edges)[0] / len(observed), atol=1e-12)
    np.testing.assert_allclose(curves["predicted"].values, np.histogram(
        np.clip(cell_distance, edges[0], edges[-1]), edges, weights=mass)[0] / mass.sum(),
        atol=1e-12)
    np.testing.assert_array_equal(curves["predicted"].edges, edges)
    assert [line.get_xdata()[0] for line in ax.lines] == [radius]
    legend = " ".join(t.get_text() for t in ax.get_legend().get_texts())
    assert f"observed, 1000 trials (fraction <= eps = {doc['success']:.3f})" in legend
    # The file is that figure.
    assert path.read_bytes() == image
    code, out, _ = run(capsys, "simulate", lab_plan, "--map", MAPS / "lab.yaml", "--trials",
                       1000, "--json")
    stored = json.loads(lab_plan.read_text())["result"]["probability"]
    assert json.loads(out)["predicted"] == stored


def test_a_sweep_is_the_grid_of_single_simulations_and_the_plan_records_its_lines(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    plan = tmp_path / "lab.json"
    code, _, err = run(capsys, "plan", MAPS / "lab.yaml", "-o", plan, "--verify", 2000)
    assert code == 0 and "robustness: success stays >= 0.9" in err
    doc = json.loads(plan.read_text())
    r = doc["robustness"]
    assert (r["trials"], r["seed"], r["threshold"]) == (2000, 1, pytest.approx(0.9))
    code, out, _ = run(capsys, "simulate", plan, "--map", MAPS / "lab.yaml", "--trials", 2000,
                       "--sweep", "--json")
    grid = json.loads(out)
    assert grid["noise_scales"] == [0.5, 1.0, 1.5, 2.0, 3.0]
    assert grid["biases"] == [-0.03, -0.01, 0.0, 0.01, 0.03]
    # The same seed and trials: the grid's lines are the plan's, point for point.
    column = grid["biases"].index(0.0)
    assert [[s, row[column]] for s, row in zip(grid["noise_scales"], grid["success"],
                                                strict=True)] == r["noise"]
    assert [[b, p] for b, p in zip(grid["biases"], grid["success"][1], strict=True)] == \
        r["bias_line"]
    assert (grid["noise_scale"], grid["bias"]) == (r["noise_scale"], r["bias"])
    assert code == (0 if grid["success"][1][column] >= 0.95 else 3)
    # One point of the grid by hand: a robot that turns 3% too far.
    code, out, _ = run(capsys, "simulate", plan, "--map", MAPS / "lab.yaml", "--trials", 2000,
                       "--bias", 0.03, "--json")
    single = json.loads(out)
    assert single["success"] == grid["success"][1][-1] and single["bias"] == 0.03
    # The lab's default plan leans on shallow drives that a 3% bias spoils.
    assert single["success"] < 0.9 and code == 3
    code, out, _ = run(capsys, "simulate", plan, "--map", MAPS / "lab.yaml", "--trials", 500,
                       "--sweep")
    assert "bias +3%" in out and "noise scale" in out


@pytest.mark.parametrize(("args", "says"), [
    (["--bias", "0.7"], "--bias must lie in -0.5..0.5"),
    (["--bias", "nan"], "--bias: expected finite numbers"),
    (["--sweep", "--bias", "0.01"], "--sweep sets the noise scale and the bias itself"),
    (["--sweep", "--noise-scale", "2"], "--sweep sets the noise scale"),
])
def test_bias_and_sweep_mistakes_are_one_line(capsys: pytest.CaptureFixture[str],
                                               lab_plan: Path, args: list[str],
                                               says: str) -> None:
    code, _, err = run(capsys, "simulate", lab_plan, "--map", MAPS / "lab.yaml", *args)
    assert code == 1 and says in err and "Traceback" not in err


def test_blocks_of_robots_give_the_same_numbers_on_any_number_of_processes(
        capsys: pytest.CaptureFixture[str], lab_plan: Path) -> None:
    w = load(MAPS / "lab.yaml")
    doc = json.loads(lab_plan.read_text())
    trials = 2 * simmod.BLOCK + 5_000
    one = w.simulate(doc, trials, seed=3, bias_sigma=0.01, jobs=1)
    two = w.simulate(doc, trials, seed=3, bias_sigma=0.01, jobs=2)
    for name in ("final", "distance", "stuck"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    assert one.success == two.success and one.trials == trials
    # Block 0 is the run of up to BLOCK robots, as it always was; the next blocks draw anew.
    first = w.simulate(doc, simmod.BLOCK, seed=3, bias_sigma=0.01)
    np.testing.assert_array_equal(one.final[:simmod.BLOCK], first.final)
    assert not np.array_equal(one.final[simmod.BLOCK:2 * simmod.BLOCK], first.final)
    # The stuck shares are those of every robot: the blocks' weighted by their sizes.
    assert np.all((0 <= one.stuck) & (one.stuck <= 1))
    assert abs(one.success - first.success) < 4 * first.half_width
    # On the command line: --jobs changes nothing of what is printed.
    outs = []
    for jobs in (1, 2):
        code, out, _ = run(capsys, "simulate", lab_plan, "--map", MAPS / "lab.yaml",
                           "--trials", trials, "--json", "--jobs", jobs)
        outs.append(out)
    assert outs[0] == outs[1] and json.loads(outs[0])["trials"] == trials
    code, out, err = run(capsys, "simulate", lab_plan, "--map", MAPS / "lab.yaml",
                         "--jobs", -1)
    assert code == 1 and "--jobs must be >= 0" in err
