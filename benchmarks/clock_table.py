"""Open loop against closed loop: ``make results`` (docs/results.md, ``clock`` markers).

For every shipped map: the default open-loop plan at delta 0.01 (``blindloc plan MAP --delta
0.01``: its stages, and its success over 20,000 robots, seed 7) against ``blindloc simulate
PLAN --map MAP --online --trials ROBOTS --seed 7 --speed-sigma S --latency-sigma 0.02
--spin-prior 0 --speed-prior 0``: the closed loop, its rates known, on ``ROBOTS`` simulated
robots whose drives are timed by the drive-time model at speed errors S of 1%, 3% and 10% (a
known robot's clock, DriveClock's defaults: latency 0.1 s +- 0.02 s, a 15 ms poll; an
uncalibrated profile says +- 0.05 s), with the plan's sigma and delta, as
that command runs it. The many-robot rows of docs/results.md: ``--maps lab --robots 400
--seed 11 --speed-errors 0.03`` (and the office with 383), printed instead of written.

``--many`` (``clock-many`` markers, issue 29): the closed loop alone, from the map (``blindloc
simulate MAP --online``, no plan), on 400 robots per shipped map at a 3% speed error, with the
CPU seconds its lookahead takes per decision; ``--many --willow`` the same on the Willow
Garage building (``clock-many-willow`` markers; about an hour of two cores, not in ``make
results``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from benchmarks.markers import fill
from benchmarks.shipped import MAPS, label, world
from blindloc.belief.clock import DriveClock
from blindloc.planning.online import Policy, simulate_online
from blindloc.world import load

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = 20
SEED = 7
DELTA = 0.01
SPEED_ERRORS = (0.01, 0.03, 0.1)
#: ``--many``: robots per map, and their speed error.
MANY, MANY_SPEED = 400, 0.03


def table(robots: int, maps: list[str] = MAPS, seed: int = SEED,
          speed_errors: tuple[float, ...] = SPEED_ERRORS, jobs: int = 2) -> str:
    lines = ["| map | open loop: stages | success | speed error | closed loop: median "
             "| 95th pct | localized | success | seconds per robot |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name in maps:
        w = world(name)
        w.visibility()
        plan = w.plan(delta=DELTA)
        open_loop = w.simulate(plan, 20_000, SEED)
        for speed_sigma in speed_errors:
            t0 = time.perf_counter()
            # As simulate --online runs it: the plan's sigma and delta, the clock of a robot
            # whose latency is known (DriveClock's defaults) at this speed error.
            out = simulate_online(w.physics, w.cells, w.profiles, plan.settings.sigma,
                                  DriveClock(speed_sigma=speed_sigma),
                                  Policy(delta=plan.settings.delta), trials=robots, seed=seed,
                                  jobs=jobs)
            # Each robot on one core: the same robots whatever the jobs (issue 29).
            seconds = (time.perf_counter() - t0) * min(jobs, robots) / robots
            lo, hi = out.ci95
            p50, p95 = np.percentile(out.stages, [50, 95])
            lines.append(f"| {label(name)} | {len(plan.steps)} | {open_loop.success:.4f} "
                         f"| {speed_sigma:.0%} | {p50:g} | {p95:.0f} "
                         f"| {out.localized.mean():.3f} | {out.rate:.3f} ({lo:.3f} .. "
                         f"{hi:.3f}) | {seconds:.1f} |")
            print(lines[-1], flush=True)
    intro = (f"The default open-loop plan (`blindloc plan MAP --delta {DELTA}`, MAP as in the "
             "first column) against the closed loop (`blindloc simulate PLAN --map MAP "
             f"--online --trials {robots} --seed {seed} --speed-sigma S --latency-sigma 0.02 "
             f"--spin-prior 0 --speed-prior 0`) on {robots} "
             f"simulated robots per speed error; *median*, *95th pct*: stages until the "
             f"belief's peak reached {Policy(delta=DELTA).localized_at:g} (1 - delta/10); "
             "*success*: robots within epsilon of that peak cell (95% interval). The open "
             "loop's stages are the same for every robot; its success is over 20,000 "
             f"robots (`--trials 20000 --seed {SEED}`). Seconds: the policy's lookahead per "
             "robot, one core each, this 2-core machine.")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def many(robots: int = MANY, maps: list[str] = MAPS, seed: int = SEED, jobs: int = 2) -> str:
    """The closed loop from the map alone on ``robots`` robots per map, a 3% speed error.

    As ``blindloc simulate MAP --online`` runs it (the nominal robot's sigma, delta 0.01);
    its seconds are CPU seconds, so that a table made beside other work says what a robot
    would pause for.
    """
    lines = ["| map | robots | localized | of those, where they believed (95%) | sure and wrong "
             "| stages: median / p95 | s / decision | s / robot |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name in maps:
        w = world(name)
        w.visibility()
        out = simulate_online(w.physics, w.cells, w.profiles, 0.01,
                              DriveClock(speed_sigma=MANY_SPEED), Policy(delta=DELTA),
                              trials=robots, seed=seed, jobs=jobs)
        k, right = int(out.localized.sum()), int(out.success.sum())
        lo, hi = out.right_ci95
        p50, p95 = np.percentile(out.stages, [50, 95])
        lines.append(f"| {label(name)} | {robots} | {k / robots:.3f} | {right} of {k} "
                     f"({lo:.3f} .. {hi:.3f}) | {out.wrong} | {p50:g} / {p95:.0f} "
                     f"| {out.decision_seconds:.3f} | {out.thinking.sum() / robots:.2f} |")
        print(lines[-1], flush=True)
    intro = (f"`blindloc simulate MAP --online --trials {robots} --seed {seed} --speed-sigma "
             f"{MANY_SPEED:g} --latency-sigma 0.02 --spin-prior 0 --speed-prior 0` (`python -m "
             "benchmarks.clock_table --many`): the closed loop from the map alone, its rates "
             f"known, {robots} robots per map, delta {DELTA}. *s / decision*: CPU seconds of "
             "lookahead per heading chosen (every stage's but the first, which the robots of "
             "a run share); *s / robot*: CPU seconds of lookahead and belief updates per "
             "robot, each robot on one core.")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def willow_rows(robots: int, speed_errors: tuple[float, ...]) -> list[str]:
    """The closed loop on the Willow Garage building: a table row per speed error."""
    w = load(ROOT / "maps" / "willow-garage" / "map.yaml")
    w.visibility()
    rows = []
    for speed_sigma in speed_errors:
        t0 = time.perf_counter()
        out = simulate_online(w.physics, w.cells, w.profiles, 0.01,
                              DriveClock(speed_sigma=speed_sigma), Policy(delta=DELTA),
                              trials=robots, seed=SEED,
                              progress=lambda r, n: print(f"robot {r} of {n}", flush=True))
        seconds = (time.perf_counter() - t0) / robots
        lo, hi = out.ci95
        p50, p95 = np.percentile(out.stages, [50, 95])
        rows.append(f"| {speed_sigma:.0%} | {p50:g} | {p95:.0f} | {out.localized.mean():.3f} "
                    f"| {out.rate:.3f} ({lo:.3f} .. {hi:.3f}) | {seconds:.0f} |")
        print(rows[-1], flush=True)
    return rows


def willow(robots: int, speed_errors: tuple[float, ...]) -> str:
    """The Willow Garage table, for docs/results.md."""
    intro = (f"Willow Garage (17,881 cells): the closed loop on {robots} simulated robots "
             f"(seed {SEED}) per speed error; columns as above. The open loop: 15 stages, "
             "0.025 predicted (not localized).")
    head = ["| speed error | closed loop: median | 95th pct | localized | success "
            "| seconds per robot |", "|---:|---:|---:|---:|---:|---:|"]
    return intro + "\n\n" + "\n".join(head + willow_rows(robots, speed_errors)) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robots", type=int,
                        help=f"robots per map (default {ROBOTS}; {MANY} with --many)")
    parser.add_argument("--willow", action="store_true",
                        help="only the Willow Garage building (about 16 s of CPU per robot and "
                             "speed error)")
    parser.add_argument("--maps", help="comma-separated map names; print, do not write")
    parser.add_argument("--print", action="store_true", dest="show",
                        help="with --willow: print the rows, do not write")
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--speed-errors", default=",".join(f"{v:g}" for v in SPEED_ERRORS))
    parser.add_argument("--many", action="store_true",
                        help=f"the closed loop from the map alone, {MANY} robots per map "
                             f"at a {MANY_SPEED * 100:g}%% speed error (clock-many markers; "
                             "with --maps, printed)")
    parser.add_argument("--jobs", type=int, default=2,
                        help="processes for the robots (default 2: the cores)")
    args = parser.parse_args()
    errors = tuple(float(v) for v in args.speed_errors.split(","))
    robots = args.robots or ROBOTS
    if args.many:
        names = args.maps.split(",") if args.maps else ["willow-garage"] if args.willow \
            else MAPS
        text = many(args.robots or MANY, names, args.seed, args.jobs)
        if args.maps:
            print(text)
        else:
            fill(ROOT / "docs" / "results.md", "clock-many-willow" if args.willow
                 else "clock-many", text)
    elif args.maps:
        print(table(robots, args.maps.split(","), args.seed, errors, args.jobs))
    elif args.willow and args.show:
        willow_rows(robots, errors)
    elif args.willow:
        fill(ROOT / "docs" / "results.md", "clock-willow", willow(robots, errors))
    else:
        fill(ROOT / "docs" / "results.md", "clock", table(robots, jobs=args.jobs))


if __name__ == "__main__":
    main()
