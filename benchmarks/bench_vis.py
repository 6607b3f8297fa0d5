"""Visibility on maps up to a building: the construction per interval of output (issue 15).

``bench_visibility_scale(lines)`` appends a Markdown section: for the office, the turtlebot3
world and the Willow Garage building, the profiles built among the edges the triangular
expansion hands each source (new) and among every edge of C (old, the construction before
issue 15, kept as the fallback), their times, peak memory and how far apart they are.
"""

from __future__ import annotations

import statistics
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np

from blindloc.geometry.expansion import seen_edges, triangulate
from blindloc.geometry.visibility import Profiles, _profiles
from blindloc.world import load

ROOT = Path(__file__).resolve().parent.parent
MAPS = (("office", ROOT / "maps" / "office.yaml"),
        ("turtlebot3-world", ROOT / "maps" / "turtlebot3-world" / "map.yaml"),
        ("willow-garage", ROOT / "maps" / "willow-garage" / "map.yaml"))


def _seconds(fn: Callable[[], Profiles], budget: float) -> tuple[float, Profiles]:
    """Median seconds of up to five runs, stopping once ``budget`` seconds are spent."""
    times: list[float] = []
    while True:
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        if len(times) == 5 or sum(times) > budget:
            return statistics.median(times), out


def _peak(fn: Callable[[], Profiles]) -> int:
    """Bytes at the peak of what tracemalloc saw allocated during one run."""
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _apart(new: Profiles, old: Profiles) -> str:
    """How the two constructions differ: sources with other interval counts, bound shifts."""
    dn, do = np.diff(new.offsets), np.diff(old.offsets)
    same = dn == do
    kn, ko = np.repeat(same, dn), np.repeat(same, do)
    targets = np.array_equal(new.target[kn], old.target[ko])
    shift = max(float(np.abs(new.lo[kn] - old.lo[ko]).max(initial=0)),
                float(np.abs(new.hi[kn] - old.hi[ko]).max(initial=0)))
    if np.array_equal(new.offsets, old.offsets) and targets and shift == 0:
        return "identical"
    text = f"targets {'equal' if targets else 'DIFFER'}, bounds within {shift:.1g} rad"
    if not same.all():
        text += (f"; {int((~same).sum())} sources with other counts "
                 f"({len(old.lo) - len(new.lo):+d} intervals in the old)")
    return text


def bench_visibility_scale(lines: list[str]) -> None:
    rows = []
    notes = []
    for name, path in MAPS:
        w = load(path, 0.05, cache=False)
        cspace, cells = w.cspace, w.cells
        edges = len(cspace.edges()[0])
        tri = triangulate(cspace)
        # The walk whatever the map's size (visibility_profiles skips it below
        # EXPANSION_EDGES); numba compiles (or loads) it once first.
        _profiles(cspace, cells, tri)
        t_new, new = _seconds(lambda c=cspace, s=cells, t=tri: _profiles(c, s, t), budget=20)
        t_old, old = _seconds(lambda c=cspace, s=cells: _profiles(c, s, None), budget=20)
        m_new = _peak(lambda c=cspace, s=cells, t=tri: _profiles(c, s, t))
        # The old construction on the building takes minutes: timed once, not traced.
        m_old = _peak(lambda c=cspace, s=cells: _profiles(c, s, None)) if t_old < 20 else None
        seen = (np.mean([len(seen_edges(tri, cells.mid[i], float(cells.normal_angle[i]),
                                        int(cells.edge[i]))) for i in range(len(cells))])
                if tri is not None else float(edges))
        t = len(new.lo)
        old_mem = f"{m_old / 2**20:.0f} MiB" if m_old is not None else "not traced"
        rows.append(f"| {name} | {len(cells)} | {edges} | {seen:.0f} | {t} "
                    f"| {t_old:.2f} s | {t_old / len(old.lo) * 1e6:.2f} us "
                    f"| {t_new:.2f} s | {t_new / t * 1e6:.2f} us | {t_old / t_new:.1f}x "
                    f"| {old_mem} | {m_new / 2**20:.0f} MiB | {m_new / t:.0f} B |")
        notes.append(f"{name}: {_apart(new, old)}")
    lines += [
        "## Visibility on larger maps: only the edges a source may see", "",
        "New: each source's profile among the edges a triangular expansion over a "
        "triangulation of C hands it (a superset, by a 1e-9 rad margin, of those it sees); "
        "old: among every edge of C, as before issue 15 (`visibility._profiles(..., None)`, "
        "the fallback). Epsilon 0.05 m, robot radius 0.17 m; times are medians of up to "
        "five runs within 20 s (one run of the old on the building); peak memory is what "
        "tracemalloc saw allocated during a separate run (numpy arrays and temporaries, "
        "the kept profiles included; numba's small per-source buffers are not traced).", "",
        "| map | cells | edges of C | edges per source | intervals | old | old per interval "
        "| new | new per interval | speed-up | old peak memory | new peak memory "
        "| new memory per interval |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|", *rows, "",
        "Old against new: " + "; ".join(notes) + ". Intervals that differ in count are "
        "slivers near 1e-12 rad where a ray grazes a vertex within rounding.", ""]
