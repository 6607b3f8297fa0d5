"""Predicted vs simulated success, and the figures: ``make results`` and ``make figures``.

For every shipped map it plans with the paper's search, the beam and the rooms searches, all
predicting with the seed's belief model (paper settings: sigma = 0.01 rad, alpha = 0.1,
N = 10, epsilon = 0.05 m, delta = 0.05), and runs each plan 20,000 times: with one
accumulated heading error (the real physics), with independent errors (the seed model's
assumption) and with the error doubled: docs/results.md, between its ``simulation`` markers.
A second table compares the default planner with the paper model and with the joint model
(docs/models.md, ``models`` markers); its joint-model columns, the default planner's, are also
README.md's summary (``summary`` markers). ``--figures`` instead draws the best of the three
joint-model plans of each map into docs/figures/ and lists them in docs/results.md
(``figures`` markers).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from benchmarks.markers import fill, jobs_text
from blindloc.belief.cell import uniform_prior
from blindloc.belief.joint import joint_prior, joint_step
from blindloc.geometry.cells import Cells, discretize
from blindloc.geometry.cspace import CSpace, configuration_space
from blindloc.geometry.maps import Map
from blindloc.geometry.paths import Geometry, path_graph
from blindloc.geometry.physics import physics_space
from blindloc.geometry.visibility import Profiles, visibility_profiles
from blindloc.planning import Model, Plan, Settings, Verified, plan
from blindloc.render import Frame, render
from blindloc.sim.simulate import simulate
from blindloc.world import read_map

ROOT = Path(__file__).resolve().parent.parent
MAPS = ["square", "lab", "two-holes", "jagged", "arms", "office", "turtlebot3-world/map"]
#: Maps without a robot radius of their own (ROS occupancy grids).
RADIUS = {"turtlebot3-world/map": 0.105}
EPSILON = 0.05
TRIALS = 20_000
#: The tables' simulations: another seed than the planner's verification (seed 1).
SEED = 7


@dataclass
class Planned:
    """A map's configuration space, cells and profiles, and its plan by each search."""

    cspace: CSpace
    cells: Cells
    profiles: Profiles
    plans: dict[str, Plan]
    #: The C-space the simulated robots move in (fine arcs).
    physics: CSpace


def plans(world: Map, jobs: int, model: Model = "paper") -> Planned:
    """Plan a map with each search (the seed's belief model unless told otherwise)."""
    cspace = configuration_space(world, EPSILON)
    cells = discretize(cspace)
    profiles = visibility_profiles(cspace, cells)
    geometry = Geometry(cspace, path_graph(cspace))
    return Planned(cspace, cells, profiles, {
        search: plan(cells, profiles, geometry, Settings(search=search, model=model),
                     jobs=jobs)
        for search in ("greedy", "beam", "rooms")}, physics_space(world))


