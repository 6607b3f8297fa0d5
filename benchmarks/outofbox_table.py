"""The robot out of the box: ``make results`` (docs/results.md, ``outofbox`` markers).

Per map, ``blindloc simulate MAP --online`` with no plan and nothing calibrated: each robot's
spin rate is off by a bias drawn in +-15% (``--bias -0.15,0.15``), its speed by one drawn in
+-10% (``--speed-bias -0.1,0.1``) on top of the 3% speed error, and the loop starts from the
nominal profile's priors (``--spin-prior 0.1 --speed-prior 0.1``), delta 0.01, at most 30
stages, ``--calibration-stages 6``. The robots run in blocks of ``BLOCK`` (block k on seed
``seed + k``) spread over the cores, so a table is the same whatever the cores. The last row
draws each robot's true latency in 0 .. 0.2 s, which the loop assumes to be 0.1 +- 0.05 s.
A second table carries office robots, their rates known, to a wall point at least 2 m away
after their second drive (``--kidnap 2``) and counts those that noticed: said lost, or
relocalized where they were carried. Every robot that did not say localized, or was wrong, is
named on stderr (map, seed, robot) for a diagnosis. ``--grid`` runs issue 27's grid instead
(``outofbox-grid`` markers): on every shipped map, a row per error of a real robot (a spin
rate exact, or 5%, 10%, 15% off either way; a 10% speed error; put down anywhere; an initial
heading off by N(0, 0.05^2)), :func:`grid_robots` robots a row; each map's rows fill their
own markers (``outofbox-grid-MAP``), so ``--grid --maps MAP`` remakes one map's.

Issue 27 asks for 200 robots per map and row; at 2-30 s of lookahead per robot, a table is
10 to 35 minutes per map on this machine's two cores, and the grid's 200-robot maps over an
hour each (the lab) to about three (the office); ``--grid --rows`` runs some of a map's rows
(printed), so that a long grid can be made in parts. ``--robots`` and ``--maps`` make a
smaller table, printed with ``--print``.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from benchmarks.markers import fill
from benchmarks.shipped import MAPS as SHIPPED
from benchmarks.shipped import label, world
from blindloc.planning.online import Policy, RobotErrors, simulate_online
from blindloc.robot.profile import nominal
from blindloc.sim.simulate import wilson

ROOT = Path(__file__).resolve().parent.parent
MAPS = ["lab", "office", "turtlebot3-world"]
ROBOTS, SEED, BLOCK = 200, 7, 10
#: Robots per row of the grid (``--grid``) on the maps issue 27 asks 200 of, and on the
#: others; blocks of half BLOCK, signed rows by halves.
GRID_ROBOTS, GRID_OTHERS = 200, 10
#: Where the robots' true latency is drawn, seconds, on the map of the last row.
LATENCY, LATENCY_MAP = (0.0, 0.2), "lab"
#: The kidnapping: its map, and the stage after which the robots are carried away.
KIDNAP_MAP, KIDNAP = "office", 2


@dataclass(frozen=True)
class Block:
    """Robots of one seed: their outcome per robot, and the CPU seconds they took.

    CPU seconds of the block's process, not wall time: a row run beside other work on
    this machine's two cores says what it would alone.
    """

    localized: list[bool]
    success: list[bool]
    lost: list[bool]
    stages: list[int]
    spin_error: list[float]
    seconds: float
    kidnapped: list[bool]


@dataclass(frozen=True)
class Errors:
    """A row's robots: spin-rate bias range, speed error, start and initial heading error.

    With ``signed`` the bias is ``+bias[1]`` for the robots of even blocks and ``-bias[1]``
    for those of odd ones: a spin rate that far off, either way.
    """

    what: str
    bias: tuple[float, float] = (-0.15, 0.15)
    signed: bool = False
    speed_sigma: float = 0.03
    start: Literal["boundary", "anywhere"] = "boundary"
    initial_sigma: float = 0.0


#: The robots of the main rows: nothing calibrated, spin rate within +-15%.
OUT_OF_BOX = Errors("spin rate in +-15%")
#: Issue 27's grid, each row one error of a real robot (``--grid``), speed bias in +-10%.
GRID = [Errors("spin rate exact", (0.0, 0.0)),
        *(Errors(f"spin rate {m:.0%} off", (m, m), signed=True) for m in (0.05, 0.1, 0.15)),
        Errors("speed error 10%", speed_sigma=0.10),
        Errors("start anywhere", start="anywhere"),
        Errors("initial heading sigma 0.05 rad", initial_sigma=0.05)]


def block(name: str, robots: int, seed: int, latency: tuple[float, float] | None,
          cache: bool = True, kidnap: int | None = None, errors: Errors = OUT_OF_BOX,
          negative: bool = False) -> Block:
    """Simulate ``robots`` out-of-the-box robots on a shipped map with one seed.

    With ``kidnap`` they are instead robots whose rates are known, carried away after
    that stage. ``negative``: a signed row's robots turn short (see :class:`Errors`).
    """
    from blindloc.cli.timing import make_clock, rate_prior

    w = world(name, cache=cache)
    w.visibility()
    profile = replace(nominal(), speed_sigma=errors.speed_sigma)
    bias = errors.bias
    if errors.signed:
        bias = (-bias[1], -bias[1]) if negative else (bias[1], bias[1])
    t0 = time.process_time()
    out = simulate_online(w.physics, w.cells, w.profiles, profile.sigma, make_clock(profile),
                          Policy(delta=0.01, max_stages=30), robots, seed,
                          errors=RobotErrors(kidnap=kidnap) if kidnap is not None else
                          RobotErrors(start=errors.start, initial_sigma=errors.initial_sigma,
                                      bias=bias, speed_bias=(-0.1, 0.1), latency=latency),
                          rates=rate_prior(profile, *((0.0, 0.0) if kidnap is not None
                                                      else (None, None))))
    return Block([bool(v) for v in out.localized], [bool(v) for v in out.success],
                 [bool(v) for v in out.lost], [int(v) for v in out.stages],
                 [abs(float(m - b)) for b, m, _ in out.spin], time.process_time() - t0,
                 [bool(v) for v in out.kidnapped])


def _blocks(name: str, robots: int, seed: int, jobs: int, latency: tuple[float, float] | None,
            kidnap: int | None = None, errors: Errors = OUT_OF_BOX, size: int = 0
            ) -> list[Block]:
    """``robots`` robots in blocks of ``size`` (BLOCK; block k on seed ``seed + k``)."""
    size = size or BLOCK
    sizes = [min(size, robots - k) for k in range(0, robots, size)]
    n = len(sizes)
    done: list[Block] = []
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        # In order as they end: a 200-robot map runs for half an hour.
        for b in pool.map(block, [name] * n, sizes, [seed + k for k in range(n)],
                          [latency] * n, [True] * n, [kidnap] * n, [errors] * n,
                          [k % 2 == 1 for k in range(n)]):
            done.append(b)
            print(f"{name}: {len(done)} of {n} blocks ({sum(b.localized)} of {len(b.localized)} "
                  f"localized in seed {seed + len(done) - 1})", file=sys.stderr, flush=True)
    for k, b in enumerate(done):
        for i, (loc, ok, lost) in enumerate(zip(b.localized, b.success, b.lost, strict=True)):
            what = ("sure and wrong" if not ok else "") if loc else \
                ("lost" if lost else "out of stages")
            if kidnap is not None:
                what = "" if not b.kidnapped[i] or lost or ok else "fooled"
            if what:
                print(f"{name} seed {seed + k} robot {i}: {what} after {b.stages[i]} stages",
                      file=sys.stderr, flush=True)
    return done


def row(name: str, robots: int, seed: int, jobs: int,
        latency: tuple[float, float] | None = None, errors: Errors | None = None) -> str:
    """One table row: ``robots`` robots in blocks of BLOCK, over ``jobs`` processes.

    With ``errors`` (a row of the grid) the robots run in blocks of half BLOCK, so that a
    signed row's robots turn long and short by halves, and the row names the errors.
    """
    done = _blocks(name, robots, seed, jobs, latency, errors=errors or OUT_OF_BOX,
                   size=BLOCK // 2 if errors is not None else BLOCK)
    blocks = len(done)
    loc = np.concatenate([b.localized for b in done])
    ok = np.concatenate([b.success for b in done])
    lost = np.concatenate([b.lost for b in done])
    stages = np.concatenate([b.stages for b in done])
    err = np.concatenate([b.spin_error for b in done])[loc]
    n, k = len(loc), int(loc.sum())
    right = int((ok & loc).sum())
    lo, hi = wilson(right, k) if k else (0.0, 1.0)
    p50, p95 = np.percentile(stages, [50, 95])
    within = f"{np.mean(err <= 0.01):.2f} (median error {np.median(err):.4f})" if k else "-"
    seeds = _seeds(seed, blocks)
    what = label(name) if latency is None else \
        f"{label(name)}, latency drawn in {latency[0]:g} .. {latency[1]:g} s"
    if errors is not None:
        what = f"{label(name)} | {errors.what}"
    seconds = sum(b.seconds for b in done) / n
    return (f"| {what} | {n} ({seeds}) | {k / n:.3f} | {right} of {k} ({lo:.3f} .. "
            f"{hi:.3f}) | {lost.mean():.3f} | {k - right} | {p50:g} / {p95:.0f} | {within} "
            f"| {seconds:.0f} |")


def grid_robots(name: str) -> int:
    """Robots per row of the grid on a map: :data:`GRID_ROBOTS` on the maps of the tables."""
    return GRID_ROBOTS if name in MAPS else GRID_OTHERS


def grid(robots: int, name: str, seed: int, jobs: int, only: list[int] | None = None) -> str:
    """Issue 27's grid on one map: a row per error of :data:`GRID`, ``robots`` robots each.

    ``only``: the rows of these indices into :data:`GRID` (a row's robots do not depend on
    the other rows, so a grid made in parts is the grid made at once).
    """
    lines = ["| map | the robots' errors | robots | localized | of those, where they believed "
             "(95%) | lost | sure and wrong | stages: median / p95 | spin-rate estimate "
             "within 1% | s / robot |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for errors in (GRID if only is None else [GRID[k] for k in only]):
        lines.append(row(name, robots, seed, jobs, errors=errors))
        print(lines[-1], flush=True)
    return grid_intro(name, robots, seed) + "\n\n" + "\n".join(lines) + "\n"


def grid_intro(name: str, robots: int, seed: int) -> str:
    """The line above a map's grid: the command that made it, and its blocks' seeds."""
    blocks = -(-robots // (BLOCK // 2))
    return (f"`python -m benchmarks.outofbox_table --grid --maps {name} --robots {robots}`: "
            f"{robots} robots a row in blocks of {BLOCK // 2}, {_seeds(seed, blocks)}.")


def _seeds(seed: int, blocks: int) -> str:
    return f"seed {seed}" if blocks == 1 else f"seeds {seed} .. {seed + blocks - 1}"


def kidnap_table(robots: int, seed: int, jobs: int) -> str:
    """The kidnapping's table: how many of the robots carried away noticed."""
    done = _blocks(KIDNAP_MAP, robots, seed, jobs, None, KIDNAP)
    taken = np.concatenate([b.kidnapped for b in done])
    lost = np.concatenate([b.lost for b in done])[taken]
    ok = np.concatenate([b.success for b in done])[taken]
    loc = np.concatenate([b.localized for b in done])[taken]
    n, k = len(taken), int(taken.sum())
    noticed = int((lost | ok).sum())
    lo, hi = wilson(noticed, k) if k else (0.0, 1.0)
    return ("| map | robots | carried away | noticed (95%) | said lost | relocalized where "
            "carried | sure and wrong |\n|---|---:|---:|---:|---:|---:|---:|\n"
            f"| {label(KIDNAP_MAP)} | {n} ({_seeds(seed, len(done))}) | {k} | {noticed} "
            f"({lo:.3f} .. {hi:.3f}) | {int(lost.sum())} | {int((ok & ~lost).sum())} | "
            f"{int((loc & ~ok).sum())} |\n")


