"""Robots put down anywhere, facing roughly the right way, and plans that end at a goal.

``make results`` runs this after the other tables. For every shipped map the default planner
(``blindloc plan MAP``: verified by 20,000 simulated robots, seed 1) plans for a robot put
down anywhere (``--start anywhere``), for one against a wall whose heading is known to
within 0.05 rad (``--initial-heading-sigma 0.05``), and for both at once; each plan is then
simulated afresh (20,000 robots, seed 7: not the planner's own check) under the conditions
it was made for. The goal table plans the office with one goal per room and the lab with
two. docs/results.md holds both (``start`` and ``goals`` markers).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from benchmarks.markers import fill
from benchmarks.shipped import MAPS, label, world
from blindloc.planning import Plan, Settings
from blindloc.world import World

ROOT = Path(__file__).resolve().parent.parent
#: (start, initial heading sigma) of each condition.
CONDITIONS = [("anywhere", 0.0), ("boundary", 0.05), ("anywhere", 0.05)]
TRIALS = 20_000
SEED = 7
#: The goals: map, what the place is, the point (metres).
GOALS = [
    ("office", "west room: the south-west corner", (0.1, 0.1)),
    ("office", "SE room: mid-wall, between the cabinet and the east wall", (11.7, 0.05)),
    ("office", "NE room: beside door 2, east of the opening", (8.95, 4.6)),
    ("office", "NE room: its south-west corner, 1.45 m from door 3", (5.1, 4.6)),
    ("lab", "the south-west corner", (0.1, 0.1)),
    ("lab", "the corner at the foot of the L-shaped block", (4.9, 2.5)),
]


def _row(world: World, made: Plan, seconds: float) -> list[str]:
    out = world.simulate(made, TRIALS, SEED)
    v = made.verified
    checked = "-" if v is None else f"{v.success:.4f}"
    return [str(len(made.steps)), f"{made.probability:.4f}", checked,
            f"{out.success:.4f} ± {out.half_width:.4f}",
            f"{out.success - made.probability:+.4f}", "yes" if made.localized else "no",
            f"{seconds:.1f}"]


def starts() -> str:
    """The start-anywhere and rough-heading table."""
    head = ("| map | start | initial sigma | stages | predicted | verified | simulated "
            "| difference | localized | seconds |")
    lines = [head, "|---|---|---:|---:|---:|---:|---:|---:|---|---:|"]
    for name in MAPS:
        w = world(name)
        w.visibility()
        for start, initial in CONDITIONS:
            t0 = time.perf_counter()
            made = w.plan(Settings(start=start, initial_sigma=initial))  # type: ignore[arg-type]
            row = _row(w, made, time.perf_counter() - t0)
            lines.append(f"| {label(name)} | {start} | {initial:g} | " + " | ".join(row) + " |")
            print(lines[-1], flush=True)
    intro = ("The default planner for a robot put down anywhere in the free space (uniformly "
             "by area), for one against a wall whose initial heading is off by N(0, 0.05^2) "
             "(about 3 degrees), and for both: `blindloc plan MAP --start START "
             "--initial-heading-sigma S`, MAP as in the first column. *verified*: the "
             "planner's own simulation "
             "(20,000 robots, seed 1; a plan counts as localized only if it confirms the "
             f"prediction); *simulated*: {TRIALS:,} robots afresh (seed {SEED}) under the "
             f"plan's conditions (`blindloc simulate PLAN --map MAP --trials {TRIALS} --seed "
             f"{SEED}`), ± half the 95% interval; *difference*: simulated minus "
             "predicted. Seconds: planning, verification and robustness, the default --jobs, "
             "this 2-core machine (`python -m benchmarks.start_table`).")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def goals() -> str:
    """The goal table: stages and success per goal."""
    lines = ["| map | goal | point | cell | stages | predicted | verified | simulated "
             "| difference | localized | seconds |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---|---:|"]
    for name, what, point in GOALS:
        w = world(name)
        w.visibility()
        t0 = time.perf_counter()
        made = w.plan(Settings(goal=point))
        row = _row(w, made, time.perf_counter() - t0)
        lines.append(f"| {label(name)} | {what} | ({point[0]:g}, {point[1]:g}) | {made.cell} | "
                     + " | ".join(row) + " |")
        print(lines[-1], flush=True)
    intro = ("`blindloc plan MAP --goal X,Y` (the default planner, verified): each plan "
             "localizes the robot wherever the search gathers it best, then carries it into "
             "the cell nearest to the goal. Columns as above.")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--only", choices=("starts", "goals"), help="one of the two tables")
    args = parser.parse_args()
    if args.only != "goals":
        fill(ROOT / "docs" / "results.md", "start", starts())
    if args.only != "starts":
        fill(ROOT / "docs" / "results.md", "goals", goals())


if __name__ == "__main__":
    main()
