"""Simulated drives: the grid-indexed kernel against brute force, office and Willow Garage.

``bench_drive(lines)`` appends a Markdown section; ``python -m benchmarks.bench_sim`` prints
it alone. Both kernels are timed in this process on the same drives, each repeat of one
straight after the other's, so drift in the machine's speed cancels in the ratios.
"""

from __future__ import annotations

import statistics
import timeit
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from blindloc.sim.simulate import BLOCK, Simulator, simulate
from blindloc.world import load

ROOT = Path(__file__).resolve().parent.parent
MAPS = {"office": ROOT / "maps" / "office.yaml",
        "Willow Garage": ROOT / "maps" / "willow-garage" / "map.yaml"}

#: Drives per timed call (uniform starts on the walls, uniform headings, seed 2).
DRIVES = 4000


def _times(fn: Callable[[], object], repeat: int) -> list[float]:
    """Seconds of each of ``repeat`` calls after a warm-up (numba compiles outside them)."""
    fn()
    return timeit.repeat(fn, repeat=repeat, number=1)


def _per_drive(sim: Simulator, q: NDArray[np.float64], edge: NDArray[np.int64],
               u: NDArray[np.float64]) -> tuple[float, float]:
    """Median seconds per drive: indexed (15 repeats) and brute force (5), interleaved."""
    fast, slow = [], []
    for _ in range(5):
        fast += _times(lambda: sim.drive(q.copy(), edge.copy(), u), repeat=3)
        slow += _times(lambda: sim.drive_every_edge(q.copy(), edge.copy(), u), repeat=1)
    return statistics.median(fast) / len(q), statistics.median(slow) / len(q)


def bench_drive(lines: list[str]) -> None:
    """Append the section: microseconds per drive, indexed and brute force, on both maps.

    Parameters
    ----------
    lines : list of str
        Markdown lines, extended in place.
    """
    rows = []
    per_drive: dict[str, tuple[float, float]] = {}
    whole: dict[str, float] = {}
    for name, path in MAPS.items():
        # Willow Garage's C-space takes some seconds on the first load, then comes from
        # the cache.
        cspace = load(path).cspace
        sim = Simulator(cspace)
        rng = np.random.default_rng(2)
        q, edge = sim.uniform_starts(DRIVES, rng)
        u = rng.uniform(-np.pi, np.pi, DRIVES)
        qa, ea, qb, eb = q.copy(), edge.copy(), q.copy(), edge.copy()
        moved = float(np.mean(sim.drive(qa, ea, u)))
        sim.drive_every_edge(qb, eb, u)
        # A fast wrong answer is no result.
        assert np.array_equal(qa, qb) and np.array_equal(ea, eb), name
        t_fast, t_slow = _per_drive(sim, q, edge, u)
        per_drive[name] = (t_fast, t_slow)
        g = sim.grid
        rows.append(f"| {name} | {len(sim.a):,} | {g.nx} x {g.ny} of {g.cell:g} m "
                    f"| {len(g.items) / len(sim.a):.2f} | {moved:.0%} | {t_fast * 1e6:.2f} us "
                    f"| {t_slow * 1e6:.2f} us | {t_slow / t_fast:.0f}x |")
        headings = list(np.random.default_rng(0).uniform(-np.pi, np.pi, 40))
        target = (float(sim.a[0, 0]), float(sim.a[0, 1]))
        whole[name] = statistics.median(_times(
            partial(simulate, cspace, headings, 0.01, target, 0.05, trials=20_000, seed=1),
            repeat=3))
    office, willow = per_drive["office"], per_drive["Willow Garage"]
    # simulate --jobs: 100,000 robots (five blocks) on one process and on two, interleaved.
    cspace = load(MAPS["office"]).cspace
    headings = list(np.random.default_rng(0).uniform(-np.pi, np.pi, 40))
    target = (float(cspace.rings[0][0][0]), float(cspace.rings[0][0][1]))
    runs = {j: partial(simulate, cspace, headings, 0.01, target, 0.05, trials=5 * BLOCK,
                       seed=1, jobs=j) for j in (1, 2)}
    assert np.array_equal(runs[1]().final, runs[2]().final)
    spans: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(3):
        for j, fn in runs.items():
            spans[j] += timeit.repeat(fn, repeat=1, number=1)
    one, two = statistics.median(spans[1]), statistics.median(spans[2])
    lines += [
        "## Simulated drives: grid-indexed against brute force, office and Willow Garage", "",
        f"{DRIVES:,} drives from uniform points on the walls along uniform headings (seed 2); "
        "a robot whose heading points into its wall stays at once (the moved column). "
        "Brute force tests every edge of C; the indexed kernel walks a uniform grid over "
        "them and gives the same edge and point, bit for bit. Medians of 15 repeats "
        "(indexed) and 5 (brute force), interleaved.", "",
        "| map | edges of C | grid | grid cells per edge | moved | indexed, per drive "
        "| brute force, per drive | brute / indexed |",
        "|---|---:|---|---:|---:|---:|---:|---:|", *rows, "",
        f"Willow Garage / office, per drive: indexed {willow[0] / office[0]:.1f}x "
        f"(target: at most 3x), brute force {willow[1] / office[1]:.1f}x. A whole "
        "`simulate` of 40 random headings x 20,000 trials (indexed, median of 3): office "
        f"{whole['office']:.2f} s, Willow Garage {whole['Willow Garage']:.2f} s.", "",
        f"`simulate --jobs` on the office, 40 random headings x {5 * BLOCK:,} robots (five "
        f"blocks of {BLOCK:,}, the same numbers on any number of processes; medians of 3, "
        f"interleaved): one process {one:.2f} s, two {two:.2f} s, {one / two:.2f}x.", ""]


if __name__ == "__main__":
    out: list[str] = []
    bench_drive(out)
    print("\n".join(out))
