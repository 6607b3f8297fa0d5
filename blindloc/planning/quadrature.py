"""The goal plan's prediction: a quadrature on the physics.

:data:`QUAD` robots drawn from the model's belief (:func:`draw`: cells by their mass,
stratified; uniform along each cell; heading errors from the joint belief's bins, uniform
within each) are driven through an endgame's stages in the physics' C (:func:`play`), each
stage's heading error and each stop's travel drawn from a fixed seed, and a robot's spin-rate
bias and speed factor, where they are uncertain, once for its run. :func:`score` is the share
within epsilon of the point each stage aims at. It is the simulation of the endgame from the
model's belief, so it holds where the belief does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.joint import JointBelief
from blindloc.geometry.cells import Cells
from blindloc.planning.adjust import wrap
from blindloc.sim.simulate import SLACK, Simulator, Stopping, drive_stage

#: Robots in the quadrature of an endgame.
QUAD = 4096


@dataclass(frozen=True)
class Robots:
    """The quadrature's robots: where each stands (on the physics' boundary) and its error."""

    q: NDArray[np.float64]
    edge: NDArray[np.int64]
    error: NDArray[np.float64]


def draw(sim: Simulator, cells: Cells, p: NDArray[np.float64], joint: JointBelief | None,
         error_sd: float, seed: int, n: int = QUAD) -> Robots:
    """Draw the quadrature's robots from a belief (the joint one's errors, else N(0, sd^2)).

    Cells (or (cell, error bin) pairs) by their mass, stratified; each robot uniform along
    its cell (stratified too) and, in the joint model, uniform within its error bin.
    """
    rng = np.random.default_rng(seed)
    w = (joint.dense() if joint is not None else p[:, None]).ravel()
    pick = np.searchsorted(np.cumsum(w) / w.sum(), (rng.random() + np.arange(n)) / n)
    pick = np.minimum(pick, len(w) - 1)
    bins = 1 if joint is None else joint.mass.shape[1]
    cell, b = np.divmod(pick, bins)
    along = (rng.permutation(n) + rng.random(n)) / n
    at = cells.start[cell] + along[:, None] * (cells.end[cell] - cells.start[cell])
    q, edge = sim.place(at)
    if joint is None:
        error = rng.standard_normal(n) * error_sd
    else:
        error = (joint.first + b - joint.centre + rng.random(n) - 0.5) * joint.width
    return Robots(q, edge, np.asarray(error, dtype=np.float64))


def play(sim: Simulator, robots: Robots, steps: tuple[tuple[float, float | None], ...],
         sigma: float, stopping: Stopping, seed: int, spin_sd: float = 0.0,
         facing: float | None = None) -> list[NDArray[np.float64]]:
    """Drive the quadrature's robots through stages; return their places after each.

    ``spin_sd``: std. dev. of a spin-rate bias, one per robot: each turn from ``facing``
    (radians; default the first stage's heading) adds that bias times the turn to its
    heading error. Each robot's speed factor is drawn once too (``stopping.speed_sd``).
    Both are drawn from a stream of their own: with neither, the draws are as before.
    """
    rng = np.random.default_rng(seed)
    n = len(robots.q)
    q, edge, error = robots.q.copy(), robots.edge.copy(), robots.error.copy()
    own = np.random.default_rng([seed, 1])
    rate = own.standard_normal(n) * spin_sd if spin_sd > 0 else None
    factor = stopping.factors(own, n)
    before = steps[0][0] if facing is None else facing
    out = []
    for u, distance in steps:
        error += rng.standard_normal(n) * sigma
        if rate is not None:
            error += rate * wrap(u - before)
        before = u
        travel = None if distance is None else stopping.travel(distance, rng, n) * factor
        drive_stage(sim, q, edge, u + error, travel)
        out.append(q.copy())
    return out


def score(places: list[NDArray[np.float64]], aims: list[tuple[float, float]],
          epsilon: float) -> tuple[float, ...]:
    """Per stage, the share of robots within epsilon of the point it aims at."""
    return tuple(float(np.mean(np.hypot(*(x - np.asarray(a)).T) <= epsilon + SLACK))
                 for x, a in zip(places, aims, strict=True))
