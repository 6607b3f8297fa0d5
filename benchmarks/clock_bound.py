"""How few stages any closed loop can need: ``make results`` (docs/results.md, ``clock-bound``).

A closed loop's first heading is chosen before anything is measured, so it is the same for
every robot; its second is chosen from the belief the first duration left. For each of
``HEADINGS`` first headings this drives ``ROBOTS`` simulated robots (uniform on the
boundary, heading error N(0, sigma^2) per stage, a 3% speed error) once, updates each belief
with its duration, and asks of every one of ``HEADINGS`` second headings what share of its
``SAMPLES`` sampled durations leaves a peak of at least 0.99 (the lookahead's own
prediction,
:func:`~blindloc.planning.online.outcomes`). The best second heading's share, averaged over
the robots, is the chance that the best closed loop localizes within two stages. Taking the
best of noisy shares overstates it: a bound in the policy's favour. The three best first
headings are then measured again on ``5 * ROBOTS`` fresh robots. If even the best stays
below one half, no policy has a median of two stages.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from benchmarks.markers import fill
from blindloc.belief.cell import uniform_prior
from blindloc.belief.clock import DriveClock, timed_step
from blindloc.belief.joint import joint_prior
from blindloc.planning.online import lookahead, outcomes
from blindloc.sim.simulate import Simulator
from blindloc.world import World, load

ROOT = Path(__file__).resolve().parent.parent
MAPS = ["lab"]
HEADINGS = 32
SAMPLES = 64
ROBOTS = 40
SIGMA = 0.01
DELTA = 0.01
SEED = 5


def two_stages(world: World, first: float, robots: int, rng: np.random.Generator,
               clock: DriveClock) -> np.ndarray:
    """Each robot's best chance, after one drive at ``first``, of 0.99 after the next."""
    cells, profiles = world.cells, world.profiles
    sim = Simulator(world.physics)
    q, edge = sim.uniform_starts(robots, rng)
    before = q.copy()
    sim.drive(q, edge, first + SIGMA * rng.standard_normal(robots))
    seconds = clock.sample(np.hypot(*(q - before).T), rng)
    prior = joint_prior(uniform_prior(cells), SIGMA, 40)
    best = np.zeros(robots)
    for r in range(robots):
        belief, _ = timed_step(prior, profiles, cells, first, SIGMA, float(seconds[r]), clock)
        if belief.marginal().max() >= 1 - DELTA:
            best[r] = 1.0
            continue
        spread, errors = lookahead(belief, SIGMA)
        for c in range(HEADINGS):
            post = outcomes(spread, errors, belief.width, 2 * math.pi * c / HEADINGS - math.pi,
                            profiles, cells, clock, SAMPLES, rng)
            if post is not None:
                best[r] = max(best[r], float((post.max(axis=0) >= 1 - DELTA).mean()))
    return best


def table(robots: int) -> str:
    clock = DriveClock(speed_sigma=0.03)
    lines = ["| map | first heading (rad) | robots | best chance of 0.99 within two stages "
             "(95%) |", "|---|---:|---:|---:|"]
    for name in MAPS:
        world = load(ROOT / "maps" / f"{name}.yaml")
        world.visibility()
        rng = np.random.default_rng(SEED)
        scan = []
        for c in range(HEADINGS):
            u = 2 * math.pi * c / HEADINGS - math.pi
            scan.append((float(two_stages(world, u, robots, rng, clock).mean()), u))
            print(f"{name} {u:+.3f}: {scan[-1][0]:.3f}", flush=True)
        for _, u in sorted(scan, reverse=True)[:3]:
            chance = two_stages(world, u, 5 * robots, rng, clock)
            half = 1.96 * chance.std(ddof=1) / math.sqrt(len(chance))
            lines.append(f"| {name} | {u:+.3f} | {len(chance)} | {chance.mean():.3f} "
                         f"({chance.mean() - half:.3f} .. {chance.mean() + half:.3f}) |")
            print(lines[-1], flush=True)
    intro = (f"The best first headings of {HEADINGS} (each scanned on {robots} robots, then "
             f"measured again on {5 * robots}), a 3% speed error, sigma {SIGMA} rad, seed "
             f"{SEED}: the robots' mean over their best of {HEADINGS} second headings of the "
             f"share of {SAMPLES} sampled durations that leave a peak of 0.99 "
             "(`benchmarks/clock_bound.py`).")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robots", type=int, default=ROBOTS)
    args = parser.parse_args()
    fill(ROOT / "docs" / "results.md", "clock-bound", table(args.robots))


if __name__ == "__main__":
    main()
