"""Plans that keep their promise: the prediction against the physics, and robustness.

``make results`` runs this last. For every shipped map the default planner (``blindloc plan
MAP``: verified by 20,000 simulated robots, seed 1) plans at delta 0.05 and 0.01, and each
plan is simulated afresh (20,000 robots, seed 7) in the physics' C-space:

- *promise* (docs/results.md, ``promise`` markers): predicted against
  simulated success, and the gap against the target max(0.005, the 95% half-width);
- *arcs* (``arcs`` markers): the same simulation with the arcs' chords halved, the check that
  the physics' geometry has converged;
- *sweep* (``sweep`` markers): ``blindloc simulate --sweep`` of each delta-0.05 plan;
- *robust* (``robust`` markers): ``blindloc plan --bias-sigma 0.02`` against the default plan,
  both simulated at spin-rate biases of -2%, 0 and +2%. A biased plan that takes longer than
  ``--budget`` seconds (the planner has no time limit of its own) is stopped, and its row
  says so.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import time
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from benchmarks.markers import fill
from benchmarks.shipped import MAPS, label
from benchmarks.shipped import world as load_world
from blindloc.geometry.physics import PHYSICS_ARC, physics_space
from blindloc.planning import Plan
from blindloc.sim.robustness import sweep
from blindloc.sim.simulate import simulate
from blindloc.world import World

ROOT = Path(__file__).resolve().parent.parent
TRIALS = 20_000
SEED = 7
DELTAS = (0.05, 0.01)
#: The spin-rate bias the robust plans are made for, and the biases they are checked at.
BIAS_SIGMA = 0.02
CHECKED = (-0.02, 0.0, 0.02)
#: The longest a biased plan may run, seconds: verified at -F, 0 and +F, the office's
#: searches find no plan that holds and run on for far longer.
BUDGET = 600.0


def _world(name: str) -> World:
    world = load_world(name)
    world.visibility()
    # Built before the planning is timed (the physics: for its verification).
    world.geometry  # noqa: B018
    world.physics  # noqa: B018
    return world


def _plans(worlds: dict[str, World], deltas: tuple[float, ...]
           ) -> dict[tuple[str, float], tuple[Plan, float]]:
    made = {}
    for name, world in worlds.items():
        for delta in deltas:
            t0 = time.perf_counter()
            made[(name, delta)] = (world.plan(delta=delta), time.perf_counter() - t0)
            print(name, delta, len(made[(name, delta)][0].steps), flush=True)
    return made


def promise(worlds: dict[str, World], made: dict[tuple[str, float], tuple[Plan, float]]
            ) -> str:
    """The prediction gap table."""
    lines = ["| map | delta | stages | predicted | verified (seed 1) | simulated (seed 7) "
             "| gap | target | holds | localized | seconds |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---|---|---:|"]
    for (name, delta), (plan, seconds) in made.items():
        out = worlds[name].simulate(plan, TRIALS, SEED)
        gap = out.success - plan.probability
        target = max(0.005, out.half_width)
        v = plan.verified
        checked = "-" if v is None else f"{v.success:.4f}"
        lines.append(f"| {label(name)} | {delta:g} | {len(plan.steps)} | {plan.probability:.4f} "
                     f"| {checked} | {out.success:.4f} ± {out.half_width:.4f} | {gap:+.4f} "
                     f"| {target:.4f} | {'yes' if abs(gap) <= target else 'no'} "
                     f"| {'yes' if plan.localized else 'no'} | {seconds:.1f} |")
        print(lines[-1], flush=True)
    intro = ("The default planner at each delta (`blindloc plan MAP --delta DELTA`, MAP as in "
             f"the first column); *simulated*: {TRIALS:,} robots (seed {SEED}) "
             f"in the physics' C-space (`blindloc simulate PLAN --map MAP --trials {TRIALS} "
             f"--seed {SEED}`), from uniform starts along the boundary with one "
             "accumulated heading error, ± half the 95% interval; *gap*: simulated minus "
             "predicted; *target*: issue 17's max(0.005, half-width). Seconds: planning, "
             "verification and robustness (profiles and paths built beforehand), this 2-core "
             "machine.")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def arcs(worlds: dict[str, World], made: dict[tuple[str, float], tuple[Plan, float]]) -> str:
    """Each delta-0.05 plan simulated with the physics' arcs, and with chords half as long."""
    lines = [f"| map | edges of C: model | physics ({PHYSICS_ARC * 1000:g} mm) | half "
             "| success | half the chord | difference | robots that changed | 95% of the "
             "difference |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, world in worlds.items():
        plan = made[(name, DELTAS[0])][0]
        finer = physics_space(world.map, world.options.region, PHYSICS_ARC / 2)
        headings = [s.heading for s in plan.steps]
        a = world.simulate(plan, TRIALS, SEED)
        b = simulate(finer, headings, plan.settings.sigma, plan.point, world.epsilon,
                     trials=TRIALS, seed=SEED)
        win_a, win_b = a.distance <= world.epsilon + 1e-9, b.distance <= world.epsilon + 1e-9
        changed = float(np.mean(win_a != win_b))
        # The same draws: only the robots whose outcome changed make the difference, so its
        # standard error is that of their signed count.
        half = 1.96 * math.sqrt(changed / TRIALS)
        count = [len(c.vertices) for c in (world.cspace, world.physics, finer)]
        lines.append(f"| {label(name)} | {count[0]} | {count[1]} | {count[2]} | {a.success:.4f} "
                     f"| {b.success:.4f} | {b.success - a.success:+.4f} | {changed:.4f} "
                     f"| ±{half:.4f} |")
        print(lines[-1], flush=True)
    intro = (f"Each delta-0.05 default plan simulated twice with the same {TRIALS:,} robots "
             f"(seed {SEED}): in the physics' C-space (arcs in chords of at most "
             f"{PHYSICS_ARC * 1000:g} mm) and with the chords halved. *Robots that changed*: "
             "the share whose success differs between the two; the difference's 95% interval "
             "comes from them alone.")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def sweeps(worlds: dict[str, World], made: dict[tuple[str, float], tuple[Plan, float]]) -> str:
    """``simulate --sweep`` of each delta-0.05 default plan."""
    parts = []
    for name, world in worlds.items():
        plan = made[(name, DELTAS[0])][0]
        grid = sweep(lambda s, b, w=world, p=plan: w.simulate(p, TRIALS, SEED,
                                                                 sigma=p.settings.sigma * s,
                                                                 bias=b), TRIALS, SEED)
        r = plan.robustness
        said = "" if r is None else (
            f" The plan records noise x{r.noise_scale} and bias "
            f"{'-' if r.bias is None else f'+-{100 * r.bias:g}%'} (its own check, seed 1).")
        head = "| noise scale | " + " | ".join(f"bias {100 * b:+g}%" for b in grid.biases) + " |"
        rows = [head, "|---:|" + "---:|" * len(grid.biases)]
        for s, row in zip(grid.noise_scales, grid.success, strict=True):
            rows.append(f"| {s:g} | " + " | ".join(f"{p:.4f}" for p in row) + " |")
        parts.append(f"**{label(name)}** ({len(plan.steps)} stages).{said}\n\n" + "\n".join(rows))
        print(name, "swept", flush=True)
    intro = (f"`blindloc simulate PLAN --sweep --trials {TRIALS} --seed {SEED}` for every "
             "shipped map's default plan (delta 0.05): simulated success with the heading "
             "noise's std. dev. scaled (rows) and every turn 1 + bias times the commanded one "
             "(columns).")
    return intro + "\n\n" + "\n\n".join(parts) + "\n"


def _send_biased(world: World, pipe: Connection) -> None:
    pipe.send(world.plan(bias_sigma=BIAS_SIGMA))


def biased(world: World, budget: float) -> Plan | None:
    """``blindloc plan MAP --bias-sigma 0.02``, or None if it is not done within ``budget`` s.

    It plans in a child process (forked: the world and its profiles come along), stopped
    when the budget is spent.
    """
    fork = multiprocessing.get_context("fork")
    receive, send = fork.Pipe(duplex=False)
    child = fork.Process(target=_send_biased, args=(world, send))
    child.start()
    send.close()
    try:
        return receive.recv() if receive.poll(budget) else None  # type: ignore[no-any-return]
    finally:
        child.terminate()
        child.join()


def robust(worlds: dict[str, World], made: dict[tuple[str, float], tuple[Plan, float]],
           budget: float = BUDGET) -> str:
    """Plans for a biased spin rate against the default plans, at fixed biases."""
    lines = ["| map | plan | stages | predicted | " + " | ".join(
        f"bias {100 * b:+g}%" for b in CHECKED) + " | worst | seconds |",
             "|---|---|---:|---:|" + "---:|" * len(CHECKED) + "---:|---:|"]
    for name, world in worlds.items():
        t0 = time.perf_counter()
        planned = biased(world, budget)
        seconds = time.perf_counter() - t0
        default, took = made[(name, DELTAS[0])]
        kind = f"--bias-sigma {BIAS_SIGMA:g}"
        for plan, what, spent in ((default, "default", took), (planned, kind, seconds)):
            if plan is None:
                lines.append(f"| {label(name)} | {kind} (stopped after {budget:g} s) | - | - | "
                             + "- | " * len(CHECKED) + f"- | > {budget:g} |")
                print(lines[-1], flush=True)
                continue
            got = [world.simulate(plan, TRIALS, SEED, bias=b, bias_sigma=0.0).success
                   for b in CHECKED]
            worst = min(got)
            mark = "" if plan.localized else " (not localized)"
            lines.append(f"| {label(name)} | {what}{mark} | {len(plan.steps)} "
                         f"| {plan.probability:.4f} | "
                         + " | ".join(f"{p:.4f}" for p in got)
                         + f" | {'**' if worst < 0.95 else ''}{worst:.4f}"
                         f"{'**' if worst < 0.95 else ''} | {spent:.1f} |")
            print(lines[-1], flush=True)
    intro = (f"The default plan (`blindloc plan MAP`, delta 0.05) against `blindloc plan MAP "
             f"--bias-sigma {BIAS_SIGMA:g}`, MAP as in the first column, each simulated with "
             f"{TRIALS:,} robots (seed {SEED}) that all turn 1 + bias times the commanded "
             f"angle (`blindloc simulate PLAN --map MAP --trials {TRIALS} --seed {SEED} --bias "
             "B --bias-sigma 0`); *worst*: the lowest of the three, in "
             "bold below 0.95; *predicted*: the plan's own claim (for the biased plan, over "
             f"B ~ N(0, {BIAS_SIGMA:g}^2)). Seconds: planning, verification and robustness; "
             f"a biased plan still searching after {budget:g} s is stopped (`python -m "
             "benchmarks.robust_table --budget S`).")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--only", choices=["promise", "arcs", "sweep", "robust"], default=None)
    parser.add_argument("--budget", type=float, default=BUDGET,
                        help="seconds a --bias-sigma plan may take before it is stopped")
    args = parser.parse_args()
    worlds = {name: _world(name) for name in MAPS}
    made = _plans(worlds, DELTAS if args.only in (None, "promise") else DELTAS[:1])
    docs = ROOT / "docs" / "results.md"
    if args.only in (None, "promise"):
        fill(docs, "promise", promise(worlds, made))
    if args.only in (None, "arcs"):
        fill(docs, "arcs", arcs(worlds, made))
    if args.only in (None, "sweep"):
        fill(docs, "sweep", sweeps(worlds, made))
    if args.only in (None, "robust"):
        fill(docs, "robust", robust(worlds, made, args.budget))


if __name__ == "__main__":
    main()
