"""Planning at building scale: where the default planner spends its time, and how it grows.

``bench_plan_phases(lines)`` times each phase the planner reports (its ``phase`` callback) on
the office at delta = 0.01 and on the Willow Garage building, twice in one fresh cache: the
first plan computes the rooms search's map-derived data, the second reads it.
``bench_plan_scaling(lines)`` plans the office and Willow Garage at several epsilons (cells
from about 300 to 9,000; Willow Garage's 17,881 in the phase table) and checks each plan
with 20,000 simulated robots.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from blindloc.planning import Plan, Settings
from blindloc.world import load

ROOT = Path(__file__).resolve().parent.parent
OFFICE = ROOT / "maps" / "office.yaml"
WILLOW = ROOT / "maps" / "willow-garage" / "map.yaml"
JOBS = 2


class _Phases:
    """Seconds spent in each phase, by the phase line's head (sweep counts dropped)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.current = "setup"
        self.since = time.perf_counter()

    def __call__(self, text: str) -> None:
        now = time.perf_counter()
        self.seconds[self.current] = self.seconds.get(self.current, 0.0) + now - self.since
        self.current, self.since = text.split(": sweep")[0], now

    def close(self) -> dict[str, float]:
        self("")
        return self.seconds


def _timed(path: Path, cache: Path, settings: Settings, epsilon: float = 0.05
           ) -> tuple[dict[str, float], float, Plan]:
    t0 = time.perf_counter()
    world = load(path, epsilon, cache=cache)
    world.profiles  # noqa: B018 - the visibility phase
    load_s = time.perf_counter() - t0
    phases = _Phases()
    result = world.plan(settings, jobs=JOBS, phase=phases)
    seconds = {"load, C-space, cells, visibility": load_s, **phases.close()}
    return seconds, time.perf_counter() - t0, result


#: Before issue 15 (commit cc6c425, cProfile on this machine; the old code cannot run here).
BEFORE = (
    "Before issue 15 (commit cc6c425, measured once under cProfile on this machine, the other "
    "core busy): the office at delta 0.01 took 438 s, of which the two greedy runs 384 s "
    "(joint steps 182 s, shapely `covers` for shortest-path legs 105 s), the beam search and "
    "the rooms search 48 s each (the rooms search's gathering cost 73 of its 120 s when run "
    "alone); Willow Garage's visibility took 77 s, and `plan` was still building the "
    "reflex-vertex visibility graph after 5 minutes and 9 GB.")


def bench_plan_phases(lines: list[str]) -> None:
    """Append the per-phase profile of the default planner on the office and Willow Garage."""
    lines += ["## The default planner, before", "", BEFORE, ""]
    for name, path, settings in (("office, delta 0.01", OFFICE, Settings(delta=0.01)),
                                 ("Willow Garage", WILLOW, Settings())):
        with tempfile.TemporaryDirectory() as tmp:
            first, total1, result = _timed(path, Path(tmp), settings)
            again, total2, _ = _timed(path, Path(tmp), settings)
        rows = [f"| {phase} | {first.get(phase, 0.0):.1f} | {again.get(phase, 0.0):.1f} |"
                for phase in dict.fromkeys([*first, *again]) if phase]
        lines += [
            f"## Where the default planner spends its time: {name}", "",
            f"`blindloc plan` with the defaults (`--jobs {JOBS}`), by the phases it reports; "
            "first in an empty cache, then again (the visibility and the rooms search's "
            f"transitions, rooms and expected stages read from the cache). Plan: "
            f"{len(result.steps)} stages, predicted peak {result.probability:.4f}"
            f"{'' if result.localized else ' (not localized)'}.", "",
            "| phase | seconds, first plan | seconds, cached |", "|---|---:|---:|", *rows,
            f"| **total** | **{total1:.1f}** | **{total2:.1f}** |", ""]


def bench_plan_scaling(lines: list[str]) -> None:
    """Append planning time and simulated success against the number of cells."""
    rows = []
    for name, path, epsilon in (("office", OFFICE, 0.2), ("office", OFFICE, 0.1),
                                ("office", OFFICE, 0.05), ("office", OFFICE, 0.025),
                                ("Willow Garage", WILLOW, 0.2), ("Willow Garage", WILLOW, 0.1)):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            world = load(path, epsilon, cache=Path(tmp))
            profiles = world.profiles
            vis = time.perf_counter() - t0
            t1 = time.perf_counter()
            result = world.plan(Settings(), jobs=JOBS)
            seconds = time.perf_counter() - t1
        out = world.simulate(result, trials=20_000, seed=1)
        rows.append(f"| {name} | {epsilon} | {len(world.cells)} | {len(profiles.lo):,} "
                    f"| {vis:.1f} | {seconds:.1f} | {len(result.steps)} "
                    f"| {result.probability:.4f} | {out.success:.4f} ± {out.half_width:.4f} |")
    lines += [
        "## Planning as the map grows", "",
        f"The default planner (`--jobs {JOBS}`, empty cache) on the office and on the Willow "
        "Garage building at several epsilons. *map to profiles*: loading, C-space, cells and "
        "visibility; *planning*: the search. Simulated: 20,000 robots, accumulated heading "
        "error, seed 1.", "",
        "| map | epsilon (m) | cells | intervals | map to profiles (s) | planning (s) "
        "| stages | predicted | simulated |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        *rows, "", "Willow Garage at epsilon 0.05 (17,881 cells): the phase table above.", ""]


if __name__ == "__main__":
    out: list[str] = []
    bench_plan_phases(out)
    bench_plan_scaling(out)
    print("\n".join(out))
