"""The closed loop's choice of the next drive: a one-step lookahead over the clock's outcomes.

Each stage the next heading is the one of evenly spaced candidates that maximizes the chance
that the next belief's peak reaches the stop's (``Policy.localized_at``), plus its expected
peak (or the expected peak alone, or the least expected entropy), over the durations the
drive could measure, estimated from a fixed number of sampled outcomes (:func:`choose`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from blindloc._clock_kernels import merge_rays, outcome_scores, timed_beliefs
from blindloc.belief.clock import DriveClock, diffuse
from blindloc.belief.joint import JointBelief, every_row
from blindloc.belief.rays import Entries, Pieces, entries, pieces
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.visibility import Profiles

#: Masses below this share of the largest are left out of the lookahead (not the belief).
LOOKAHEAD_FLOOR = 1e-6

#: A drive that tells rates apart should not end at once for more than SHORT_SHARE of the
#: mass (shorter than SHORT metres from some point of its cell): along or into the robot's
#: own wall or corner, whether it leaves at all is decided by how the disk meets the wall,
#: which the cells model worst, and a robot pushed into a corner stands at its vertex. Nor
#: should a drive that localizes leave from the cell's midpoint yet end at once from one of
#: its ends, for more than SHORT_SHARE of the mass: from a corner's vertex, where the
#: robots stand, it does not leave, while the model moves their mass away.
SHORT, SHORT_SHARE = 0.1, 0.1

#: A calibrating drive keeps the robot sure of its place if at least this share of its
#: sampled outcomes leave the peak at 1 - delta (:func:`kept`).
KEEP_SHARE = 0.5


@dataclass(frozen=True)
class Policy:
    """The closed-loop policy's settings.

    Attributes
    ----------
    delta : float
        The chance of being wrong a robot accepts: it says localized once the belief's
        peak reaches :attr:`localized_at` (``1 - margin * delta``).
    max_stages : int
        Stop after this many stages whatever the peak.
    headings : int
        Evenly spaced candidate headings per stage.
    samples : int
        Sampled durations per candidate that estimate its expected score.
    score : {"reach", "peak", "entropy"}
        Maximize the chance that the next belief's peak reaches :attr:`localized_at` plus
        its expected peak, maximize its expected peak alone, or minimize its expected entropy.
    on_lost : {"stop", "restart"}
        What a robot does once its drives say it is lost: stop, or start again from a
        belief spread over every wall (its drive has just ended at one).
    restarts : int
        The most times it starts again.
    calibration : int
        Once localized, the most stages it spends learning its spin rate (0: none;
        :class:`~blindloc.planning.localizer.Localizer`).
    margin : float
        The share of ``delta`` the closed loop allows itself. A plan is checked by the
        physics before it is trusted; a robot's belief cannot be, and the cells' model is
        sure of a neighbour cell a little too often where robots gather at a corner's vertex
        or trade position along a wall for heading error (docs/results.md, *Out of the box*):
        at ``1 - delta`` itself, 2 of 198 office robots were wrong.
    """

    delta: float = 0.01
    max_stages: int = 40
    headings: int = 32
    samples: int = 64
    score: Literal["peak", "entropy", "reach"] = "reach"
    on_lost: Literal["stop", "restart"] = "stop"
    restarts: int = 3
    calibration: int = 6
    margin: float = 0.1

    @property
    def localized_at(self) -> float:
        """The peak at which the closed loop says localized: ``1 - margin * delta``."""
        return 1 - self.margin * self.delta

    def __post_init__(self) -> None:
        if not 0 < self.delta < 1:
            raise InputError(f"delta must lie in (0, 1), got {self.delta}")
        if not 0 < self.margin <= 1:
            raise InputError(f"the stop's margin must lie in (0, 1], got {self.margin}")
        if self.max_stages < 1 or self.headings < 1 or self.samples < 1:
            raise InputError("max stages, headings and samples must each be >= 1")
        if not 0 <= self.calibration <= 30:
            raise InputError(f"--calibration-stages must lie in 0..30, got {self.calibration}")
        if self.on_lost not in ("stop", "restart") or self.restarts < 0:
            raise InputError(f"on lost must be stop or restart (at most restarts >= 0 "
                             f"times), got {self.on_lost!r} and {self.restarts}")
        if self.score not in ("peak", "entropy", "reach"):
            raise InputError("the lookahead score must be peak, entropy or reach, got "
                             f"{self.score!r}")


def outcomes(spread: NDArray[np.float64], errors: NDArray[np.float64], width: float,
             heading: float, profiles: Profiles, cells: Cells, clock: DriveClock,
             samples: int, rng: np.random.Generator, identify: bool = False
             ) -> NDArray[np.float64] | None:
    """Return the beliefs a drive at ``heading`` could leave, one column per duration.

    ``samples`` durations are drawn from the drive's predictive law (a ray drawn by its
    mass, its length and duration by the clock) from the diffused mass ``spread``, whose
    bins are ``errors`` (radians) wide ``width``. With ``identify`` the beliefs are over
    where the drive started instead of where it ends. None: no mass moves.
    """
    p = pieces(spread, np.asarray(heading + errors, dtype=np.float64), width, profiles, cells)
    return _outcomes(p, cells, clock, samples, rng, identify)


def _outcomes(p: Pieces, cells: Cells, clock: DriveClock, samples: int,
              rng: np.random.Generator, identify: bool) -> NDArray[np.float64] | None:
    """:func:`outcomes` of the traced drives ``p``."""
    drawn = _drawn(p, cells, clock, samples, rng, identify)
    if drawn is None:
        return None
    target, weight, mean, var, seconds = drawn
    return timed_beliefs(target, weight, mean, var, seconds, clock.outlier, clock.horizon,
                         len(cells), _cut(clock))


def _drawn(p: Pieces, cells: Cells, clock: DriveClock, samples: int,
           rng: np.random.Generator, identify: bool
           ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
                      NDArray[np.float64], NDArray[np.float64]] | None:
    """Return the drive's sampled durations and its merged rays: cell, weight, normal.

    ``samples`` durations are drawn from the drive's predictive law. Rays to the same cell
    (from it, with ``identify``) at lengths within a millimetre say the same: merged.
    """
    total = p.weight.sum()
    if not total > 0:
        return None
    pick = rng.choice(len(p.weight), size=samples, p=p.weight / total)
    length = p.distance[pick] + p.within[pick] * (2 * rng.random(samples) - 1)
    seconds = clock.sample(length, rng)
    mm = np.round(p.distance * 1000).astype(np.int64)
    target, weight, dist, within = merge_rays(p.source if identify else p.target, mm,
                                              p.weight, p.distance, p.within, len(cells))
    mean, var = clock.rough(dist, within)
    return target, weight, mean, var, seconds


def _cut(clock: DriveClock) -> float:
    # Without outliers no floor hides a far tail, and a far tail may be all there is.
    return 40.0 if clock.outlier > 0 else math.inf


def lookahead(belief: JointBelief, sigma: float, floor: float = LOOKAHEAD_FLOOR
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the belief's mass after the next stage's heading error, and its bins' errors.

    Masses below ``floor`` times the largest are dropped: they cannot change a score.
    """
    spread, first = diffuse(belief, sigma)
    spread = every_row(spread, belief.rows, belief.cells)
    top = spread.max()
    if top > 0:
        spread = np.where(spread >= floor * top, spread, 0.0)
    errors = (first + np.arange(spread.shape[1]) - belief.centre) * belief.width
    return spread, np.asarray(errors, dtype=np.float64)