def table(jobs: int) -> str:
    lines = ["| map | search | stages | predicted | simulated | independent errors "
             "| noise x 2 |", "|---|---|---:|---:|---:|---:|---:|"]
    for name in MAPS:
        path = ROOT / "maps" / f"{name}.yaml"
        world = read_map(str(path), RADIUS.get(name))
        planned = plans(world, jobs)
        for search, result in planned.plans.items():
            headings = [s.heading for s in result.steps]
            cells = []
            for independent, scale in ((False, 1.0), (True, 1.0), (False, 2.0)):
                out = simulate(planned.physics, headings, 0.01 * scale, result.point, EPSILON,
                               trials=TRIALS, seed=1, independent=independent)
                cells.append(f"{out.success:.4f} ± {out.half_width:.4f}")
            lines.append(f"| {name} | {search} | {len(result.steps)} "
                         f"| {result.probability:.4f} | " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
    intro = (f"Each plan run {TRIALS:,} times from uniform starts along the boundary (seed 1; "
             "`python -m benchmarks.sim_table`). *simulated*: one accumulated heading error, "
             "E_k = r_1 + ... + r_k, as a real robot carries it; *independent errors*: a fresh "
             "N(0, k sigma^2) error each stage, the seed model's assumption; *noise x 2*: "
             "accumulated, with sigma doubled. Success: the robot ends within epsilon of the "
             "plan's target point; ± is half the Wilson 95% interval. These plans use delta = "
             "0.05, the planner's default, so they stop earlier than those in the planner "
             "results table (delta = 0.01).")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def verifier(cspace: CSpace) -> Callable[[list[float], tuple[float, float]], Verified]:
    """The check ``blindloc plan`` runs on each plan (20,000 robots, seed 1)."""
    def check(headings: list[float], point: tuple[float, float]) -> Verified:
        out = simulate(cspace, headings, 0.01, point, EPSILON, trials=TRIALS, seed=1)
        return Verified(trials=TRIALS, seed=1, success=out.success, ci95=out.ci95)
    return check


def models(jobs: int) -> tuple[str, str]:
    """The paper model's plans against the joint model's, each checked by simulation.

    Returns the comparison, and the README's summary: the joint model's columns alone, which
    are what the default planner (``blindloc plan MAP``) does.
    """
    summary = ["| map | stages | predicted | simulated | seconds |", "|---|---:|---:|---:|---:|"]
    lines = ["| map | paper: stages | predicted | simulated | seconds "
             "| joint: stages | predicted | simulated | seconds |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name in MAPS:
        path = ROOT / "maps" / f"{name}.yaml"
        world = read_map(str(path), RADIUS.get(name))
        cspace = configuration_space(world, EPSILON)
        cells = discretize(cspace)
        profiles = visibility_profiles(cspace, cells)
        geometry = Geometry(cspace, path_graph(cspace))
        physics = physics_space(world)
        row = [name]
        for model in ("paper", "joint"):
            t0 = time.perf_counter()
            # The default planner verifies its plans; the paper model's column shows the
            # seed's planner, which does not (its plans would never be confirmed).
            result = plan(cells, profiles, geometry, Settings(model=model), jobs=jobs,
                          verify=verifier(physics) if model == "joint" else None)
            seconds = time.perf_counter() - t0
            out = simulate(physics, [s.heading for s in result.steps], 0.01, result.point,
                           EPSILON, trials=TRIALS, seed=SEED)
            row += [str(len(result.steps)), f"{result.probability:.4f}",
                    f"{out.success:.4f} ± {out.half_width:.4f}", f"{seconds:.1f}"]
        lines.append("| " + " | ".join(row) + " |")
        summary.append("| " + " | ".join([name, *row[5:]]) + " |")
        print(lines[-1], flush=True)
    intro = ("The default planner (`--search auto`: greedy; then the beam search, the rooms "
             "search and the wider greedy search, while the plan does not localize; delta = "
             "0.05) "
             "predicting with each model, and each plan run "
             f"{TRIALS:,} times with one accumulated heading error (seed {SEED}). The joint "
             "model's plans are verified as `blindloc plan` verifies them (20,000 robots, "
             "seed 1); the paper model's are not (`--verify 0`, the seed's planner). Seconds: "
             "planning and its verification (profiles and paths built beforehand), "
             f"{jobs_text(jobs)}, this 2-core machine.")
    short = ("The default planner (`blindloc plan MAP`: the joint model, `--search auto`, delta "
             f"= 0.05, verified) on every shipped map; *simulated*: {TRIALS:,} robots with one "
             f"accumulated heading error (seed {SEED}, ± half the 95% interval); seconds: "
             f"planning and verification, {jobs_text(jobs)}, a 2-core machine.")
    return (intro + "\n\n" + "\n".join(lines) + "\n",
            short + "\n\n" + "\n".join(summary) + "\n")


def figures(jobs: int) -> list[str]:
    out_dir = ROOT / "docs" / "figures"
    out_dir.mkdir(parents=True, exist_ok=True)
    names = []
    for name in MAPS:
        path = ROOT / "maps" / f"{name}.yaml"
        world = read_map(str(path), RADIUS.get(name))
        planned = plans(world, jobs, model="joint")
        both = planned.plans
        search = max(both, key=lambda s: (both[s].probability, -len(both[s].steps)))
        result = both[search]
        cspace, cells, profiles = planned.cspace, planned.cells, planned.profiles
        headings = [s.heading for s in result.steps]
        k = len(headings)
        chosen = sorted({round(i * k / 3) for i in range(4)})
        beliefs = [uniform_prior(cells)]
        joint = joint_prior(beliefs[0], 0.01, k)
        for stage, u in enumerate(headings, start=1):
            joint = joint_step(joint, profiles, u, stage, 0.01)
            beliefs.append(joint.marginal())
        frames = [Frame(stage=s, belief=beliefs[s], heading=headings[s - 1] if s else None)
                  for s in chosen]
        paths = simulate(planned.physics, headings, 0.01, result.point, EPSILON, trials=4, seed=1,
                         keep=4).paths
        data = render(world, cspace, cells, frames, trajectories=paths, dpi=60,
                      title=f"{name}: {search} plan, {k} stages, predicted "
                            f"{result.probability:.3f}")
        stem = name.split("/")[0]
        (out_dir / f"{stem}.png").write_bytes(data)
        names.append(stem)
        print(f"docs/figures/{stem}.png", flush=True)
    return names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--jobs", type=int, default=0,
                        help="worker processes per plan (0: the planner's default)")
    parser.add_argument("--figures", action="store_true", help="draw docs/figures/ instead")
    args = parser.parse_args()
    docs = ROOT / "docs"
    if args.figures:
        names = figures(args.jobs)
        fill(docs / "results.md", "figures",
             "\n".join(f"![{n}](figures/{n}.png)" for n in names) + "\n")
    else:
        fill(docs / "results.md", "simulation", table(args.jobs))
        both, summary = models(args.jobs)
        fill(docs / "models.md", "models", both)
        fill(ROOT / "README.md", "summary", summary)


if __name__ == "__main__":
    main()
