"""The planner's results table: ``make results`` (``python -m benchmarks.paper_table``).

For every shipped map at the paper's settings (sigma^2 = 0.0001, alpha = 0.1, N = 10,
epsilon = 0.05 m), and with the search widened beyond the paper, it plans and reports the
stages, the predicted peak mass and the planning time, with the paper's result beside them.
Each row is ``blindloc plan MAP --delta 0.01`` with the options its search names
(:data:`SEARCHES`), made as the CLI makes it (:func:`blindloc.world.load`, then
``World.plan``). The table is written into docs/results.md, between its ``results`` markers.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from benchmarks.markers import fill, jobs_text
from benchmarks.shipped import label, world
from blindloc.planning import Settings

ROOT = Path(__file__).resolve().parent.parent
WIDE = {"alphas": (0.02, 0.05, 0.2, 0.3, 0.5), "directions": 32}
#: Five times the heading-error variance (0.01 sqrt 5), to the digits the row names it with:
#: the row is what ``--sigma 0.0223607`` prints. The greedy plans are that sensitive: at
#: 0.02236 the paper row predicts 0.9721 instead of 0.8686, and at 0.01 sqrt 5 exactly
#: (2e-8 rad less) the wider row takes 38 stages to 0.9635 instead of 28 to 0.9902.
SIGMA_5X = 0.0223607
ROWS = [
    # map, label, settings beyond the paper's, the paper's result, our target
    ("square", "4 x 4 m square (point robot)", {}, "5 stages", ">= 0.99 in <= 6"),
    ("lab", "simple lab room", {}, "10 stages, ~all mass", ">= 0.99 in <= 10"),
    ("lab", f"lab, 5x heading-error variance (--sigma {SIGMA_5X:g})", {"sigma": SIGMA_5X},
     "a similar plan", "localizes"),
    ("two-holes", "two holes + 4 cm corridor", {}, "34 stages, ~95%", ">= 0.95"),
    ("jagged", "jagged room", {}, "52 steps", ">= 0.95"),
    ("arms", "arms (star) room", {}, "not solved", "-"),
    ("office", "12 x 8 m three-room office", {}, "-", ">= 0.95 in <= 200"),
    ("turtlebot3-world", f"ROS SLAM map: {label('turtlebot3-world')}", {}, "-", "localizes"),
]
# All but the last predict with the seed's belief model and are not verified, as the paper's
# planner did (--verify 0); the last is the default planner, verified.
PAPER = {"model": "paper", "search": "greedy"}
SEARCHES = [("paper", PAPER), ("wider", {**PAPER, **WIDE}),
            ("wider + rate", {**PAPER, **WIDE, "rate": True}),
            ("alphas + widen + settle",
             {**PAPER, "alphas": WIDE["alphas"], "widen": 3, "settle": 10}),
            ("beam", {"model": "paper", "search": "beam"}),
            ("rooms", {"model": "paper", "search": "rooms"}),
            ("default: joint model, auto", {"model": "joint", "search": "auto"})]
#: Simulated robots that verify the default rows (``blindloc plan``'s own; the rest: 0).
VERIFY = 20_000


def run(jobs: int) -> list[str]:
    lines = ["| map | search | stages | predicted peak | seconds | paper | target |",
             "|---|---|---:|---:|---:|---|---|"]
    for name, row_label, extra, paper, target in ROWS:
        for search, options in SEARCHES:
            settings = Settings(delta=0.01, **{**extra, **options})
            t0 = time.perf_counter()
            # From the map, without a cache: the seconds are the whole command's work.
            w = world(name, cache=False)
            result = w.plan(settings, jobs=jobs,
                            verify=VERIFY if settings.model == "joint" else 0)
            seconds = time.perf_counter() - t0
            lines.append(f"| {row_label} | {search} | {len(result.steps)} "
                         f"| {result.probability:.4f} | {seconds:.1f} | {paper} | {target} |")
            print(lines[-1], flush=True)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--jobs", type=int, default=2, help="worker processes per plan")
    args = parser.parse_args()
    table = run(args.jobs)
    intro = ("Plans for every shipped map (`make results`): each row is `blindloc plan MAP "
             "--delta 0.01` (so a planner runs on until one cell holds 99% or it stalls) with "
             "the options of its search, and of its map where the first column names them. "
             "*paper*: Algorithms 2-4 as published (alpha = 0.1, N = 10), predicting with the "
             "seed's model and unverified, as the paper's planner ran (`--model paper --search "
             "greedy --verify 0`). *wider*: every candidate pair also tried with alpha in "
             "{0.02, 0.05, 0.2, 0.3, 0.5}, plus 32 one-stage heading candidates "
             "(`--alphas 0.02,0.05,0.2,0.3,0.5 --directions 32`). *+ rate*: the candidate "
             "that lowers the entropy most per stage wins (`--rate`). *alphas + widen + settle*: "
             "the extra alphas, the top 3N pairs when the top N stall (`--widen 3`), and up "
             "to 10 stages repeating the last heading after each merge (`--settle 10`). "
             "*beam*: a beam search over 32 absolute headings that keeps, each stage, the 10 "
             "beliefs whose mass is closest to one meeting place along shortest paths "
             "(`--search beam` instead of greedy). *rooms*: a beam search that gathers the "
             "mass into one room, then into one corner of it, scored by the expected number "
             "of noisy drives the mass needs to get there (`--search rooms`). *default*: what "
             "`blindloc plan MAP --delta 0.01` does with no other options: the joint belief "
             "model (the accumulated heading error), `--search auto` (greedy; then the beam "
             "search, the rooms search and the wider greedy search, while the plan does not "
             "localize) and its verification by 20,000 simulated robots. All other rows "
             "predict with the seed's model (`--model paper --verify 0`). "
             "Seconds: from map to plan (configuration space, visibility, paths, planning, "
             "and for the default rows verification and robustness; no cache) on this 2-core "
             f"machine with {jobs_text(args.jobs)}.")
    fill(ROOT / "docs" / "results.md", "results", intro + "\n\n" + "\n".join(table) + "\n")


if __name__ == "__main__":
    main()
