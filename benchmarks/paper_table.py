"""The planner's results table: ``make results`` (``python -m benchmarks.paper_table``).

For every shipped map at the paper's settings (sigma^2 = 0.0001, alpha = 0.1, N = 10,
epsilon = 0.05 m), and with the search widened beyond the paper, it plans and reports the
stages, the predicted peak mass and the planning time, with the paper's result beside them.
The table is written into docs/results.md, between its ``results`` markers.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from benchmarks.markers import fill, jobs_text
from blindloc.planning import Settings, plan_map
from blindloc.world import read_map

ROOT = Path(__file__).resolve().parent.parent
WIDE = {"alphas": (0.02, 0.05, 0.2, 0.3, 0.5), "directions": 32}
ROWS = [
    # map, label, settings beyond the paper's, the paper's result, our target
    ("square", "4 x 4 m square (point robot)", {}, "5 stages", ">= 0.99 in <= 6"),
    ("lab", "simple lab room", {}, "10 stages, ~all mass", ">= 0.99 in <= 10"),
    ("lab", "lab, 5x heading-error variance", {"sigma": 0.01 * math.sqrt(5)},
     "a similar plan", "localizes"),
    ("two-holes", "two holes + 4 cm corridor", {}, "34 stages, ~95%", ">= 0.95"),
    ("jagged", "jagged room", {}, "52 steps", ">= 0.95"),
    ("arms", "arms (star) room", {}, "not solved", "-"),
    ("office", "12 x 8 m three-room office", {}, "-", ">= 0.95 in <= 200"),
    ("turtlebot3-world/map", "ROS SLAM map: turtlebot3 world (r = 0.105 m)", {}, "-",
     "localizes"),
]
#: Maps without a robot radius of their own (ROS occupancy grids).
RADIUS = {"turtlebot3-world/map": 0.105}
# All but the last predict with the seed's belief model, as the paper does.
PAPER = {"model": "paper", "search": "greedy"}
SEARCHES = [("paper", PAPER), ("wider", {**PAPER, **WIDE}),
            ("wider + rate", {**PAPER, **WIDE, "rate": True}),
            ("alphas + widen + settle",
             {**PAPER, "alphas": WIDE["alphas"], "widen": 3, "settle": 10}),
            ("beam", {"model": "paper", "search": "beam"}),
            ("rooms", {"model": "paper", "search": "rooms"}),
            ("default: joint model, auto", {"model": "joint", "search": "auto"})]


def run(jobs: int) -> list[str]:
    lines = ["| map | search | stages | predicted peak | seconds | paper | target |",
             "|---|---|---:|---:|---:|---|---|"]
    for name, label, extra, paper, target in ROWS:
        path = ROOT / "maps" / f"{name}.yaml"
        world = read_map(str(path), RADIUS.get(name))
        for search, options in SEARCHES:
            settings = Settings(delta=0.01, **{**extra, **options})
            t0 = time.perf_counter()
            result = plan_map(world, epsilon=0.05, settings=settings, jobs=jobs)
            seconds = time.perf_counter() - t0
            lines.append(f"| {label} | {search} | {len(result.steps)} "
                         f"| {result.probability:.4f} | {seconds:.1f} | {paper} | {target} |")
            print(lines[-1], flush=True)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--jobs", type=int, default=2, help="worker processes per plan")
    args = parser.parse_args()
    table = run(args.jobs)
    intro = ("Plans for every shipped map (`make results`; delta = 0.01, so a planner runs "
             "on until one cell holds 99% or it stalls). *paper*: Algorithms 2-4 as published "
             "(alpha = 0.1, N = 10). *wider*: every candidate pair also tried with alpha in "
             "{0.02, 0.05, 0.2, 0.3, 0.5}, plus 32 one-stage heading candidates "
             "(`--alphas 0.02,0.05,0.2,0.3,0.5 --directions 32`). *+ rate*: the candidate "
             "that lowers the entropy most per stage wins (`--rate`). *alphas + widen + settle*: "
             "the extra alphas, the top 3N pairs when the top N stall (`--widen 3`), and up "
             "to 10 stages repeating the last heading after each merge (`--settle 10`). "
             "*beam*: a beam search over 32 absolute headings that keeps, each stage, the 10 "
             "beliefs whose mass is closest to one meeting place along shortest paths "
             "(`--search beam`). *rooms*: a beam search that gathers the mass into one room, "
             "then into one corner of it, scored by the expected number of noisy drives the "
             "mass needs to get there (`--search rooms`). *default*: what `blindloc plan` "
             "does with no options: the joint belief model (the accumulated heading error) "
             "and `--search auto` (greedy; then the beam search, the rooms search and the "
             "wider greedy search, while the plan does not localize). All other rows predict "
             "with the seed's model (`--model paper`). "
             "Seconds: from map to plan (configuration space, visibility, paths, planning; no "
             "cache) on this 2-core "
             f"machine with {jobs_text(args.jobs)}.")
    fill(ROOT / "docs" / "results.md", "results", intro + "\n\n" + "\n".join(table) + "\n")


if __name__ == "__main__":
    main()