def choose(belief: JointBelief, profiles: Profiles, cells: Cells, sigma: float,
           clock: DriveClock, policy: Policy, rng: np.random.Generator,
           identify: bool = False) -> float:
    """Return the heading whose drive is expected to sharpen the belief most.

    Each candidate heading is scored over the beliefs its sampled durations leave
    (:func:`outcomes`): their mean peak, their mean entropy, or the share whose peak
    reaches ``policy.localized_at`` plus their mean peak. With ``identify`` the beliefs
    scored are over where the drive started: the drive that best tells the hypotheses
    apart, wherever it ends. Ties go to the first candidate. The best is taken among the
    drives that leave from the midpoints of the cells yet end at once (within SHORT) from
    one of their ends for at most SHORT_SHARE of the mass, if any: from a corner's vertex,
    where robots pushed into the corner stand, such a drive does not leave.
    """
    spread, errors = lookahead(belief, sigma)
    held = entries(spread)
    return choose_from(lambda u: (held, errors), belief.width, profiles, cells, clock,
                       policy, rng, identify)


def choose_from(spread_of: Callable[[float], tuple[NDArray[np.float64] | Entries,
                                                    NDArray[np.float64]]],
                width: float, profiles: Profiles, cells: Cells, clock: DriveClock,
                policy: Policy, rng: np.random.Generator, identify: bool = False) -> float:
    """:func:`choose` from the mass each candidate heading would drive.

    ``spread_of(u)`` is the mass after the next heading error for a drive at ``u``, and
    its bins' errors (radians, bins ``width`` wide): a belief over several robots (spin
    rates, say) gives each candidate its own.
    """
    # (score, heading) of the best drive whose robots leave or stay wherever along their
    # cell they stand (:data:`SHORT`), and of any drive.
    steady, anything = (-math.inf, 0.0), (-math.inf, 0.0)
    for c in range(policy.headings):
        u = 2 * math.pi * c / policy.headings - math.pi
        spread, errors = spread_of(u)
        p = pieces(spread, np.asarray(u + errors, dtype=np.float64), width, profiles, cells)
        scored = _scores(p, cells, clock, policy, rng, identify, policy.score == "entropy")
        if scored is None:
            continue
        top, h = scored
        unsure = (p.distance >= SHORT) & _ends_at_once(p)
        steadfast = float(p.weight[unsure].sum()) <= SHORT_SHARE * float(p.weight.sum())
        if policy.score == "peak":
            score = float(top.sum())
        elif policy.score == "reach":
            # The peak alone breaks ties among drives that rarely localize, and keeps
            # the policy from gambling on one lucky duration. The goal is the stop's: aimed
            # at 1 - delta below it, a drive into the robot's own wall "reached" it at every
            # duration and was taken again and again, the peak held just short of the stop.
            score = float((top >= policy.localized_at).sum() + top.sum())
        else:
            score = float(h.sum())
        if score > anything[0] + 1e-12:
            anything = (score, u)
        if steadfast and score > steady[0] + 1e-12:
            steady = (score, u)
    return steady[1] if steady[0] > -math.inf else anything[1]


