"""The closed loop's goals: each robot localizes from the map alone, then drives on.

For the open-loop goal table's goals off the corners (``benchmarks.start_table``),
``blindloc simulate MAP --online --goal X,Y --trials N --seed 7``: the robot as it comes
out of the box (the nominal profile; the loop learns its spin rate and speed from its
priors), put down against a wall, localized by the closed loop, then driven on by the
goal's plan made from what its drives taught it. docs/results.md holds the table
(``goals-online`` marker).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from benchmarks.markers import fill
from benchmarks.shipped import RADIUS, label
from benchmarks.start_table import GOALS

ROOT = Path(__file__).resolve().parent.parent
SEED = 7

#: The open-loop table's goals off the corners (the corners the open loop reaches already):
#: each closed-loop robot takes one to two minutes on the office here.
CORNERS = {"west room: the south-west corner",
           "SE room: the short wall between the cabinet and the east wall",
           "NE room: its south-west corner, 1.45 m from door 3", "the south-west corner",
           "the corner at the foot of the L-shaped block", "a corner of the south wall"}
CLOSED_GOALS = [g for g in GOALS if g[1] not in CORNERS]


def run(name: str, point: tuple[float, float], trials: int) -> dict[str, object]:
    """One row's command, as a user types it; its JSON report."""
    radius = RADIUS.get(name)
    args = [sys.executable, "-m", "blindloc", "simulate", name, "--online", "--goal",
            f"{point[0]:g},{point[1]:g}", "--trials", str(trials), "--seed", str(SEED),
            "--json", "-q", *(["-r", f"{radius:g}"] if radius is not None else [])]
    done = subprocess.run(args, capture_output=True, text=True, check=False)
    if done.returncode not in (0, 3):
        raise SystemExit(f"{' '.join(args)}: {done.stderr}")
    return json.loads(done.stdout)  # type: ignore[no-any-return]


def row(goal: tuple[str, str, tuple[float, float]], trials: int) -> str:
    """One goal's row."""
    name, what, point = goal
    t0 = time.perf_counter()
    r = run(name, point, trials)
    lo, hi = r["reached_ci95_interval"]  # type: ignore[misc]
    line = (f"| {label(name)} | {what} | ({point[0]:g}, {point[1]:g}) | {trials} | "
            f"{r['localized']:.2f} | {r['reached']:.2f} | {lo:.2f} .. {hi:.2f} | "
            f"{r['goal_stages_median']:g} | {(time.perf_counter() - t0) / trials:.1f} |")
    print(line, flush=True)
    return line


def table(trials: int, jobs: int) -> str:
    """The closed-loop goal table, ``jobs`` goals at a time (each one process)."""
    lines = ["| map | goal | point | robots | localized | reached | 95% | goal stages | "
             "seconds per robot |", "|---|---|---|---:|---:|---:|---|---:|---:|"]
    with ThreadPoolExecutor(jobs) as pool:
        lines += list(pool.map(lambda g: row(g, trials), CLOSED_GOALS))
    intro = (f"`blindloc simulate MAP --online --goal X,Y --trials {trials} --seed {SEED}` "
             "(the nominal robot, nothing calibrated: the loop learns the spin rate and speed "
             "from the nominal profile's priors): each robot localizes from the map alone, "
             "then drives on by the goal's plan made from its belief and the heading error, "
             "spin rate and speed "
             "its drives taught it. *reached*: the share of all robots within epsilon of the "
             "goal, with its Wilson 95% interval; *goal stages*: the median of the goal "
             "plan's stages. Seconds per robot: both phases, one process per goal, two at "
             "a time on this 2-core machine (`python -m benchmarks.goals_online`).")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=6, help="robots per goal")
    parser.add_argument("--jobs", type=int, default=2, help="goals run at once")
    args = parser.parse_args()
    fill(ROOT / "docs" / "results.md", "goals-online", table(args.trials, args.jobs))


if __name__ == "__main__":
    main()
