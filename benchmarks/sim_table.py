"""Predicted vs simulated success, and the figures: ``make results`` and ``make figures``.

Every plan is what ``blindloc plan`` writes with the options named, every simulation what
``blindloc simulate`` prints (both through :func:`blindloc.world.load`, as the CLI goes).
For every shipped map (:mod:`benchmarks.shipped`) it plans with the paper's search, the beam
and the rooms searches, all predicting with the seed's belief model and, as the seed's
planner did, unverified (``blindloc plan MAP --model paper --search S --verify 0``: sigma =
0.01 rad, alpha = 0.1, N = 10, epsilon = 0.05 m, delta = 0.05), and runs each plan 20,000
times (``blindloc simulate PLAN --map MAP --trials 20000 --seed 1``): with one accumulated
heading error (the real physics), with independent errors (``--independent-errors``, the
seed model's assumption) and with the error doubled (``--noise-scale 2``):
docs/results.md, between its ``simulation`` markers. A second table compares ``blindloc
plan MAP --model paper --verify 0`` with the default planner, ``blindloc plan MAP`` (the
joint model, verified), each simulated afresh (seed 7; docs/models.md, ``models`` markers);
its joint-model columns are README.md's summary (``summary`` markers). ``--figures`` instead
draws the best of ``blindloc plan MAP --search S`` (the joint model, verified) for the three
searches of each map into docs/figures/ and lists them in docs/results.md (``figures``
markers).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from benchmarks.markers import fill, jobs_text
from benchmarks.shipped import MAPS, label, world
from blindloc.planning import Settings
from blindloc.render import Frame, render
from blindloc.world.world import VERIFY_TRIALS

ROOT = Path(__file__).resolve().parent.parent
SEARCHES = ("greedy", "beam", "rooms")
TRIALS = 20_000
#: The simulation table's seed: the planner's verification's (seed 1; these plans have none).
SIM_SEED = 1
#: The model table's simulations: another seed than the planner's verification (seed 1).
SEED = 7


def table(jobs: int) -> str:
    """The seed's model's plans of each search, simulated three ways."""
    lines = ["| map | search | stages | predicted | simulated | independent errors "
             "| noise x 2 |", "|---|---|---:|---:|---:|---:|---:|"]
    for name in MAPS:
        # No cache: a row does not depend on what an earlier run left.
        w = world(name, cache=False)
        for search in SEARCHES:
            made = w.plan(Settings(model="paper", search=search), jobs=jobs, verify=0)
            cells = []
            for independent, scale in ((False, 1.0), (True, 1.0), (False, 2.0)):
                out = w.simulate(made, TRIALS, SIM_SEED, sigma=made.settings.sigma * scale,
                                 independent=independent)
                cells.append(f"{out.success:.4f} ± {out.half_width:.4f}")
            lines.append(f"| {label(name)} | {search} | {len(made.steps)} "
                         f"| {made.probability:.4f} | " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
    intro = ("Each row is `blindloc plan MAP --model paper --search SEARCH --verify 0` (the "
             "seed's belief model, unverified, as the seed's planner ran; MAP as in the first "
             "column), the plan then run 20,000 times from uniform starts along the boundary "
             f"(`blindloc simulate PLAN --map MAP --trials {TRIALS} --seed {SIM_SEED}`; "
             "`python -m benchmarks.sim_table` makes the table). *simulated*: one accumulated "
             "heading error, E_k = r_1 + ... + r_k, as a real robot carries it; *independent "
             "errors* (`--independent-errors`): a fresh N(0, k sigma^2) error each stage, the "
             "seed model's assumption; *noise x 2* (`--noise-scale 2`): accumulated, with "
             "sigma doubled. Success: the robot ends within epsilon of the plan's target "
             "point; ± is half the Wilson 95% interval. These plans use delta = 0.05, the "
             "planner's default, so they stop earlier than those in the planner results "
             "table (delta = 0.01).")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def models(jobs: int) -> tuple[str, str]:
    """The paper model's plans against the joint model's, each checked by simulation.

    Returns the comparison, and the README's summary: the joint model's columns alone, which
    are what the default planner (``blindloc plan MAP``) writes.
    """
    summary = ["| map | stages | predicted | simulated | seconds |", "|---|---:|---:|---:|---:|"]
    lines = ["| map | paper: stages | predicted | simulated | seconds "
             "| joint: stages | predicted | simulated | seconds |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name in MAPS:
        w = world(name, cache=False)
        # Built before the clock starts: the seconds are the planning's (and the physics'
        # C-space, which the verification and the simulations move in).
        w.visibility()
        w.geometry  # noqa: B018
        w.physics  # noqa: B018
        row = [label(name)]
        for model in ("paper", "joint"):
            t0 = time.perf_counter()
            # The default planner verifies its plans; the paper model's column shows the
            # seed's planner, which does not (its plans would never be confirmed).
            made = w.plan(Settings(model=model), jobs=jobs,
                          verify=VERIFY_TRIALS if model == "joint" else 0)
            seconds = time.perf_counter() - t0
            out = w.simulate(made, TRIALS, SEED)
            row += [str(len(made.steps)), f"{made.probability:.4f}",
                    f"{out.success:.4f} ± {out.half_width:.4f}", f"{seconds:.1f}"]
        lines.append("| " + " | ".join(row) + " |")
        summary.append("| " + " | ".join([row[0], *row[5:]]) + " |")
        print(lines[-1], flush=True)
    simulate = f"`blindloc simulate PLAN --map MAP --trials {TRIALS} --seed {SEED}`"
    intro = ("The default planner (`--search auto`: greedy; then the beam search, the rooms "
             "search and the wider greedy search, while the plan does not localize; delta = "
             "0.05) predicting with each model, and each plan run "
             f"{TRIALS:,} times with one accumulated heading error ({simulate}). *joint*: "
             "`blindloc plan MAP`, verified as it verifies (20,000 robots, seed 1); *paper*: "
             "`blindloc plan MAP --model paper --verify 0`, the seed's planner, unverified. "
             "Seconds: planning, and for the joint model its verification and robustness "
             "(profiles and paths built beforehand, no cache), "
             f"{jobs_text(jobs)}, this 2-core machine.")
    short = ("The default planner, `blindloc plan MAP` (the joint model, `--search auto`, "
             "delta = 0.05, verified), on every shipped map, MAP as in the first column; "
             f"*simulated*: {TRIALS:,} robots with one accumulated heading error ({simulate}, "
             "± half the 95% interval); seconds: planning, verification and robustness, "
             f"{jobs_text(jobs)}, a 2-core machine.")
    return (intro + "\n\n" + "\n".join(lines) + "\n",
            short + "\n\n" + "\n".join(summary) + "\n")


def figures(jobs: int) -> list[str]:
    """Draw each map's best joint-model plan into docs/figures/; return the file stems."""
    out_dir = ROOT / "docs" / "figures"
    out_dir.mkdir(parents=True, exist_ok=True)
    names = []
    for name in MAPS:
        w = world(name, cache=False)
        made = {search: w.plan(Settings(search=search), jobs=jobs) for search in SEARCHES}
        search = max(made, key=lambda s: (made[s].probability, -len(made[s].steps)))
        result = made[search]
        headings = [s.heading for s in result.steps]
        k = len(headings)
        chosen = sorted({round(i * k / 3) for i in range(4)})
        # What blindloc render --plan draws: the plan's own predicted beliefs and robots.
        beliefs = w.track(headings, result.settings.sigma, result.settings.model)
        frames = [Frame(stage=s, belief=beliefs[s], heading=headings[s - 1] if s else None)
                  for s in chosen]
        paths = w.simulate(result, 4, 1, keep=4).paths
        data = render(w.map, w.cspace, w.cells, frames, trajectories=paths, dpi=60,
                      underlay=w.underlay,
                      title=f"{label(name)}: {search} plan, {k} stages, predicted "
                            f"{result.probability:.3f}")
        (out_dir / f"{name}.png").write_bytes(data)
        names.append(name)
        print(f"docs/figures/{name}.png", flush=True)
    return names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--jobs", type=int, default=0,
                        help="worker processes per plan (0: the planner's default)")
    parser.add_argument("--figures", action="store_true", help="draw docs/figures/ instead")
    parser.add_argument("--only", choices=("simulation", "models"),
                        help="one of the two tables (models also writes the README's summary)")
    args = parser.parse_args()
    docs = ROOT / "docs"
    if args.figures:
        names = figures(args.jobs)
        fill(docs / "results.md", "figures",
             "\n".join(f"![{n}](figures/{n}.png)" for n in names) + "\n")
        return
    if args.only != "models":
        fill(docs / "results.md", "simulation", table(args.jobs))
    if args.only != "simulation":
        both, summary = models(args.jobs)
        fill(docs / "models.md", "models", both)
        fill(ROOT / "README.md", "summary", summary)


if __name__ == "__main__":
    main()