def table(robots: int, maps: list[str], seed: int, jobs: int, latency: bool = True) -> str:
    lines = ["| map | robots | localized | of those, where they believed (95%) | lost "
             "| sure and wrong | stages: median / p95 | spin-rate estimate within 1% "
             "| s / robot |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name in maps:
        lines.append(row(name, robots, seed, jobs))
        print(lines[-1], flush=True)
    if latency and LATENCY_MAP in maps:
        lines.append(row(LATENCY_MAP, robots, seed, jobs, LATENCY))
        print(lines[-1], flush=True)
    intro = (f"`blindloc simulate MAP --online --trials {BLOCK} --seed S --bias -0.15,0.15 "
             "--speed-bias -0.1,0.1 --delta 0.01 --max-stages 30` per block of robots, seeds "
             f"S from {seed} (`python -m benchmarks.outofbox_table --robots {robots}`): "
             "nothing calibrated, up to 6 calibration stages; the last row draws each robot's "
             f"true latency in {LATENCY[0]:g} .. {LATENCY[1]:g} s (the loop assumes 0.1 +- "
             "0.05 s). *lost*: the share that said lost; *sure and wrong*: said localized, "
             "not within epsilon of the peak cell; the spin-rate estimate over the localized "
             "robots. Seconds: lookahead per robot, one core each.")
    return intro + "\n\n" + "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robots", type=int, help=f"robots per row (default {ROBOTS}; "
                        f"with --grid {GRID_ROBOTS} on {', '.join(MAPS)}, "
                        f"{GRID_OTHERS} on the others)")
    parser.add_argument("--maps", help="comma-separated map names (default: "
                        f"{','.join(MAPS)}; every shipped map with --grid)")
    parser.add_argument("--grid", action="store_true",
                        help="issue 27's grid of errors instead, a row per error and map")
    parser.add_argument("--rows", help="with --grid: comma-separated indices of its rows to "
                        f"run (0 .. {len(GRID) - 1}, in the table's order; default all), "
                        "printed (--print is implied)")
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--jobs", type=int, default=2, help="processes (default 2: the cores)")
    parser.add_argument("--no-latency-row", action="store_true",
                        help="leave out the row of robots whose latency is drawn")
    parser.add_argument("--kidnap-robots", type=int, default=ROBOTS,
                        help="robots of the kidnapping's table (0: no such table)")
    parser.add_argument("--print", action="store_true", dest="show",
                        help="print the table instead of writing docs/results.md")
    args = parser.parse_args()
    if args.grid:
        only = None if args.rows is None else [int(k) for k in args.rows.split(",")]
        if only is not None and not all(0 <= k < len(GRID) for k in only):
            parser.error(f"--rows takes indices 0 .. {len(GRID) - 1}, got {args.rows}")
        for name in (args.maps or ",".join(SHIPPED)).split(","):
            text = grid(args.robots or grid_robots(name), name, args.seed, args.jobs, only)
            if args.show or only is not None:
                print(text)
            else:
                fill(ROOT / "docs" / "results.md", f"outofbox-grid-{name}", text)
        return
    args.robots = args.robots or ROBOTS
    args.maps = args.maps if args.maps is not None else ",".join(MAPS)
    text = table(args.robots, [m for m in args.maps.split(",") if m], args.seed, args.jobs,
                 not args.no_latency_row)
    if args.kidnap_robots > 0:
        kid = kidnap_table(args.kidnap_robots, args.seed, args.jobs)
        print(kid, flush=True)
        text += (f"\nKidnapped (`blindloc simulate {KIDNAP_MAP} --online --kidnap {KIDNAP} "
                 "--spin-prior 0 --speed-prior 0`, blocks as above): carried to a wall point at "
                 f"least 2 m away after the second drive, rates known. *Noticed*: said lost, "
                 "or ended where it believed (its belief followed it); *sure and wrong*: "
                 "fooled.\n\n" + kid)
    if args.show:
        print(text)
    else:
        fill(ROOT / "docs" / "results.md", "outofbox", text)


if __name__ == "__main__":
    main()
