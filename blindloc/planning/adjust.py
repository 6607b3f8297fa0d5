"""AdjustAction (paper, Algorithm 2): push a heading off the wall until it fails rarely enough."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq
from scipy.special import ndtr, ndtri

from blindloc._kernels import wall_failure


def wrap(angle: float) -> float:
    """Return the angle wrapped to (-pi, pi]."""
    r = math.remainder(angle, 2 * math.pi)
    return math.pi if r <= -math.pi else r


def adjust_action(u: float, normal: float, stage: int, sigma: float, alpha: float,
                  initial: float = 0.0) -> float:
    """Algorithm 2 in closed form: the heading nearest u that fails with probability <= alpha.

    A drive from a wall with inward normal angle ``normal`` fails when the true heading
    points into the wall; with error N(0, s^2), ``s = sigma sqrt(stage)``, the far tail is
    alpha when ``|u - normal| = pi/2 - s Phi^-1(1 - alpha)``: u is clamped to that cone.

    Parameters
    ----------
    u : float
        Desired heading, radians.
    normal : float
        Inward normal angle of the robot's cell, radians.
    stage : int
        Stage index of the drive (its error has variance ``stage * sigma**2``).
    sigma, alpha : float
        Per-stage error std. dev.; allowed failure probability.
    initial : float
        Std. dev. of the initial heading error (the variance becomes
        ``initial**2 + stage * sigma**2``).

    Returns
    -------
    float
        The adjusted heading in (-pi, pi].
    """
    s = math.sqrt(initial**2 + stage * sigma**2)
    cone = math.pi / 2 - s * float(ndtri(1 - alpha))
    if s > 0.2 and cone > 0:
        # With a wide spread the near tail counts too: solve the exact failure chance.
        def excess(c: float) -> float:
            return float(ndtr((-math.pi / 2 - c) / s) + 1 - ndtr((math.pi / 2 - c) / s)) - alpha

        cone = brentq(excess, 0.0, cone) if excess(0.0) < 0 < excess(cone) else \
            (cone if excess(cone) <= 0 else 0.0)
    d = wrap(u - normal)
    if cone <= 0:
        return wrap(normal)
    return wrap(normal + min(max(d, -cone), cone))


def adjust_action_joint(u: float, normal: float, errors: NDArray[np.float64],
                        weights: NDArray[np.float64], sigma: float, alpha: float) -> float:
    """AdjustAction when the robot's accumulated error has a known distribution.

    The drive fails when ``u + e + r`` points into the wall, with e drawn from ``weights``
    over ``errors`` (the robot's error so far) and r ~ N(0, sigma^2) (this stage's turn).
    The failure chance F(d), d = u - normal, is smallest near ``d = -mean(e)``; the heading
    nearest u with F <= alpha is found by bisection on each side of that minimum.

    Parameters
    ----------
    u, normal : float
        Desired heading and the cell's inward normal angle, radians.
    errors, weights : ndarray of shape (nb,)
        Error bin centres (radians) and the mass of each (any scale).
    sigma, alpha : float
        Per-stage error std. dev.; allowed failure probability.

    Returns
    -------
    float
        The adjusted heading in (-pi, pi].
    """
    keep = weights > 0
    e, g = errors[keep], weights[keep] / weights[keep].sum()

    def fail(d: float) -> float:
        return float(wall_failure(d, e, g, sigma))

    d = wrap(u - normal)
    if fail(d) <= alpha:
        return wrap(u)
    best = -float(g @ e)
    if fail(best) > alpha:
        return wrap(normal + best)   # no heading is that safe: take the safest
    # F - alpha changes sign once between the minimum and d (F(d) > alpha >= F(best)).
    edge = brentq(lambda x: fail(x) - alpha, min(best, d), max(best, d))
    return wrap(normal + edge)
