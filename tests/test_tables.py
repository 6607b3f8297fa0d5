"""The benchmark tables print what their commands print: one row of each, run through the CLI.

Every table in README.md, docs/results.md and docs/models.md names the ``blindloc plan`` and
``blindloc simulate`` options its rows were made with (benchmarks/*_table.py make them), and
its first column names the map as it is typed, with any option of its own
(``turtlebot3-world -r 0.105``). Here one row of each table, on a small map, is made again
by the CLI itself, in-process and with a cache of the test's own, and compared as the table
formats it: stages, predicted probability, verification and simulated success. A table made
by a private copy of the pipeline, or left behind by a change to the planner, fails here.
(The closed-loop tables on Willow Garage and the two-stage bound plan nothing.)
"""

from __future__ import annotations

import io
import json
import re
import shlex
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import pytest

from benchmarks.shipped import MAPS
from blindloc.cli import main
from blindloc.world import bundled_maps

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results.md"
MODELS = ROOT / "docs" / "models.md"


def between(page: Path, marker: str) -> str:
    """The text a table script filled in between a page's ``marker`` comments."""
    found = re.search(rf"<!-- {re.escape(marker)} -->\n(.*?)<!-- /{re.escape(marker)} -->",
                      page.read_text(), flags=re.S)
    assert found is not None, f"{page.name} has no {marker} markers"
    return found[1]


def rows(text: str) -> list[list[str]]:
    """The body rows of the Markdown tables in ``text``, as lists of stripped cells."""
    lines = text.splitlines()
    rule = re.compile(r"\|(\s*:?-+:?\s*\|)+")
    # A header is the line above a rule; neither is a row.
    heads = {i - 1 for i, line in enumerate(lines) if rule.fullmatch(line)}
    return [[c.strip() for c in line.strip().strip("|").split("|")]
            for i, line in enumerate(lines)
            if line.startswith("|") and i not in heads and not rule.fullmatch(line)]


def row(page: Path, marker: str, *lead: str) -> list[str]:
    """The one row of a page's table whose first cells are ``lead``."""
    found = [r for r in rows(between(page, marker)) if r[:len(lead)] == list(lead)]
    assert len(found) == 1, f"{page.name} ({marker}): {len(found)} rows start with {lead}"
    return found[0]


def p4(x: float) -> str:
    """A probability as every table prints one."""
    return f"{x:.4f}"


def pm(out: dict[str, Any]) -> str:
    """A simulated success and half its 95% interval, as the tables print them."""
    return f"{out['success']:.4f} ± {out['ci95']:.4f}"


class CLI:
    """``blindloc plan`` and ``blindloc simulate`` in-process, each run once per arguments."""

    def __init__(self, folder: Path) -> None:
        self.folder, self.cache = folder, folder / "cache"
        self.plans: dict[tuple[str, ...], tuple[dict[str, Any], Path]] = {}
        self.runs: dict[tuple[str, ...], dict[str, Any]] = {}

    def plan(self, *args: str) -> tuple[dict[str, Any], Path]:
        """The plan ``blindloc plan ARGS`` writes, and its file."""
        if args not in self.plans:
            out = self.folder / f"plan-{len(self.plans)}.json"
            code = main(["plan", *args, "-q", "--cache-dir", str(self.cache), "-o", str(out)])
            assert code in (0, 3), f"blindloc plan {shlex.join(args)}: exit {code}"
            self.plans[args] = json.loads(out.read_text()), out
        return self.plans[args]

    def simulate(self, plan: tuple[str, ...], *args: str) -> dict[str, Any]:
        """What ``blindloc simulate PLAN --map MAP ARGS --json`` prints of plan ``plan``."""
        key = (*plan, "//", *args)
        if key not in self.runs:
            _, path = self.plan(*plan)
            text = io.StringIO()
            with redirect_stdout(text):
                code = main(["simulate", str(path), "--map", plan[0], *args, "--json", "-q",
                             "--cache-dir", str(self.cache)])
            assert code in (0, 3), f"blindloc simulate ... {shlex.join(args)}: exit {code}"
            self.runs[key] = json.loads(text.getvalue())
        return self.runs[key]


