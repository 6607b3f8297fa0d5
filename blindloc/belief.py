"""The belief over cells: priors, the one-stage update (Algorithm 1), entropy and peak.

A stage with commanded heading u at stage index k moves mass from source cell i to the target
of each profile interval with probability ``Phi((hi - u)/s_k) - Phi((lo - u)/s_k)``,
``s_k = sigma * sqrt(k)``; what does not move (the heading points into the robot's own wall)
stays. The heading error is a wrapped normal; the update is exact for it to ~Phi(-WINDOW).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.special import ndtr

from blindloc.cells import Cells
from blindloc.errors import InputError
from blindloc.visibility import Profiles

#: Intervals farther than WINDOW * s_k from the heading are skipped: Phi(-7.5) ~ 3e-14.
WINDOW = 7.5
#: Spacing of per-source keys, larger than 2 pi plus the widest query window.
_KEY = 8.0

EntropyKind = Literal["true", "paper"]


def uniform_prior(cells: Cells) -> NDArray[np.float64]:
    """Return the uniform prior over the boundary (paper, eq. 2): ``len_i / perimeter``."""
    return np.asarray(cells.length / cells.length.sum(), dtype=np.float64)


def region_prior(cells: Cells, region: shapely.Geometry) -> NDArray[np.float64]:
    """Return a prior uniform along the part of the boundary inside ``region``.

    Parameters
    ----------
    cells : Cells
        The cells.
    region : shapely geometry
        Where the robot may start (a polygon, say); cells get mass by the length inside it.

    Raises
    ------
    InputError
        When no cell meets the region.
    """
    segs = shapely.linestrings(np.stack([cells.start, cells.end], axis=1))
    inside = shapely.length(shapely.intersection(segs, region))
    total = float(inside.sum())
    if total <= 0:
        raise InputError("the start region contains no part of the configuration space boundary")
    return np.asarray(inside / total, dtype=np.float64)


def point_prior(cells: Cells, point: tuple[float, float]) -> NDArray[np.float64]:
    """Return a prior with all mass on the cell nearest to ``point``."""
    d = _segment_distance(cells, np.asarray(point, dtype=np.float64))
    p = np.zeros(len(cells))
    p[int(np.argmin(d))] = 1.0
    return p


def _segment_distance(cells: Cells, q: NDArray[np.float64]) -> NDArray[np.float64]:
    d = cells.end - cells.start
    t = np.clip(np.einsum("ij,ij->i", q - cells.start, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    return np.asarray(np.hypot(*(cells.start + t[:, None] * d - q).T), dtype=np.float64)


def step(
    belief: NDArray[np.float64],
    profiles: Profiles,
    heading: float,
    stage: int,
    sigma: float,
) -> NDArray[np.float64]:
    """Update the belief for one stage: rotate to ``heading``, drive until the bump.

    Parameters
    ----------
    belief : ndarray of shape (m,)
        P_k, probabilities over cells summing to 1.
    profiles : Profiles
        The map's visibility profiles.
    heading : float
        Commanded absolute heading u, radians.
    stage : int
        Stage index k >= 1; the heading error then has standard deviation ``sigma * sqrt(k)``.
    sigma : float
        Per-stage heading error standard deviation, radians.

    Returns
    -------
    ndarray of shape (m,)
        P_{k+1}. Mass is conserved to rounding; the input is not modified.

    Notes
    -----
    Only the intervals of cells that carry mass and that lie within ``WINDOW * s_k`` of the
    heading are touched, so a stage costs far less than a pass over all intervals.
    """
    if stage < 1:
        raise InputError(f"stage index must be >= 1, got {stage}")
    s = max(sigma * np.sqrt(stage), 1e-300)
    p = np.asarray(belief, dtype=np.float64)
    phi = profiles.normal_angle
    active = np.flatnonzero(p > 0)
    # The heading, expressed in each source's frame: within pi of its normal.
    u = phi[active] + (heading - phi[active] + np.pi) % (2 * np.pi) - np.pi
    o = profiles.offsets
    if WINDOW * s <= np.pi / 2:
        keys_lo, keys_hi = _keys(profiles)
        base = active * _KEY - phi[active] + np.pi / 2
        first = np.searchsorted(keys_hi, base + u - WINDOW * s, side="right")
        last = np.searchsorted(keys_lo, base + u + WINDOW * s, side="left")
        first = np.maximum(first, o[active])
        last = np.minimum(last, o[active + 1])
        windings = (0.0,)
    else:
        first, last = o[active], o[active + 1]
        # Enough turns of the wrapped normal that the ones left out lie WINDOW*s away.
        turns = int(np.ceil(WINDOW * s / (2 * np.pi))) + 1
        windings = tuple(2 * np.pi * np.arange(-turns, turns + 1))
    count = np.maximum(last - first, 0)
    idx = np.repeat(first - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
    src_u = np.repeat(u, count)
    w = np.zeros(len(idx))
    for shift in windings:
        w += ndtr((profiles.hi[idx] - src_u + shift) / s) - ndtr(
            (profiles.lo[idx] - src_u + shift) / s)
    src = np.repeat(active, count)
    moved = p[src] * w
    m = len(p)
    out = p + np.bincount(profiles.target[idx], weights=moved, minlength=m)
    out -= np.bincount(src, weights=moved, minlength=m)
    return np.maximum(out, 0.0)


def _keys(profiles: Profiles) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Globally sorted keys of interval bounds: source * _KEY + angle above the half-plane."""
    cached = profiles.__dict__.get("_keys")
    if cached is None:
        src = profiles.source
        base = src * _KEY - profiles.normal_angle[src] + np.pi / 2
        cached = (base + profiles.lo, base + profiles.hi)
        object.__setattr__(profiles, "_keys", cached)
    return cached  # type: ignore[no-any-return]


def entropy(belief: NDArray[np.float64], cells: Cells, kind: EntropyKind = "true") -> float:
    """Differential entropy of the density the belief induces on the boundary.

    Parameters
    ----------
    belief : ndarray of shape (m,)
        Probabilities over cells.
    cells : Cells
        The cells (their lengths).
    kind : {"true", "paper"}
        ``"true"``: ``-sum P_i log(P_i / len_i)``, the entropy of the piecewise-constant density
        (design.md). ``"paper"``: the paper's eq. (6), ``-sum len_i P_i log P_i``.

    Returns
    -------
    float
        The entropy in nats; ``0 log 0`` is taken as 0.
    """
    p = np.asarray(belief, dtype=np.float64)
    nz = p > 0
    if kind == "true":
        return float(-np.sum(p[nz] * np.log(p[nz] / cells.length[nz])))
    if kind == "paper":
        return float(-np.sum(cells.length[nz] * p[nz] * np.log(p[nz])))
    raise InputError(f"unknown entropy kind {kind!r} (valid: true, paper)")


def peak(belief: NDArray[np.float64]) -> tuple[int, float]:
    """Return the most probable cell (lowest index on ties) and its probability."""
    i = int(np.argmax(belief))
    return i, float(belief[i])
