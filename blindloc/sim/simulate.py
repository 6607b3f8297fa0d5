"""Monte Carlo check of a plan against the physics the model stands for.

Each trial is a robot somewhere on the boundary of C. At stage k it adds r_k ~ N(0, sigma^2)
to the heading error it carries, E_k = r_1 + ... + r_k, turns to ``u_k + E_k`` and drives
until it meets a wall, or stays if that heading points into its own wall; a stage that
carries a distance stops sooner where the clock says so (:class:`Stopping`). With
``independent=True`` the error is drawn afresh from N(0, k sigma^2) every stage instead: the
assumption the seed's belief update makes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray

from blindloc._kernels import drive
from blindloc.errors import InputError
from blindloc.geometry._edgegrid import drive_indexed, edge_grid
from blindloc.geometry.cspace import CSpace
from blindloc.sim.pool import ordered, processes

#: A robot this close (metres) to a vertex stands in that corner, on both of its walls.
CORNER = 1e-7

#: Slack (metres) on the success radius: a robot in the corner at a target cell's end is in
#: the cell, though rounding may put it a hair further than epsilon from the midpoint.
SLACK = 1e-9

#: Most trials, and most trials x stages (each draws one normal: 8 bytes kept per draw).
MAX_TRIALS = 10_000_000
MAX_DRAWS = 200_000_000

#: Robots per block of a simulation: each block draws from a random stream of its own.
BLOCK = 20_000

#: Trials driven per kernel call (bounds memory; the result does not depend on it).
CHUNK = 4096


@dataclass(frozen=True)
class Stopping:
    """Where a drive that the clock stops ends: the speed error and the stop's timing.

    A drive commanded to stop after ``D`` metres runs ``D / speed`` seconds (plus the
    latency, which the driver waits out) at a pace off by ``1 + speed_sigma * eta``, and its
    stop comes ``spread / speed`` seconds early or late: it covers ``(D + spread * z) / (1 +
    speed_sigma * eta)`` metres, eta and z standard normals of that drive. A wall in the
    way ends it sooner, at the bump.

    Attributes
    ----------
    speed_sigma : float
        Std. dev. of a drive's speed error, a fraction of its duration (a robot profile's
        ``speed_sigma``).
    spread : float
        Std. dev. of where the stop falls, metres: the latency's std. dev. times the speed.
    speed_sd : float
        Std. dev. of the robot's own speed factor, as far as it is known: every stopped drive
        of a run goes ``1 + b`` times as far, one ``b ~ N(0, speed_sd^2)`` per robot. 0 for
        a robot that drives at the model's speed (a plan's); the closed loop's estimate of
        a speed it learnt leaves a spread (:mod:`~blindloc.planning.onward`).
    """

    # The nominal robot profile's: speed_sigma, and latency_sigma (0.05 s) x drive_speed.
    speed_sigma: float = 0.03
    spread: float = 0.01
    speed_sd: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_sigma) and 0 <= self.speed_sigma <= 0.5):
            raise InputError(f"the speed error must be a fraction in 0..0.5, got "
                             f"{self.speed_sigma:g}")
        if not (math.isfinite(self.spread) and 0 <= self.spread <= 1):
            raise InputError(f"the stop's spread must lie in 0..1 m, got {self.spread:g}")
        if not (math.isfinite(self.speed_sd) and 0 <= self.speed_sd <= 0.5):
            raise InputError(f"the speed factor's spread must be a fraction in 0..0.5, got "
                             f"{self.speed_sd:g}")

    def travel(self, distance: float, rng: np.random.Generator, n: int
               ) -> NDArray[np.float64]:
        """Draw how far ``n`` drives commanded to stop after ``distance`` metres go."""
        eta, z = rng.standard_normal(n), rng.standard_normal(n)
        # The emulator's floor on the pace: a drive at a fifth of its speed is a stall.
        pace = np.maximum(1 + self.speed_sigma * eta, 0.2)
        return np.asarray(np.maximum(distance + self.spread * z, 0.0) / pace)

    def factors(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        """Draw ``n`` robots' speed factors ``1 + b`` (all 1, nothing drawn, at speed_sd 0)."""
        if self.speed_sd == 0:
            return np.ones(n)
        # As the pace's floor: a robot at a fifth of the model's speed is stalled.
        return np.maximum(1 + self.speed_sd * rng.standard_normal(n), 0.2)