@pytest.fixture(scope="module")
def cli(tmp_path_factory: pytest.TempPathFactory) -> CLI:
    return CLI(tmp_path_factory.mktemp("tables"))


def plan_columns(doc: dict[str, Any]) -> list[str]:
    """Stages and predicted probability of a plan, as the tables print them."""
    return [str(len(doc["steps"])), p4(doc["result"]["probability"])]


def seed7(cli: CLI, plan: tuple[str, ...], *args: str) -> dict[str, Any]:
    """The tables' fresh check of a plan: 20,000 robots, seed 7."""
    return cli.simulate(plan, "--trials", "20000", "--seed", "7", *args)


#: The tables whose first column is the map, and the sweep (a grid under each map's name).
MAP_TABLES = [(README, "summary"), (MODELS, "models"), (RESULTS, "simulation"),
              (RESULTS, "start"), (RESULTS, "goals"), (RESULTS, "goals-online"),
              (RESULTS, "promise"), (RESULTS, "arcs"),
              (RESULTS, "sweep"), (RESULTS, "robust"), (RESULTS, "clock"),
              (RESULTS, "clock-many"),
              *((RESULTS, f"outofbox-grid-{name}") for name in MAPS)]


@pytest.mark.parametrize(("page", "marker"), MAP_TABLES,
                         ids=[marker for _, marker in MAP_TABLES])
def test_every_row_names_its_map_as_the_cli_takes_it(page: Path, marker: str) -> None:
    kinds = {m.name: m.kind for m in bundled_maps()}
    text = between(page, marker)
    named = re.findall(r"^\*\*(.+?)\*\* \(", text, flags=re.M) if marker == "sweep" \
        else [r[0] for r in rows(text)]
    assert named
    for cell in named:
        name, *options = shlex.split(cell)
        assert name in kinds, f"{page.name} ({marker}): {cell!r} is no map's name"
        # A ROS grid carries no robot radius: the row must say which one it was planned for,
        # or it is not what `blindloc plan NAME` (a Roomba's 0.17 m) prints.
        if kinds[name] == "ROS grid" or options:
            assert len(options) == 2 and options[0] == "-r" and float(options[1]) > 0, cell


def test_the_readme_summary_is_blindloc_plan(cli: CLI) -> None:
    got = row(README, "summary", "square")
    plan = ("square",)
    doc, _ = cli.plan(*plan)
    assert got[1:4] == [*plan_columns(doc), pm(seed7(cli, plan))]


def test_the_model_table_is_blindloc_plan_with_each_model(cli: CLI) -> None:
    got = row(MODELS, "models", "square")
    paper = ("square", "--model", "paper", "--verify", "0")
    joint = ("square",)
    assert got[1:4] == [*plan_columns(cli.plan(*paper)[0]), pm(seed7(cli, paper))]
    assert got[5:8] == [*plan_columns(cli.plan(*joint)[0]), pm(seed7(cli, joint))]


@pytest.mark.parametrize(("search", "options"), [
    ("paper", ("--model", "paper", "--search", "greedy", "--verify", "0")),
    ("default: joint model, auto", ()),
])
def test_the_planner_results_are_blindloc_plan_at_delta_001(
        cli: CLI, search: str, options: tuple[str, ...]) -> None:
    got = row(RESULTS, "results", "4 x 4 m square (point robot)", search)
    doc, _ = cli.plan("square", "--delta", "0.01", *options)
    assert got[2:4] == plan_columns(doc)


