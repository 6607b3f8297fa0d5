"""The closed loop's thinking time, per decision and per phase (``make bench``).

``bench_online(lines)`` runs ``simulate_online`` on the office and on the Willow Garage
building, one process, one core, and times each of the loop's calls as a robot makes them:

- *decision*: the lookahead that picks the next heading over the candidates (``choose_from``,
  or ``choose_telling`` while the loop calibrates), the pause before a drive; the first
  drive's heading is chosen once for every robot, before any is put down, and is not
  counted;
- *belief update*: :meth:`Localizer.update`, the pause after a drive, of which the rate
  nodes' update (:meth:`Rates.update`, replays included when the nodes are placed anew) and
  the drives of the alternatives that watch for a lost robot are the parts.

Two settings: the rates known (``benchmarks.clock_table``'s robots), and the loop as
``blindloc simulate MAP --online`` runs it by default, nothing calibrated (spin rate and
speed each within +-20%). Run alone: ``python -m benchmarks.bench_online [--robots N]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from blindloc.belief.clock import DriveClock
from blindloc.planning import localizer
from blindloc.planning.localizer import Localizer
from blindloc.planning.lookahead import Policy
from blindloc.planning.online import simulate_online
from blindloc.planning.rates import RatePrior, Rates
from blindloc.world import load

ROOT = Path(__file__).resolve().parent.parent
MAPS = {"office": ROOT / "maps" / "office.yaml",
        "Willow Garage": ROOT / "maps" / "willow-garage" / "map.yaml"}
#: What the phases are, as (table column, class, method).
PHASES = [("decision", localizer, "choose_from"), ("decision", localizer, "choose_telling"),
          ("belief update", Localizer, "update"),
          ("of which rates", Rates, "update"),
          ("of which alternatives", Localizer, "_drive_alternatives")]
#: Robots per map and setting, and their seed (the Willow Garage rows take longest).
ROBOTS, SEED = {"office": 3, "Willow Garage": 1}, 7


@contextmanager
def timed(phases: list[tuple[str, Any, str]]) -> Iterator[dict[str, list[float]]]:
    """Record the seconds of every call of each phase's method while the block runs."""
    found: dict[str, list[float]] = defaultdict(list)
    saved = [(cls, name, getattr(cls, name)) for _, cls, name in phases]
    for (label, cls, name), (_, _, fn) in zip(phases, saved, strict=True):
        def wrap(*a: Any, _fn: Callable[..., Any] = fn, _label: str = label,
                 **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return _fn(*a, **k)
            finally:
                found[_label].append(time.perf_counter() - t)
        setattr(cls, name, wrap)
    try:
        yield found
    finally:
        for cls, name, fn in saved:
            setattr(cls, name, fn)


def run(path: Path, robots: int, rates: RatePrior | None) -> tuple[dict[str, list[float]],
                                                                    float, list[int]]:
    """Time ``robots`` closed-loop robots on one map; the phases, seconds, stages."""
    w = load(path)
    w.visibility()
    policy = Policy(delta=0.01)
    # Loads the compiled kernels and fills the map's caches outside the timing (with the
    # rates known: the first heading of a loop that learns them is not cheap).
    simulate_online(w.physics, w.cells, w.profiles, 0.01, DriveClock(), Policy(max_stages=2),
                    trials=1, seed=SEED)
    t0 = time.perf_counter()
    with timed(PHASES) as found:
        out = simulate_online(w.physics, w.cells, w.profiles, 0.01, DriveClock(), policy,
                              trials=robots, seed=SEED, rates=rates)
    # The first lookahead is the heading every robot starts with, chosen once before any.
    found["first heading"], found["decision"] = found["decision"][:1], found["decision"][1:]
    return dict(found), time.perf_counter() - t0, [int(s) for s in out.stages]


def bench_online(lines: list[str], robots: dict[str, int] | None = None) -> None:
    """Append the closed loop's per-decision table."""
    robots = robots or ROBOTS
    rows = []
    for name, path in MAPS.items():
        for setting, rates in (("rates known", None),
                               ("nothing calibrated", RatePrior(spin=0.1, speed=0.1))):
            found, seconds, stages = run(path, robots[name], rates)
            cells = []
            for label in dict.fromkeys(label for label, _, _ in PHASES):
                t = found.get(label, [])
                cells.append(f"{statistics.median(t):.3f} / {np.percentile(t, 90):.3f}"
                             if t else "-")
            first = found["first heading"][0]
            rows.append(f"| {name} | {setting} | {robots[name]} | {sum(stages)} | "
                        + " | ".join(cells) + f" | {first:.1f} | "
                        f"{(seconds - first) / robots[name]:.1f} |")
    lines += [
        "## The closed loop's thinking, per decision and per phase", "",
        f"`simulate_online` at delta 0.01, a 3% speed error, seed {SEED}, one process (BLAS "
        "on one thread). Seconds per call, median / 90th percentile over every call the "
        "robots made: the *decision* is the lookahead that picks the next heading (the "
        "robot waits on it before each drive); the *belief update* takes the drive's "
        "duration (the rate nodes' update, with the replays of nodes placed anew, and the "
        "drives of the alternatives that watch for a lost robot, are its parts). The first "
        "heading, the same for every robot, is chosen once before any starts: its seconds "
        "are apart, and not in the seconds per robot. Issue 29 "
        "asks for a median decision of at most 1.0 s on Willow Garage and 0.1 s on the "
        "office.", "",
        "| map | rates | robots | stages | decision | belief update | of which rates "
        "| of which alternatives | first heading, once (s) | s / robot |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|", *rows, ""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robots", type=int, help="robots per map and setting")
    parser.add_argument("--maps", default=",".join(MAPS), help="comma-separated map names")
    args = parser.parse_args()
    chosen = args.maps.split(",")
    for name in list(MAPS):
        if name not in chosen:
            del MAPS[name]
    lines: list[str] = []
    bench_online(lines, {n: args.robots or ROBOTS[n] for n in MAPS})
    print("\n".join(lines))


if __name__ == "__main__":
    main()