@dataclass(frozen=True)
class Outcome:
    """What a simulated run of a plan gave.

    Attributes
    ----------
    trials, seed : int
        Number of simulated robots and the random seed.
    final : ndarray of shape (trials, 2)
        Where each robot ended, metres.
    distance : ndarray of shape (trials,)
        Distance from each final point to the target point, metres.
    success : float
        Fraction of trials that ended within ``radius`` of the target.
    ci95 : tuple of float
        Wilson 95% interval of the success rate.
    stuck : ndarray of shape (stages,)
        Per stage, the fraction of trials whose drive did not leave its wall.
    paths : ndarray of shape (kept, stages + 1, 2)
        The positions of the first ``kept`` trials after every stage (for figures).
    """

    trials: int
    seed: int
    final: NDArray[np.float64] = field(repr=False)
    distance: NDArray[np.float64] = field(repr=False)
    success: float
    ci95: tuple[float, float]
    stuck: NDArray[np.float64] = field(repr=False)
    paths: NDArray[np.float64] = field(repr=False)

    @property
    def half_width(self) -> float:
        """Half the width of the 95% interval."""
        return (self.ci95[1] - self.ci95[0]) / 2


def wilson(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Return the Wilson score interval of a binomial proportion (95% by default)."""
    if trials <= 0:
        raise InputError("the number of trials must be >= 1")
    p = successes / trials
    shrink = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / shrink
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / shrink
    return max(0.0, centre - half), min(1.0, centre + half)


class Simulator:
    """The boundary of C prepared for many drives (edge arrays, neighbours, a grid of them).

    ``cell`` is the side of the grid's cells in metres (default: see
    :func:`blindloc.geometry._edgegrid.edge_grid`); it changes the speed of a drive, not its result.
    A start point outside C but within ``snap`` metres of its boundary starts on it: a
    point on the boundary of another C of the same map (the model's chords) is one here.
    """

    def __init__(self, cspace: CSpace, cell: float | None = None, snap: float = 1e-6) -> None:
        self.snap = max(snap, 1e-6)
        a, b, ring = cspace.edges()
        self.a = np.ascontiguousarray(a)
        self.e = np.ascontiguousarray(b - a)
        idx = np.arange(len(a))
        first = np.r_[0, np.cumsum([len(r) for r in cspace.rings])]
        start = first[ring]
        size = first[ring + 1] - start
        self.next = start + (idx - start + 1) % size
        self.prev = start + (idx - start - 1) % size
        self.length = np.hypot(self.e[:, 0], self.e[:, 1])
        self.polygon = cspace.polygon()
        self.grid = edge_grid(self.a, self.e, cell)

    def uniform_starts(self, n: int, rng: np.random.Generator
                       ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Return ``n`` points drawn uniformly along the boundary, and their edges."""
        cum = np.cumsum(self.length)
        where = rng.random(n) * cum[-1]
        edge = np.minimum(np.searchsorted(cum, where, side="right"), len(cum) - 1)
        t = (where - (cum[edge] - self.length[edge])) / self.length[edge]
        return self.a[edge] + np.clip(t, 0, 1)[:, None] * self.e[edge], edge.astype(np.int64)

    def area_starts(self, n: int, rng: np.random.Generator,
                    region: shapely.Geometry | None = None
                    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Return ``n`` points drawn uniformly by area in C (within ``region``), edges -1."""
        where = self.polygon if region is None else shapely.intersection(self.polygon, region)
        if where.is_empty or where.area <= 0:
            raise InputError("the start region holds no part of the configuration space")
        x0, y0, x1, y1 = where.bounds
        out = np.empty((0, 2))
        shapely.prepare(where)
        while len(out) < n:
            # Rejection from the bounding box: at least a few percent of draws land inside.
            want = max(2 * (n - len(out)), 1024)
            pts = np.column_stack([x0 + (x1 - x0) * rng.random(want),
                                   y0 + (y1 - y0) * rng.random(want)])
            out = np.concatenate([out, pts[shapely.contains_xy(where, pts[:, 0], pts[:, 1])]])
        return np.ascontiguousarray(out[:n]), np.full(n, -1, dtype=np.int64)

    def locate(self, point: tuple[float, float]) -> tuple[NDArray[np.float64], int]:
        """Place a start point: on its wall (snapped, with the edge) or inside C (edge -1).

        A point within 1 um of the boundary is on it: a typed coordinate rounded a hair
        outside C must not cost the robot its first drive. So is a point outside C within
        ``snap`` of it. Any other point outside C is refused.
        """
        q = np.asarray(point, dtype=np.float64)
        rel = q - self.a
        t = np.clip(np.einsum("ij,ij->i", rel, self.e) / self.length**2, 0, 1)
        foot = self.a + t[:, None] * self.e
        gap = np.hypot(*(foot - q).T)
        edge = int(np.argmin(gap))
        inside = bool(self.polygon.contains(shapely.Point(q)))
        if gap[edge] <= 1e-6 or (not inside and gap[edge] <= self.snap):
            return np.asarray(foot[edge], dtype=np.float64), edge
        if not inside:
            raise InputError(f"the start point ({q[0]:g}, {q[1]:g}) lies outside the free "
                             f"space of the robot's centre (the configuration space)")
        return q, -1

    def place(self, points: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Put points of another C of the map's boundary (the model's) on this one's.

        Each goes to the foot of the nearest edge, 512 points at a time.
        """
        q = np.empty_like(points, dtype=np.float64)
        edge = np.empty(len(points), dtype=np.int64)
        for lo in range(0, len(points), 512):
            p = points[lo:lo + 512, None, :]
            t = np.clip(np.einsum("pek,ek->pe", p - self.a, self.e) / self.length**2, 0, 1)
            foot = self.a + t[..., None] * self.e
            best = np.argmin(np.hypot(*np.moveaxis(foot - p, -1, 0)), axis=1)
            q[lo:lo + 512] = foot[np.arange(len(best)), best]
            edge[lo:lo + 512] = best
        return q, edge

    def drive(self, q: NDArray[np.float64], edge: NDArray[np.int64],
              heading: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Drive robots at ``q`` (on edges ``edge``) along ``heading``, in place; who moved."""
        g = self.grid
        return np.asarray(drive_indexed(q, edge, heading, self.a, self.e, self.prev, self.next,
                                        CORNER, g.origin[0], g.origin[1], g.cell, g.nx, g.ny,
                                        g.start, g.items, g.angle, g.order, g.slack),
                          dtype=bool)

    def drive_every_edge(self, q: NDArray[np.float64], edge: NDArray[np.int64],
                         heading: NDArray[np.float64]) -> NDArray[np.bool_]:
        """:meth:`drive` testing every edge of C, without the grid: the reference."""
        return np.asarray(drive(q, edge, heading, self.a, self.e, self.prev, self.next,
                                CORNER), dtype=bool)


def drive_stage(sim: Simulator, q: NDArray[np.float64], edge: NDArray[np.int64],
                heading: NDArray[np.float64], travel: NDArray[np.float64] | None = None) -> int:
    """Drive robots one stage, in place, :data:`CHUNK` at a time; return how many moved.

    ``travel`` (metres, per robot): a drive the clock stops after that far, unless the
    bump comes first; it ends inside C (edge -1). None: every drive ends at the bump.
    """
    moved = 0
    for lo in range(0, len(q), CHUNK):
        hi = min(lo + CHUNK, len(q))
        qc, ec, h = q[lo:hi].copy(), edge[lo:hi].copy(), heading[lo:hi]
        moved += int(sim.drive(qc, ec, h).sum())
        if travel is not None:
            want = travel[lo:hi]
            short = np.hypot(*(qc - q[lo:hi]).T) > want
            qc[short] = q[lo:hi][short] + want[short, None] * np.column_stack(
                [np.cos(h[short]), np.sin(h[short])])
            ec[short] = -1
        q[lo:hi], edge[lo:hi] = qc, ec
    return moved


def turns(headings: Sequence[float] | NDArray[np.float64],
          initial: float = 0.0) -> NDArray[np.float64]:
    """Return the turns a plan commands, radians in (-pi, pi].

    Each heading is turned to from the previous one the shorter way, the first from the
    ``initial`` heading (as the planner writes a plan's ``turn`` fields).
    """
    d = np.diff(np.r_[initial, np.asarray(headings, dtype=np.float64)])
    r = np.remainder(d, 2 * math.pi)
    return np.asarray(np.where(r > math.pi, r - 2 * math.pi, r), dtype=np.float64)


def simulate(cspace: CSpace, headings: Sequence[float], sigma: float, target: tuple[float, float],
             radius: float, trials: int = 10_000, seed: int = 1,
             start: tuple[float, float] | Literal["anywhere"] | None = None,
             independent: bool = False, keep: int = 0,
             progress: Callable[[int, int], None] | None = None,
             initial_sigma: float = 0.0, bias: float = 0.0, bias_sigma: float = 0.0,
             turned: Sequence[float] | None = None, snap: float = 1e-6,
             distances: Sequence[float | None] | None = None,
             stopping: Stopping | None = None, jobs: int = 1) -> Outcome:
    """Run a plan ``trials`` times with random starts and heading errors.

    The robots run in blocks of :data:`BLOCK`, block 0 drawn from ``seed`` and block ``b``
    from ``[seed, b]``, so the outcome is the same whatever ``jobs``.

    Parameters
    ----------
    cspace : CSpace
        The configuration space the robot's centre moves in.
    headings : sequence of float
        The plan's commanded absolute headings, radians.
    sigma : float
        Per-stage heading error standard deviation, radians.
    target : tuple of float
        The point the plan means to bring the robot to, metres.
    radius : float
        A trial succeeds when it ends within this distance of ``target`` (metres).
    trials, seed : int
        How many robots; the seed of the random numbers (the outcome depends on nothing else).
    start : tuple of float or "anywhere", optional
        Start every robot here instead of uniformly along the boundary; "anywhere":
        uniformly by area in C.
    independent : bool
        Draw each stage's error afresh from N(0, k sigma^2) instead of accumulating it.
    keep : int
        Record the positions after every stage of this many trials.
    progress : callable, optional
        Called as ``progress(stages_done, stages)`` after each stage.
    initial_sigma : float
        Std. dev. of the initial heading error, radians: each robot starts facing the
        initial heading plus N(0, initial_sigma^2), and keeps that error.
    bias : float
        Spin-rate bias: every turn is ``1 + bias`` times the commanded one, so after
        stage k the heading is off by ``bias`` times the turns so far.
    bias_sigma : float
        Std. dev. of a spin-rate bias drawn for each robot and added to ``bias``.
    turned : sequence of float, optional
        The commanded turns, radians (the plan's ``turn`` fields); by default
        :func:`turns` of the headings from heading 0.
    snap : float
        A ``start`` point outside ``cspace`` but this close to it (metres) starts on it.
    distances : sequence of float or None, optional
        Per stage, the distance (metres) after which the clock stops the drive, or None: it
        drives to the bump (the default for every stage).
    stopping : Stopping, optional
        How far a stopped drive goes (default :class:`Stopping`'s).
    jobs : int
        Worker processes for the blocks (0: the machine's cores).

    Returns
    -------
    Outcome
        Final points, success rate with its interval, per-stage stuck fractions.
    """
    if not 1 <= trials <= MAX_TRIALS:
        raise InputError(f"--trials must lie in 1..{MAX_TRIALS:,}, got {trials}")
    if trials * max(len(headings), 1) > MAX_DRAWS:
        raise InputError(f"{trials:,} trials of {len(headings)} stages need more than "
                         f"{MAX_DRAWS:,} random draws; use fewer trials")
    if seed < 0:
        raise InputError(f"--seed must be >= 0, got {seed}")
    if keep < 0:
        raise InputError(f"the number of recorded paths must be >= 0, got {keep}")
    if not (math.isfinite(sigma) and sigma >= 0):
        raise InputError(f"sigma must be a finite number >= 0 (radians), got {sigma}")
    if not (math.isfinite(radius) and radius > 0):
        raise InputError(f"the success radius must be > 0 metres, got {radius}")
    if not (math.isfinite(bias) and bias > -1):
        raise InputError(f"the spin-rate bias must be a number > -1, got {bias:g}")
    if not (math.isfinite(bias_sigma) and bias_sigma >= 0):
        raise InputError(f"the spin-rate bias sigma must be >= 0, got {bias_sigma:g}")
    k = len(headings)
    stops = [None] * k if distances is None else list(distances)
    if len(stops) != k or any(d is not None and not (math.isfinite(d) and d > 0)
                              for d in stops):
        raise InputError(f"need one distance (> 0 metres) or None per stage, got {stops}"[:200])
    if not (math.isfinite(initial_sigma) and initial_sigma >= 0):
        raise InputError(f"the initial heading sigma must be >= 0 radians, got {initial_sigma}")
    sim = Simulator(cspace, snap=snap)
    u = np.asarray(headings, dtype=np.float64)
    spins = turns(u) if turned is None else np.asarray(turned, dtype=np.float64)
    if spins.shape != u.shape:
        raise InputError(f"{len(spins)} turns for {k} headings")
    at = None if start is None or isinstance(start, str) else sim.locate(start)
    sizes = [min(BLOCK, trials - first) for first in range(0, trials, BLOCK)]
    stopping = stopping or Stopping()
    serial = processes(jobs) == 1 or len(sizes) == 1

    def block(b: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        # Block 0 draws from the seed alone: up to BLOCK robots, a run is what it always was.
        rng = np.random.default_rng(seed if b == 0 else [seed, b])
        n = sizes[b]
        if at is not None:
            q, edge = np.tile(at[0], (n, 1)), np.full(n, at[1], dtype=np.int64)
        else:
            q, edge = sim.uniform_starts(n, rng) if start is None else sim.area_starts(n, rng)
        r = rng.standard_normal((n, k)) * sigma
        error = r * np.sqrt(np.arange(1, k + 1)) if independent else np.cumsum(r, axis=1)
        if initial_sigma > 0:
            # Drawn after the stages' errors, so a plan's other draws do not change with it.
            error += rng.standard_normal((n, 1)) * initial_sigma
        if bias != 0 or bias_sigma > 0:
            # Drawn last, so that a plan's other draws do not change with it.
            rate = bias + (rng.standard_normal((n, 1)) * bias_sigma if bias_sigma > 0 else 0)
            error = error + rate * np.cumsum(spins)
        # Drawn last, so that a plan's other draws do not change with them.
        travel = {stage: stopping.travel(d, rng, n) for stage, d in enumerate(stops)
                  if d is not None}
        if travel:
            factor = stopping.factors(rng, n)
            travel = {stage: t * factor for stage, t in travel.items()}
        kept = max(0, min(n, keep - b * BLOCK))
        paths = np.empty((kept, k + 1, 2))
        paths[:, 0] = q[:kept]
        moved = np.empty(k)
        for stage in range(k):
            moved[stage] = drive_stage(sim, q, edge, u[stage] + error[:, stage],
                                       travel.get(stage))
            paths[:, stage + 1] = q[:kept]
            if progress is not None and serial:
                progress(b * k + stage + 1, len(sizes) * k)
        return q, moved, paths

    def finished(b: int) -> None:
        if progress is not None and not serial:
            progress((b + 1) * k, len(sizes) * k)

    parts = ordered(block, range(len(sizes)), 1 if serial else jobs, finished)
    q = np.concatenate([part[0] for part in parts])
    stuck = 1 - np.sum([part[1] for part in parts], axis=0) / trials
    paths = np.concatenate([part[2] for part in parts])
    distance = np.hypot(*(q - np.asarray(target)).T)
    wins = int(np.count_nonzero(distance <= radius + SLACK))
    return Outcome(trials=trials, seed=seed, final=q, distance=distance, success=wins / trials,
                   ci95=wilson(wins, trials), stuck=stuck, paths=paths)