def test_the_simulation_table_is_blindloc_simulate(cli: CLI) -> None:
    got = row(RESULTS, "simulation", "square", "greedy")
    plan = ("square", "--model", "paper", "--search", "greedy", "--verify", "0")
    checks = [cli.simulate(plan, "--trials", "20000", "--seed", "1", *extra)
              for extra in ((), ("--independent-errors",), ("--noise-scale", "2"))]
    assert got[2:] == [*plan_columns(cli.plan(*plan)[0]), *map(pm, checks)]


def test_the_start_table_is_blindloc_plan_start_anywhere(cli: CLI) -> None:
    got = row(RESULTS, "start", "square", "anywhere", "0")
    plan = ("square", "--start", "anywhere")
    doc, _ = cli.plan(*plan)
    out = seed7(cli, plan)
    assert got[3:7] == [*plan_columns(doc), p4(doc["verified"]["success"]), pm(out)]
    assert got[8] == ("yes" if doc["result"]["localized"] else "no")


def test_the_goal_table_is_blindloc_plan_goal(cli: CLI) -> None:
    got = row(RESULTS, "goals", "lab", "south wall, 0.73 m from a corner")
    plan = ("lab", "--goal", "3.2,0.2")
    doc, _ = cli.plan(*plan)
    stopped = sum("distance" in st for st in doc["steps"])
    assert got[3:8] == [str(len(doc["steps"])), str(stopped), p4(doc["result"]["probability"]),
                        p4(doc["verified"]["success"]), pm(seed7(cli, plan))]


def test_the_promise_table_is_blindloc_plan_delta(cli: CLI) -> None:
    got = row(RESULTS, "promise", "square", "0.01")
    plan = ("square", "--delta", "0.01")
    doc, _ = cli.plan(*plan)
    assert got[2:6] == [*plan_columns(doc), p4(doc["verified"]["success"]),
                        pm(seed7(cli, plan))]
    assert got[9] == ("yes" if doc["result"]["localized"] else "no")


def test_the_arcs_table_simulates_the_default_plan(cli: CLI) -> None:
    got = row(RESULTS, "arcs", "square")
    assert got[4] == p4(seed7(cli, ("square",))["success"])


def test_the_sweep_is_blindloc_simulate_sweep(cli: CLI) -> None:
    text = between(RESULTS, "sweep")
    doc, _ = cli.plan("square")
    block = re.search(r"\*\*square\*\* \((\d+) stages\)\.(.*?)\n\n(.*?)(?:\n\n|\Z)", text,
                      flags=re.S)
    assert block is not None
    assert block[1] == str(len(doc["steps"]))
    r = doc["robustness"]
    assert f"noise x{r['noise_scale']} and bias +-{100 * r['bias']:g}%" in block[2]
    grid = seed7(cli, ("square",), "--sweep")
    table = rows(block[3])
    assert [t[0] for t in table] == [f"{s:g}" for s in grid["noise_scales"]]
    assert [t[1:] for t in table] == [[p4(p) for p in line] for line in grid["success"]]


@pytest.mark.parametrize(("kind", "options"), [
    ("default", ()), ("--bias-sigma 0.02", ("--bias-sigma", "0.02"))])
def test_the_robust_table_is_blindloc_plan_bias_sigma(
        cli: CLI, kind: str, options: tuple[str, ...]) -> None:
    got = row(RESULTS, "robust", "square", kind)
    plan = ("square", *options)
    doc, _ = cli.plan(*plan)
    biased = [p4(seed7(cli, plan, "--bias", b, "--bias-sigma", "0")["success"])
              for b in ("-0.02", "0", "0.02")]
    assert got[2:7] == [*plan_columns(doc), *biased]