def _scores(p: Pieces, cells: Cells, clock: DriveClock, policy: Policy,
            rng: np.random.Generator, identify: bool, entropy: bool
            ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Return the peak and sum of p log(p / length) of the beliefs a drive's durations leave.

    ``policy.samples`` durations drawn from the traced drive ``p``'s predictive law (the
    sums only with ``entropy``); None: no mass moves.
    """
    drawn = _drawn(p, cells, clock, policy.samples, rng, identify)
    if drawn is None:
        return None
    return outcome_scores(*drawn, clock.outlier, clock.horizon, cells.length, _cut(clock),
                          entropy)


def _ends_at_once(p: Pieces) -> NDArray[np.bool_]:
    """Which traced drives end within SHORT of some point of their source cell."""
    return np.asarray(p.distance - p.within < SHORT)


def kept(spread: NDArray[np.float64] | Entries, errors: NDArray[np.float64], heading: float,
         width: float, profiles: Profiles, cells: Cells, clock: DriveClock, policy: Policy,
         rng: np.random.Generator, level: float) -> float:
    """Return the share of a drive's sampled outcomes whose belief's peak reaches ``level``.

    As :func:`choose_from` scores a candidate: ``policy.samples`` durations drawn from the
    drive's predictive law from ``spread`` (bins ``errors``, ``width`` wide), at ``heading``.
    """
    p = pieces(spread, np.asarray(heading + errors, dtype=np.float64), width, profiles, cells)
    scored = _scores(p, cells, clock, policy, rng, False, False)
    return 0.0 if scored is None else float(np.mean(scored[0] >= level))


def choose_telling(groups_of: Callable[[float], Sequence[tuple[float, float,
                                                               NDArray[np.float64] | Entries,
                                                               NDArray[np.float64]]]],
                   width: float, profiles: Profiles, cells: Cells, clock: DriveClock,
                   policy: Policy, rng: np.random.Generator,
                   keeps: Callable[[float], float] | None = None) -> float:
    """Return the heading whose duration says most about a quantity the hypotheses differ in.

    ``groups_of(u)`` gives, per hypothesis (a spin rate, say), its weight, its value of
    the quantity, its mass after the next heading error for a drive at ``u``, and its bins'
    errors. The score is the quantity's expected posterior variance over ``policy.samples``
    durations drawn from the drive's predictive law (each duration's likelihood under a
    hypothesis: the normals of :meth:`DriveClock.rough` over its rays); the least wins,
    among the drives that leave the wall at once for at most SHORT_SHARE of the mass if any
    do; and of those, with ``keeps`` (the share of a drive's outcomes that leave the robot
    sure of its cell, :func:`kept`), among those that keep it sure at least half the time,
    if any do: a robot that has to localize again after it learnt its rate can be wrong,
    where it was right before.
    """
    # (score, heading) of the best drive that mostly leaves the wall and keeps the robot
    # sure of its place, of the best that mostly leaves it, and of any drive.
    sure, leaving, anything = (math.inf, 0.0), (math.inf, 0.0), (math.inf, 0.0)
    for c in range(policy.headings):
        u = 2 * math.pi * c / policy.headings - math.pi
        rows, short = [], 0.0
        for weight, value, mass, errors in groups_of(u):
            p = pieces(mass, np.asarray(u + errors, dtype=np.float64), width, profiles, cells)
            total = float(p.weight.sum())
            if total > 0:
                mean, var = clock.rough(p.distance, p.within)
                rows.append((weight, value, p.weight / total, mean, var))
                short += weight * float(p.weight[_ends_at_once(p)].sum()) / total
        if len(rows) < 2:
            continue
        w = np.array([r[0] for r in rows])
        short /= float(w.sum())
        w = w / w.sum()
        values = np.array([r[1] for r in rows])
        group = rng.choice(len(rows), size=policy.samples, p=w)
        drawn = np.empty(policy.samples)
        for g, (_, _, share, mean, var) in enumerate(rows):
            at = np.flatnonzero(group == g)
            k = rng.choice(len(share), size=len(at), p=share)
            drawn[at] = mean[k] + np.sqrt(var[k]) * rng.standard_normal(len(at))
        like = np.empty((len(rows), policy.samples))
        for g, (_, _, share, mean, var) in enumerate(rows):
            z = (drawn[:, None] - mean[None, :]) ** 2 / var[None, :]
            like[g] = (np.exp(-0.5 * z) / np.sqrt(var)[None, :]) @ share
        post = w[:, None] * like
        post /= np.maximum(post.sum(axis=0), 1e-300)
        m = values @ post
        score = float(((values[:, None] - m[None, :]) ** 2 * post).sum(axis=0).mean())
        if score < anything[0] - 1e-15:
            anything = (score, u)
        if short <= SHORT_SHARE and score < leaving[0] - 1e-15:
            leaving = (score, u)
        if (short <= SHORT_SHARE and keeps is not None and score < sure[0] - 1e-15
                and keeps(u) >= KEEP_SHARE):
            sure = (score, u)
    return next((b for b in (sure, leaving) if b[0] < math.inf), anything)[1]
