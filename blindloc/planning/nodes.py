"""Where the rate nodes lie: the prior over the spin-rate and speed biases, and the rules.

A rule is roots ``z`` and weights for the weight function ``exp(-z^2)``: a node of a
normal ``N(m, s^2)`` lies at ``m + sqrt(2) s z`` (:class:`~blindloc.planning.rates.Rates`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blindloc.errors import InputError


@dataclass(frozen=True)
class RatePrior:
    """What is known of the spin-rate and speed biases before the first drive.

    Attributes
    ----------
    spin, speed : float
        Std. dev. of each bias's normal prior, a fraction (0: known exactly, one node).
    spin_mean, speed_mean : float
        Their means.
    spin_nodes, speed_nodes : int
        Gauss-Hermite nodes per bias.
    """

    spin: float = 0.1
    speed: float = 0.1
    spin_mean: float = 0.0
    speed_mean: float = 0.0
    spin_nodes: int = 5
    speed_nodes: int = 3

    def __post_init__(self) -> None:
        for name in ("spin", "speed"):
            s = getattr(self, name)
            if not (math.isfinite(s) and 0 <= s <= 0.3):
                raise InputError(f"the {name} prior's std. dev. must lie in 0..0.3, got {s}")
        if self.spin_nodes < 1 or self.speed_nodes < 1:
            raise InputError("the rates need at least one node each")


def rule(n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gauss-Hermite roots and weights for the weight exp(-z^2), normalized to sum 1."""
    if n == 1:
        return np.zeros(1), np.ones(1)
    z, w = np.polynomial.hermite.hermgauss(n)
    return z, w / w.sum()


def even(n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Equally spaced roots over +- 4 sd with the weights of exp(-z^2) (a trapezoid rule)."""
    z = np.linspace(-4, 4, n) / math.sqrt(2)
    w = np.exp(-z * z)
    return z, w / w.sum()


def log_ratio(x: float, mean: float, sd: float, m: float, s: float) -> float:
    """log(prior(x) / placement(x)) for two normals (an sd of 0: a point, ratio 1)."""
    if sd == 0 or s == 0:
        return 0.0
    return (-0.5 * ((x - mean) / sd) ** 2 - math.log(sd)) - \
        (-0.5 * ((x - m) / s) ** 2 - math.log(s))