def test_the_clock_table_is_blindloc_simulate_online(cli: CLI) -> None:
    # The 3% row (its first cells vary: the speed error is the fourth column).
    lines = [r for r in rows(between(RESULTS, "clock")) if r[0] == "square" and r[3] == "3%"]
    assert len(lines) == 1
    got = lines[0]
    plan = ("square", "--delta", "0.01")
    doc, _ = cli.plan(*plan)
    online = cli.simulate(plan, "--online", "--trials", "20", "--seed", "7",
                          "--speed-sigma", "0.03", "--latency-sigma", "0.02", "--spin-prior", "0",
                          "--speed-prior", "0")
    lo, hi = online["ci95_interval"]
    assert got[1:3] == [str(len(doc["steps"])), p4(seed7(cli, plan)["success"])]
    assert got[4:8] == [f"{online['stages_median']:g}", f"{online['stages_p95']:.0f}",
                        f"{online['localized']:.3f}",
                        f"{online['success']:.3f} ({lo:.3f} .. {hi:.3f})"]


def test_the_many_robot_clock_table_is_blindloc_simulate_map_online(tmp_path: Path) -> None:
    # Its rows are the command its intro gives, robot for robot: four robots of the square
    # here (the table's 400 a map take half an hour), then the table's own rows.
    from benchmarks.clock_table import MANY, many

    got = rows(many(4, ["square"], jobs=1))[0]
    text = io.StringIO()
    with redirect_stdout(text):
        code = main(["simulate", "square", "--online", "--trials", "4", "--seed", "7",
                     "--speed-sigma", "0.03", "--latency-sigma", "0.02", "--spin-prior", "0",
                     "--speed-prior", "0", "--json", "-q", "--cache-dir", str(tmp_path)])
    out = json.loads(text.getvalue())
    assert code == 0
    assert got[2] == f"{out['localized']:.3f}" and got[4] == str(out["wrong"])
    assert got[5] == f"{out['stages_median']:g} / {out['stages_p95']:.0f}"
    table = rows(between(RESULTS, "clock-many"))
    assert {r[0].split()[0] for r in table} == set(MAPS)
    for r in table:
        right, of = (int(v) for v in r[3].split(" (")[0].split(" of "))
        assert r[1] == str(MANY) and of == round(float(r[2]) * MANY) and right + int(r[4]) == of


def test_the_out_of_the_box_table_runs_what_its_command_runs(tmp_path: Path) -> None:
    # One robot (its table runs blocks of them): the command its intro gives, as the CLI
    # runs it, ends as the table's block does.
    from benchmarks.outofbox_table import BLOCK, block

    # Seed 1's robot, of the first seeds one of the quickest to localize (16 stages).
    got = block("lab", 1, 1, None, cache=False)
    text = io.StringIO()
    with redirect_stdout(text):
        code = main(["simulate", "lab", "--online", "--trials", "1", "--seed", "1", "--bias",
                     "-0.15,0.15", "--speed-bias", "-0.1,0.1", "--delta", "0.01",
                     "--max-stages", "30", "--json", "-q", "--cache-dir", str(tmp_path)])
    out = json.loads(text.getvalue())
    assert code == 0 and out["calibration_stages"] == 6 and BLOCK >= 1
    assert (out["stages_median"], out["localized"]) == (got.stages[0], float(got.localized[0]))
    assert out["spin_error"]["p50"] == pytest.approx(got.spin_error[0], rel=1e-9)


def test_the_offices_table_is_blindloc_plan_on_the_generated_offices(cli: CLI,
                                                                     tmp_path: Path) -> None:
    from benchmarks.offices import write

    table = rows(between(RESULTS, "offices"))
    assert len(table) >= 10
    # Drawn as the table's maps were: the generator's maps are the rows' maps.
    (path,) = write(tmp_path, 5, 1)
    doc, _ = cli.plan(str(path), "--delta", "0.01")
    name, cells, stages, predicted, simulated, localized, _ = row(RESULTS, "offices", "office-5")
    assert [stages, predicted] == plan_columns(doc)
    assert simulated == p4(doc["verified"]["success"])
    assert localized == ("yes" if doc["result"]["localized"] else "no")
    assert all(600 <= int(r[1]) <= 1200 for r in table)
