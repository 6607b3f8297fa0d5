"""blindloc benchmarks: ``make bench`` (``python -m benchmarks.run --out docs/benchmarks.md``).

Every ratio compares two things measured in this same process on this machine; times are
medians over repeats after a warm-up (numba compiles the step kernel once, outside the timing).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
import timeit
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy
import shapely

from benchmarks.bench_online import bench_online
from benchmarks.bench_plan import bench_plan_phases, bench_plan_scaling
from benchmarks.bench_sim import bench_drive
from benchmarks.bench_vis import bench_visibility_scale
from benchmarks.shipped import MAPS, world
from benchmarks.sim_table import TRIALS
from blindloc import __version__
from blindloc.belief.cell import step, uniform_prior
from blindloc.belief.joint import joint_prior, joint_step
from blindloc.geometry.cells import Cells
from blindloc.geometry.cspace import CSpace
from blindloc.geometry.paths import Geometry, path_graph
from blindloc.geometry.visibility import Profiles, visibility_profiles
from blindloc.planning import Plan, Settings, auto_searches
from blindloc.planning.state import _outcome, _Planner
from blindloc.sim.simulate import Simulator, simulate
from blindloc.world import World, load
from tests.reference import visible_pieces

ROOT = Path(__file__).resolve().parent.parent
OFFICE = ROOT / "maps" / "office.yaml"


def median_time(fn: Callable[[], object], repeat: int, number: int = 1) -> float:
    """Median seconds per call over ``repeat`` rounds of ``number`` calls."""
    fn()
    return statistics.median(timeit.repeat(fn, repeat=repeat, number=number)) / number


def build(epsilon: float) -> tuple[CSpace, Cells]:
    w = load(OFFICE, epsilon, cache=False)
    return w.cspace, w.cells


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os

    return (f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy "
            f"{np.__version__}, scipy {scipy.__version__}, shapely {shapely.__version__}, "
            f"blindloc {__version__}")


def bench_visibility(lines: list[str], sample: int) -> None:
    cspace, cells = build(0.05)
    profiles = visibility_profiles(cspace, cells)
    fast = median_time(lambda: visibility_profiles(cspace, cells), repeat=5)
    poly = cspace.polygon()
    shapely.prepare(poly)
    rng = np.random.default_rng(0)
    chosen = rng.choice(len(cells), size=sample, replace=False)
    per_source = [median_time(lambda i=int(i): visible_pieces(cspace, cells, i, poly), repeat=1)
                  for i in chosen]
    ref = statistics.median(per_source)
    fast_per = fast / len(cells)
    lines += [
        "## Visibility profiles, office map, epsilon = 0.05 m", "",
        "| cells | breakpoints (intervals) | fast, whole map | fast, per cell "
        "| literal reference, per cell | reference / fast |",
        "|---:|---:|---:|---:|---:|---:|",
        f"| {len(cells)} | {len(profiles.lo)} | {fast:.3f} s | {fast_per * 1e3:.3f} ms "
        f"| {ref * 1e3:.1f} ms | {ref / fast_per:.0f}x |", "",
        f"The literal reference (`tests/reference.py`: explicit V_i by shapely containment "
        f"tests between the critical points of every cell) was timed on {sample} cells drawn "
        f"with a fixed seed, since all {len(cells)} would take about "
        f"{ref * len(cells) / 60:.0f} minutes; the ratio compares medians per source cell. "
        f"Target: at least 20x.", ""]


def bench_step(lines: list[str]) -> None:
    cspace, cells = build(0.05)
    profiles = visibility_profiles(cspace, cells)
    m = len(cells)
    weights = np.random.default_rng(1).random(len(profiles.lo))
    uniform = uniform_prior(cells)
    tracked = uniform
    headings = [1.2, -0.4, 2.6, 0.9, -2.0, 0.3, 1.9, -1.1, 2.9]
    for k, u in enumerate(headings, start=1):
        tracked = step(tracked, profiles, u, k, 0.01)
    rows = []
    for label, belief in (("uniform prior (every cell carries mass)", uniform),
                          ("after 9 tracked stages", tracked)):
        # Each heading's stage is timed back to back with the baseline, so that drift in the
        # machine's speed cancels in the ratio.
        pairs = [(median_time(lambda u=u, b=belief: step(b, profiles, u, 10, 0.01),
                              repeat=15, number=50),
                  median_time(lambda: np.bincount(profiles.target, weights=weights,
                                                  minlength=m), repeat=15, number=50))
                 for u in (0.3, 1.0, 2.0, -1.5, -2.7, 2.9)]
        t = statistics.median(p[0] for p in pairs)
        base = statistics.median(p[1] for p in pairs)
        ratio = statistics.median(p[0] / p[1] for p in pairs)
        worst = max(p[0] / p[1] for p in pairs)
        rows.append(f"| {label} | {t * 1e6:.0f} us | {base * 1e6:.0f} us "
                    f"| {ratio:.2f} | {worst:.2f} |")
    lines += [
        "## One belief stage at k = 10 (sigma = 0.01 rad), office map", "",
        f"Baseline: one `np.bincount` over all {len(profiles.lo)} breakpoints of the map, "
        "the least a dense stage could cost. Medians over six headings; the worst heading's "
        "ratio beside them.", "",
        "| belief | one stage | one bincount pass | ratio (target < 1) | worst heading |",
        "|---|---:|---:|---:|---:|", *rows, ""]


def bench_joint(lines: list[str]) -> None:
    cspace, cells = build(0.05)
    profiles = visibility_profiles(cspace, cells)
    headings = [1.2, -0.4, 2.6, 0.9, -2.0, 0.3, 1.9, -1.1, 2.9]
    paper = uniform_prior(cells)
    joint = joint_prior(paper, 0.01, 200)
    for k, u in enumerate(headings, start=1):
        paper = step(paper, profiles, u, k, 0.01)
        joint = joint_step(joint, profiles, u, k, 0.01)
    bins = int(np.count_nonzero(joint.mass.any(axis=0)))
    pairs = [(median_time(lambda u=u: joint_step(joint, profiles, u, 10, 0.01), repeat=7,
                          number=5),
              median_time(lambda u=u: step(paper, profiles, u, 10, 0.01), repeat=7,
                          number=50))
             for u in (0.3, 1.0, 2.0, -1.5, -2.7, 2.9)]
    t_joint = statistics.median(p[0] for p in pairs)
    t_paper = statistics.median(p[1] for p in pairs)
    ratio = statistics.median(p[0] / p[1] for p in pairs)
    lines += [
        "## One joint-model stage at k = 10, office map", "",
        "The belief over (cell, accumulated heading error) after 9 tracked stages, bins of "
        "sigma/2; the baseline is one paper-model stage from the same start. Target: at most "
        "(bins holding mass) x one paper-model stage.", "",
        "| joint stage | paper stage | ratio | bins holding mass | ratio / bins |",
        "|---:|---:|---:|---:|---:|",
        f"| {t_joint * 1e3:.2f} ms | {t_paper * 1e6:.0f} us | {ratio:.1f} | {bins} "
        f"| {ratio / bins:.2f} |", "",
        "Planning time with each model, search by search, is in the next section.", ""]


def _timed_plan(w: World, settings: Settings) -> tuple[Plan, float]:
    """Plan unverified; the median seconds of three runs, or one run when it takes over 5 s.

    ``blindloc plan MAP --verify 0`` with the settings: the planning alone, which is what
    the two models' costs differ in (a world without a cache, so each run plans afresh).
    """
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        result = w.plan(settings, verify=0)
        times.append(time.perf_counter() - t0)
        if times[-1] > 5:
            break   # one run of a long plan is enough: its noise is small
    return result, statistics.median(times)


def _same_searches(cells: Cells, profiles: Profiles, geometry: Geometry, count: int) -> float:
    """Seconds for the paper model to run auto's first ``count`` searches, however they end.

    As in :func:`blindloc.planning.plan`: the all-pairs distances once, then each search from
    the prior and the replay of its plan. The median of three runs, or one over 5 s.
    """
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        planner = _Planner(cells, profiles, geometry, Settings(model="paper"))
        planner.prepare_beam()
        p0 = uniform_prior(cells)
        for who, search in auto_searches(planner)[:count]:
            _outcome(planner, p0, search(who, who.start(p0), None, None))
        times.append(time.perf_counter() - t0)
        if times[-1] > 5:
            break
    return statistics.median(times)


def bench_planning(lines: list[str]) -> None:
    rows, auto_rows = [], []
    ratios: list[float] = []
    auto_ratios: list[float] = []
    same_ratios: list[float] = []
    for name in MAPS:
        w = world(name, cache=False)
        cells, profiles, geometry = w.cells, w.profiles, w.geometry
        w.physics  # noqa: B018 - World.plan reads it: built before the timing
        # The searches the joint model's auto runs: greedy, then each next one while the
        # joint plan so far does not localize.
        count, running = 0, True
        for search in ("greedy", "beam", "rooms"):
            (p, t_p), (j, t_j) = (_timed_plan(w, Settings(model=model, search=search))
                                  for model in ("paper", "joint"))
            if running:
                count += 1
                running = not j.localized
            n_p, n_j = len(p.steps), len(j.steps)
            ratios.append(t_j / t_p)
            per_stage = (t_j / max(n_j, 1)) / (t_p / max(n_p, 1))
            rows.append(f"| {name} | {search} | {n_p} | {t_p:.2f} s | {n_j} | {t_j:.2f} s "
                        f"| {t_j / t_p:.1f} | {per_stage:.1f} |")
        same = _same_searches(cells, profiles, geometry, count + running)
        cols = []
        for model in ("paper", "joint"):
            result, seconds = _timed_plan(w, Settings(model=model))
            out = w.simulate(result, TRIALS, 1)
            cols.append(f"{len(result.steps)} | {result.probability:.4f} | "
                        f"{out.success:.4f} | {seconds:.2f} s")
            auto_ratios.append(seconds)
        auto_rows.append(f"| {name} | {cols[0]} | {cols[1]} "
                         f"| {auto_ratios[-1] / auto_ratios[-2]:.1f} "
                         f"| {auto_ratios[-1] / same:.1f} |")
        same_ratios.append(auto_ratios[-1] / same)
    auto = [b / a for a, b in zip(auto_ratios[::2], auto_ratios[1::2], strict=True)]
    lines += [
        "## Planning time: joint model against paper model, search by search", "",
        "Each shipped map planned with the default settings (delta = 0.05), unverified "
        "(`blindloc plan MAP --model MODEL --search SEARCH --verify 0`; the ROS map with "
        "`-r 0.105`), one worker, "
        "profiles and paths built beforehand (the beam's all-pairs distances are counted); "
        "the median of three runs, or one run when it takes over 5 s. Both models run the "
        "same search, so the ratio is the cost of the model. A search stops when its plan "
        "localizes in its own model, so the two can plan different numbers of stages: the "
        "paper model, which overpredicts, can stop early where the joint model keeps "
        "searching. The last column divides that out. Target: at most 5x.", "",
        "| map | search | paper: stages | seconds | joint: stages | seconds | ratio "
        "| ratio per stage |",
        "|---|---|---:|---:|---:|---:|---:|---:|", *rows, "",
        f"Median ratio {statistics.median(ratios):.1f}, largest {max(ratios):.1f}.", "",
        "## The default planner with each model", "",
        "`blindloc plan MAP --model MODEL --verify 0` (`--search auto`: greedy, then the "
        "beam, rooms and wider greedy searches while the plan does not localize; unverified, "
        "so that the time is the planning's), timed as above, and each plan run "
        f"{TRIALS:,} times with one accumulated heading error (`blindloc simulate PLAN --map "
        f"MAP --trials {TRIALS} --seed 1`). auto stops at the "
        "first plan that localizes in its own model, so the two models can run different "
        "searches: where the paper model's prediction clears 1 - delta but its plan does not "
        "in simulation, it stops there, and the joint model, which predicts that plan "
        "honestly, goes on to a search that succeeds. The ratio then compares a plan that "
        "works with one that does not. The last column compares the same work: the joint "
        "model's auto against the paper model running, as auto does, the searches the "
        "joint model's auto ran.", "",
        "| map | paper: stages | predicted | simulated | seconds | joint: stages | predicted "
        "| simulated | seconds | ratio | ratio, same searches |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|", *auto_rows, "",
        f"Median ratio {statistics.median(auto):.1f}, largest {max(auto):.1f}; for the same "
        f"searches median {statistics.median(same_ratios):.1f}, largest "
        f"{max(same_ratios):.1f}.", ""]


def bench_simulate(lines: list[str]) -> None:
    cspace, cells = build(0.05)
    headings = list(np.random.default_rng(0).uniform(-np.pi, np.pi, 40))
    target = (float(cells.mid[0, 0]), float(cells.mid[0, 1]))
    whole = median_time(lambda: simulate(cspace, headings, 0.01, target, 0.05,
                                         trials=10_000, seed=1), repeat=3)
    # The reference: one Geometry.shoot (shapely containment + numpy ray cast) per drive.
    geo = Geometry(cspace, path_graph(cspace))
    sim = Simulator(cspace)
    rng = np.random.default_rng(2)
    q, edge = sim.uniform_starts(500, rng)
    u = rng.uniform(-np.pi, np.pi, 500)
    ref = median_time(lambda: [geo.shoot(p, float(h)) for p, h in zip(q, u, strict=True)],
                      repeat=3) / 500
    fast = median_time(lambda: sim.drive(q.copy(), edge.copy(), u), repeat=15) / 500
    lines += [
        "## Simulation: 10,000 robots through a 40-stage plan, office map", "",
        f"{len(cspace.edges()[0])} edges of C; random headings (seed 0), accumulated errors, "
        "sigma = 0.01 rad. The reference drive is `Geometry.shoot` (what the tests compare "
        "the kernel with), timed on 500 drives.", "",
        "| whole simulation | per drive | reference per drive | reference / fast |",
        "|---:|---:|---:|---:|",
        f"| {whole:.2f} s | {fast * 1e6:.1f} us | {ref * 1e6:.0f} us | {ref / fast:.0f}x |", ""]


def bench_scaling(lines: list[str]) -> None:
    rows = []
    for epsilon in (0.2, 0.1, 0.05, 0.025, 0.0125, 0.007):
        cspace, cells = build(epsilon)
        seconds = median_time(lambda c=cspace, s=cells: visibility_profiles(c, s),
                              repeat=3 if epsilon >= 0.025 else 1)
        tracemalloc.start()
        profiles = visibility_profiles(cspace, cells)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        t = len(profiles.lo)
        rows.append(f"| {epsilon} | {len(cells)} | {len(cspace.vertices)} | {t} "
                    f"| {seconds:.2f} s | {seconds / t * 1e9:.0f} ns "
                    f"| {peak / 2**20:.0f} MiB | {peak / t:.0f} B |")
    lines += [
        "## Scaling: visibility preprocessing on the office map as epsilon shrinks", "",
        "Peak memory is what tracemalloc saw numpy allocate during the construction "
        "(the arrays kept plus temporaries).", "",
        "| epsilon (m) | cells | vertices of C | breakpoints | time | time per breakpoint "
        "| peak memory | memory per breakpoint |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|", *rows, "",
        "Time and memory per breakpoint stay flat or fall as the map grows, so both grow no "
        "faster than the number of breakpoints.", ""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, help="write the Markdown report here")
    parser.add_argument("--sample", type=int, default=12,
                        help="source cells the literal reference is timed on")
    args = parser.parse_args()
    started = time.perf_counter()
    lines = ["# blindloc benchmarks", "",
             f"Generated by `make bench` on {time.strftime('%Y-%m-%d')}. Machine: {machine()}.",
             "Each ratio compares two measurements made in the same run.", ""]
    bench_visibility(lines, args.sample)
    bench_step(lines)
    bench_joint(lines)
    bench_planning(lines)
    bench_simulate(lines)
    bench_drive(lines)
    bench_scaling(lines)
    bench_visibility_scale(lines)
    bench_plan_phases(lines)
    bench_plan_scaling(lines)
    bench_online(lines)
    lines.append(f"Total benchmark time: {time.perf_counter() - started:.0f} s.")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
