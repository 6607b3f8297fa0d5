"""Closing the loop: choose each drive from the belief that the clock has sharpened.

An open-loop plan fixes every heading before the robot moves. With the clock each drive's
duration narrows the belief, so the next heading can be chosen for the robot it now
describes (:mod:`~blindloc.planning.lookahead`). The loop stops when the peak reaches
``1 - delta``, and it knows when it is lost: a drive whose duration the model explains far
worse than a duration drawn at random (a kidnapped robot, a moved chair, a wrong map, an
error beyond the model) stops it, or starts it again (:class:`Localizer`).
:func:`simulate_online` runs that policy on simulated robots of the physics, with the errors
a real robot has: a start anywhere, an initial heading known roughly, a spin rate and a drive
speed off by a bias, a kidnapping.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.clock import DriveClock
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.cspace import CSpace
from blindloc.geometry.visibility import Profiles
from blindloc.planning.localizer import Localizer
from blindloc.planning.lookahead import (
    LOOKAHEAD_FLOOR,
    Policy,
    choose,
    lookahead,
    outcomes,
)
from blindloc.planning.onward import Onward, commands, onward
from blindloc.planning.outcome import OnlineOutcome
from blindloc.planning.rates import RatePrior
from blindloc.planning.settings import Plan
from blindloc.sim.simulate import Simulator, Stopping, drive_stage

__all__ = ["LOOKAHEAD_FLOOR", "Localizer", "OnlineOutcome", "Policy", "RatePrior",
           "RobotErrors", "choose", "first_heading", "lookahead", "outcomes",
           "simulate_online"]

@dataclass(frozen=True)
class RobotErrors:
    """The errors of the simulated robots beyond the per-stage heading noise.

    Attributes
    ----------
    start : "boundary", "anywhere" or (x, y)
        Where each robot is put down: uniformly along the walls, uniformly by area, or at
        one point (metres).
    initial_heading : float
        The heading it is meant to face, radians.
    initial_sigma : float
        Std. dev. of how far off it faces, radians.
    bias : (float, float)
        Its spin-rate bias B is drawn uniformly in this range (equal ends: that bias): every
        turn is 1 + B times the commanded one.
    speed_bias : (float, float)
        Its speed bias S likewise: every drive's true speed is 1 + S times the model's.
    kidnap : int or None
        After this stage it is carried to a point on the walls at least ``kidnap_m`` away.
    kidnap_m : float
        How far, metres.
    latency : (float, float) or None
        Its true mean start-and-stop latency is drawn uniformly in this range, seconds
        (None: the clock's); each drive's jitter stays the clock's.
    """

    start: Literal["boundary", "anywhere"] | tuple[float, float] = "boundary"
    initial_heading: float = 0.0
    initial_sigma: float = 0.0
    bias: tuple[float, float] = (0.0, 0.0)
    speed_bias: tuple[float, float] = (0.0, 0.0)
    kidnap: int | None = None
    kidnap_m: float = 2.0
    latency: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("bias", "speed_bias"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and -0.5 <= lo <= hi <= 0.5):
                raise InputError(f"the {name.replace('_', ' ')} must be a range within "
                                 f"-0.5..0.5, got {lo:g}..{hi:g}")
        if self.latency is not None:
            lo, hi = self.latency
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi <= 10):
                raise InputError(f"the latency must be a range within 0..10 s, got "
                                 f"{lo:g}..{hi:g}")


def simulate_online(physics: CSpace, cells: Cells, profiles: Profiles, sigma: float,
                    clock: DriveClock, policy: Policy, trials: int = 200, seed: int = 1,
                    progress: Callable[[int, int], None] | None = None,
                    log: Callable[[int, dict[str, float | int]], None] | None = None,
                    errors: RobotErrors | None = None,
                    rates: RatePrior | None = None,
                    goal: tuple[tuple[float, float], Callable[[Onward], Plan]] | None = None,
                    jobs: int = 1, scheduler: str | Any | None = None,
                    first: float | None = None) -> OnlineOutcome:
    """Localize simulated robots with the closed-loop policy.

    Each robot starts uniformly along the boundary of ``physics`` (or as ``errors`` says)
    facing the initial heading; at each stage it turns from its last heading to the
    policy's, 1 + B times as far, adds N(0, sigma^2) to its heading, drives to the wall,
    and its drive is timed by ``clock`` at 1 + S times the model's speed. Its belief is a
    joint belief over ``cells`` updated with the duration.

    Every robot draws from random streams of its own (seeded by ``seed`` and its index),
    and the robots' starts from ``seed``: a robot's outcome depends on neither how many
    processes run them nor in which order.

    Parameters
    ----------
    log : callable, optional
        ``log(robot, row)`` after each stage: the heading, the duration, the peak and
        its cell; robot by robot, in their order.
    errors : RobotErrors, optional
        The robots' errors beyond the heading noise (default: none).
    rates : RatePrior, optional
        What each robot knows of its spin-rate and speed biases (default: that both are
        0); with a spread it estimates them as it localizes.
    goal : (point, planner), optional
        A robot that localizes then drives on to the point: ``planner(onward(robot))`` is
        its goal's plan (:mod:`~blindloc.planning.onward`), commanded as
        :func:`~blindloc.planning.onward.commands` says, each stopped drive timed for the
        model's speed and latency and run at the robot's own.
    jobs : int
        Processes that run the robots (0: one per core). The map's arrays go to each
        process once; with a goal the robots run here, as its planner is not shipped.
    scheduler : str or distributed.Client, optional
        Run the robots on this Dask cluster instead (:mod:`~blindloc.planning.cluster`);
        not with a goal.
    first : float, optional
        The heading every robot starts with, as :func:`first_heading` gives it for these
        arguments (default: computed here).
    """
    if trials < 1 or seed < 0:
        raise InputError(f"needs trials >= 1 and a seed >= 0, got {trials} and {seed}")
    if jobs < 0:
        raise InputError(f"jobs must be >= 0 (0: the machine's cores), got {jobs}")
    e = errors or RobotErrors()
    rng = np.random.default_rng(seed)
    sim = Simulator(physics)
    if isinstance(e.start, tuple):
        q0, edge0 = sim.locate(e.start)
        starts, edges = np.tile(q0, (trials, 1)), np.full(trials, edge0, dtype=np.int64)
        begin: Literal["boundary", "anywhere"] = "boundary" if edge0 >= 0 else "anywhere"
    elif e.start == "anywhere":
        starts, edges = sim.area_starts(trials, rng)
        begin = "anywhere"
    else:
        starts, edges = sim.uniform_starts(trials, rng)
        begin = "boundary"
    run = _Run(physics, cells, profiles, sigma, clock, policy, seed, e, rates, begin,
               starts, edges)
    # Every robot's first choice is made from the same prior: once.
    if first is None:
        first = first_heading(cells, profiles, sigma, clock, policy, seed, begin,
                              e.initial_sigma, e.initial_heading, rates)
    run = replace(run, first=first)
    jobs = min(jobs or (os.cpu_count() or 1), trials) if goal is None else 1
    done: list[_Robot] = []
    if scheduler is not None:
        if goal is not None:
            raise InputError("robots that drive on to a goal run in one process, not on a "
                             "cluster: its planner is not shipped")
        from blindloc.planning.cluster import on_cluster

        def take(robot: _Robot) -> None:
            done.append(robot)
            _report(robot, len(done), trials, progress, log)

        on_cluster(run, trials, scheduler, take)
    elif jobs > 1:
        with ProcessPoolExecutor(jobs, initializer=_init_worker, initargs=(run,)) as pool:
            # Robots in chunks, so that a slow one does not hold its neighbours back;
            # results are taken in the robots' order.
            for robot in pool.map(_worker_robot, range(trials), chunksize=1):
                done.append(robot)
                _report(robot, len(done), trials, progress, log)
    else:
        for r in range(trials):
            done.append(run.robot(r, goal))
            _report(done[-1], r + 1, trials, progress, log)
    return OnlineOutcome(np.array([d.stages for d in done], np.int64),
                         np.array([d.localized for d in done], bool),
                         np.array([d.success for d in done], bool), trials, seed,
                         np.array([d.final for d in done], np.float64).reshape(trials, 2),
                         np.array([d.lost for d in done], bool),
                         np.array([d.restarts for d in done], np.int64),
                         np.array([d.spin for d in done], np.float64).reshape(trials, 3),
                         np.array([d.speed for d in done], np.float64).reshape(trials, 3),
                         np.array([d.kidnapped for d in done], bool),
                         np.array([d.reached for d in done], bool),
                         np.array([d.onward for d in done], np.int64),
                         np.array([d.thinking for d in done], np.float64).reshape(trials, 2),
                         np.array([d.decisions for d in done], np.int64))


def first_heading(cells: Cells, profiles: Profiles, sigma: float, clock: DriveClock,
                  policy: Policy, seed: int, start: Literal["boundary", "anywhere"],
                  initial_sigma: float = 0.0, initial_heading: float = 0.0,
                  rates: RatePrior | None = None) -> float:
    """Return the heading the closed loop's first drive takes, before anything is measured.

    The lookahead from the prior (along the walls, or anywhere), its draws seeded by
    ``seed``: what :func:`simulate_online` gives every robot of a run with that seed, and
    what a robot's loop (``localize``) takes with seed 1.
    """
    return Localizer(cells, profiles, sigma, clock, policy, np.random.default_rng(seed),
                     None, start=start, initial_sigma=initial_sigma,
                     initial_heading=initial_heading, rates=rates).next_heading()


@dataclass(frozen=True)
class _Robot:
    """One simulated robot's outcome, and its log's rows."""

    index: int
    stages: int
    localized: bool
    success: bool
    final: tuple[float, float]
    lost: bool
    restarts: int
    spin: tuple[float, float, float]
    speed: tuple[float, float, float]
    kidnapped: bool
    reached: bool
    onward: int
    rows: list[dict[str, float | int]]
    thinking: tuple[float, float] = (0.0, 0.0)
    decisions: int = 0


def _report(robot: _Robot, done: int, trials: int,
            progress: Callable[[int, int], None] | None,
            log: Callable[[int, dict[str, float | int]], None] | None) -> None:
    if log is not None:
        for row in robot.rows:
            log(robot.index, row)
    if progress is not None:
        progress(done, trials)


@dataclass(frozen=True)
class _Run:
    """What every robot of one simulation shares: the map, the model, the starts."""

    physics: CSpace
    cells: Cells
    profiles: Profiles
    sigma: float
    clock: DriveClock
    policy: Policy
    seed: int
    errors: RobotErrors
    rates: RatePrior | None
    begin: Literal["boundary", "anywhere"]
    starts: NDArray[np.float64]
    edges: NDArray[np.int64]
    first: float | None = None

    def localizer(self, r: int) -> Localizer:
        e = self.errors
        return Localizer(self.cells, self.profiles, self.sigma, self.clock, self.policy,
                         np.random.default_rng([self.seed, r]), self.first, start=self.begin,
                         initial_sigma=e.initial_sigma, initial_heading=e.initial_heading,
                         rates=self.rates)

    def robot(self, r: int, goal: tuple[tuple[float, float], Callable[[Onward], Plan]]
              | None = None) -> _Robot:
        """Simulate robot ``r`` from its start, with its own random streams."""
        e, clock, sigma, cells = self.errors, self.clock, self.sigma, self.cells
        sim = Simulator(self.physics)
        # Streams of its own: its biases, its heading noise and durations, its goal's
        # drives; drawing one leaves the others as they were without it.
        own = np.random.default_rng([self.seed, r, 1])
        noise = np.random.default_rng([self.seed, r, 3])
        b, s = (float(own.uniform(*rng_range)) for rng_range in (e.bias, e.speed_bias))
        timer = replace(clock, speed=clock.speed * (1 + s)) if s else clock
        if e.latency is not None:
            timer = replace(timer, latency=float(own.uniform(*e.latency)))
        q, edge = self.starts[r:r + 1].copy(), self.edges[r:r + 1].copy()
        robot = self.localizer(r)
        theta = e.initial_heading + (e.initial_sigma * float(own.standard_normal())
                                     if e.initial_sigma else 0.0)
        rows: list[dict[str, float | int]] = []
        kidnapped = reached = False
        made = decisions = 0
        # CPU seconds: what a robot would pause for, whatever else this machine runs.
        deciding = updating = 0.0
        while not robot.done:
            t0 = time.process_time()
            u = robot.next_heading()
            t1 = time.process_time()
            deciding += t1 - t0 if robot.stage else 0.0
            decisions += 1 if robot.stage else 0
            theta += (1 + b) * robot.turn(u) + sigma * float(noise.standard_normal())
            before = q.copy()
            sim.drive(q, edge, np.array([theta]))
            seconds = float(timer.sample(np.array([float(np.hypot(*(q - before)[0]))]),
                                         noise)[0])
            t0 = time.process_time()
            robot.update(u, seconds)
            updating += time.process_time() - t0
            # Carried away between two stages: one that has just ended its loop stays.
            if e.kidnap is not None and robot.stage == e.kidnap and not robot.done:
                q, edge = _carried(sim, q, e.kidnap_m, own)
                kidnapped = True
            cell, mass = robot.peak
            rows.append({"stage": robot.stage, "heading": u, "duration": seconds,
                         "peak": mass, "cell": cell})
        final = q[0].copy()
        (m1, d1), (m2, d2) = robot.estimates()
        success = False
        if robot.localized:
            success = float(np.hypot(*(q[0] - cells.mid[robot.peak[0]]))) <= \
                cells.epsilon + 1e-9
            if goal is not None:
                point, planner = goal
                o = onward(robot)
                plan = planner(o)
                _drive_on(sim, q, edge, theta, commands(plan, o), b, s, sigma, clock, timer,
                          np.random.default_rng([self.seed, r, 2]))
                final, made = q[0].copy(), len(plan.steps)
                reached = float(np.hypot(*(q[0] - np.asarray(point)))) <= \
                    cells.epsilon + 1e-9
        return _Robot(r, robot.stage, robot.localized, success,
                      (float(final[0]), float(final[1])), not robot.consistent,
                      robot.restarts, (b, m1, d1), (s, m2, d2), kidnapped, reached, made,
                      rows, (deciding, updating), decisions)


#: This worker process's simulation (set by :func:`_init_worker`).
_WORKER: _Run | None = None


def _init_worker(run: _Run) -> None:
    global _WORKER
    _WORKER = run


def _worker_robot(r: int) -> _Robot:
    assert _WORKER is not None
    return _WORKER.robot(r)


def _drive_on(sim: Simulator, q: NDArray[np.float64], edge: NDArray[np.int64], theta: float,
              told: list[tuple[float, float | None]], spin: float, speed: float,
              sigma: float, clock: DriveClock, timer: DriveClock,
              rng: np.random.Generator) -> None:
    """Move a robot through commanded (turn, distance) stages, in place.

    It turns ``1 + spin`` times each turn, plus its heading noise; a stopped drive is
    timed for ``distance`` at the model's speed and latency, and the robot covers that
    time at its own (``1 + speed`` times as fast, its true latency ``timer.latency``).
    """
    stop = Stopping(timer.speed_sigma, timer.latency_sigma * clock.speed)
    for turn, distance in told:
        theta += (1 + spin) * turn + sigma * float(rng.standard_normal())
        travel = None
        if distance is not None:
            meant = max(distance + clock.speed * (clock.latency - timer.latency), 0.0)
            travel = stop.travel(meant * (1 + speed), rng, 1)
        drive_stage(sim, q, edge, np.array([theta]), travel)


def _carried(sim: Simulator, q: NDArray[np.float64], metres: float,
             rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Return a point on the walls at least ``metres`` from ``q`` (else the farthest of 64)."""
    points, edges = sim.uniform_starts(64, rng)
    gap = np.hypot(*(points - q[0]).T)
    far = np.flatnonzero(gap >= metres)
    k = int(far[0]) if len(far) else int(np.argmax(gap))
    return points[k:k + 1].copy(), edges[k:k + 1].copy()
