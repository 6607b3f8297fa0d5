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
#: The goals: map, what the place is, the point (metres). The office's six after its
#: corners are issue 28's: mid-wall, beside a doorway's jamb, and one in the open per room.
GOALS = [
    ("office", "west room: the south-west corner", (0.1, 0.1)),
    ("office", "SE room: the short wall between the cabinet and the east wall", (11.7, 0.05)),
    ("office", "NE room: its south-west corner, 1.45 m from door 3", (5.1, 4.6)),
    ("office", "SE room: mid-wall, south", (7.6, 0.2)),
    ("office", "west room: mid-wall, south", (2.5, 0.2)),
    ("office", "NE room: beside door 2's east jamb", (9.1, 4.75)),
    ("office", "west room: in the open", (2.5, 4.0)),
    ("office", "SE room: in the open", (8.5, 3.6)),
    ("office", "NE room: in the open", (7.5, 7.0)),
    ("lab", "the south-west corner", (0.1, 0.1)),
    ("lab", "the corner at the foot of the L-shaped block", (4.9, 2.5)),
    ("lab", "south wall, 0.73 m from a corner", (3.2, 0.2)),
    ("lab", "in the open, 0.6 m from the east wall", (4.4, 1.2)),
    ("turtlebot3-world", "a corner of the south wall", (1.033, -2.395)),
    ("turtlebot3-world", "mid-wall, south, 1 m from its corners", (0.0, -2.37)),
    ("turtlebot3-world", "between four pillars", (0.55, 0.55)),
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
    lines = ["| map | goal | point | stages | stopped | predicted | verified | simulated "
             "| difference | localized | seconds |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---|---:|"]
    for name, what, point in GOALS:
        w = world(name)
        w.visibility()
        t0 = time.perf_counter()
        made = w.plan(Settings(goal=point))
        row = _row(w, made, time.perf_counter() - t0)
        stopped = sum(st.distance is not None for st in made.steps)
        lines.append(f"| {label(name)} | {what} | ({point[0]:g}, {point[1]:g}) | {row[0]} | "
                     f"{stopped} | " + " | ".join(row[1:]) + " |")
        print(lines[-1], flush=True)
    intro = ("`blindloc plan MAP --goal X,Y` (the default planner, verified; the nominal "
             "robot: sigma 0.01 rad, a 3% speed error, a 0.05 s latency spread): each plan "
             "localizes the robot beside the corner near the goal whose endgame promises "
             "most, pushes it into that corner, and drives it on to the goal, *stopped* of "
             "the drives stopped by the clock (docs/planners.md, *Goals anywhere*). Success: "
             "within epsilon (0.05 m) of the goal, or of the nearest point the robot's "
             "centre reaches for a goal closer to a wall than its radius (the three corners). "
             "Other columns as above.")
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
