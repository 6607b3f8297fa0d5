"""Passive localization through a list of headings, in either belief model (Algorithm 1).

Examples
--------
>>> from blindloc.geometry.maps import parse_map
>>> from blindloc.geometry.cspace import configuration_space
>>> from blindloc.geometry.cells import discretize
>>> from blindloc.geometry.visibility import visibility_profiles
>>> from blindloc.belief.cell import uniform_prior
>>> c = configuration_space(parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]", "sq"), 0.05)
>>> cells = discretize(c)
>>> beliefs = track(uniform_prior(cells), visibility_profiles(c, cells), [0.0, 1.5708])
>>> len(beliefs), round(float(beliefs[-1].sum()), 12)
(3, 1.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray

from blindloc.belief.cell import step
from blindloc.belief.clock import DriveClock, timed_paper_step, timed_step
from blindloc.belief.interior import anywhere_belief, landing_areas
from blindloc.belief.joint import JointBelief, joint_prior, joint_step
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.visibility import Profiles


def track(prior: NDArray[np.float64], profiles: Profiles, headings: Sequence[float],
          sigma: float = 0.01, model: Literal["joint", "paper"] = "joint", *,
          start: Literal["boundary", "anywhere"] = "boundary", initial_sigma: float = 0.0,
          cells: Cells | None = None, region: shapely.Geometry | None = None
          ) -> list[NDArray[np.float64]]:
    """Return the belief before the first stage and after every stage.

    Parameters
    ----------
    prior : ndarray of shape (m,)
        The belief over cells before the first stage.
    profiles : Profiles
        The map's visibility profiles.
    headings : sequence of float
        Commanded absolute headings, radians, one per stage.
    sigma : float
        Per-stage heading error std. dev., radians (it accumulates).
    model : {"joint", "paper"}
        ``joint``: a belief over (cell, accumulated heading error), as the physics is;
        ``paper``: the seed's update (a fresh N(0, k sigma^2) error each stage).
    start : {"boundary", "anywhere"}
        "anywhere": the robot starts uniformly by area in C (inside ``region``, a convex
        polygon, if given) and ``prior`` is ignored; the first drive takes it to a wall
        (:mod:`blindloc.belief.interior`). Needs ``cells``.
    initial_sigma : float
        Std. dev. of the initial heading error, radians (stage k's error then has variance
        ``initial_sigma**2 + k sigma**2``).

    Returns
    -------
    list of ndarray of shape (m,)
        ``len(headings) + 1`` beliefs (position marginals in the joint model). From
        anywhere the first is all zeros: the robot is on no wall before its first drive.
    """
    m = len(profiles)
    beliefs = [np.asarray(prior, dtype=np.float64) if start == "boundary" else np.zeros(m)]
    joint: JointBelief | None = None
    rest = list(headings)
    if start == "anywhere" and rest:
        if cells is None:
            raise InputError("tracking a start from anywhere needs the cells")
        first = anywhere_belief(cells, rest[0], sigma if sigma > 0 else initial_sigma,
                                initial_sigma if sigma > 0 else 0.0, len(rest), region=region) \
            if sigma > 0 or initial_sigma > 0 else None
        if first is None:
            areas = landing_areas(cells, [rest[0]], region)[:, 0]
            beliefs.append(areas / areas.sum())
        else:
            beliefs.append(first.marginal())
            # Without a stage error the joint model has nothing to track (sigma 0).
            joint = first if model == "joint" and sigma > 0 else None
        rest = rest[1:]
    elif model == "joint" and sigma > 0:
        # With sigma 0 the two models are the same and the joint one has nothing to track.
        joint = joint_prior(beliefs[0], sigma, len(rest), initial=initial_sigma)
    for k, u in enumerate(rest, start=len(beliefs)):
        if joint is not None:
            joint = joint_step(joint, profiles, u, k, sigma)
            beliefs.append(joint.marginal())
        else:
            beliefs.append(step(beliefs[-1], profiles, u, k, sigma, initial_sigma))
    return beliefs


#: A measured duration whose density under the belief is below this (per second) cannot
#: have happened: the robot was carried elsewhere, or the map is wrong.
INCONSISTENT = 1e-9


@dataclass(frozen=True)
class Timed:
    """Passive localization with the drives' measured durations.

    Attributes
    ----------
    beliefs : list of ndarray of shape (m,)
        The belief before the first stage and after each stage it could follow.
    evidence : list of float
        Per stage, the density (per second) of its measured duration under the belief
        before it; NaN where the stage was not timed (the first drive from anywhere).
    inconsistent : int or None
        The first stage whose duration could not have happened (evidence below
        :data:`INCONSISTENT`); the beliefs stop before it. None: every stage was possible.
    """

    beliefs: list[NDArray[np.float64]]
    evidence: list[float]
    inconsistent: int | None


def track_timed(prior: NDArray[np.float64], profiles: Profiles, cells: Cells,
                headings: Sequence[float], durations: Sequence[float], clock: DriveClock,
                sigma: float = 0.01, model: Literal["joint", "paper"] = "joint", *,
                start: Literal["boundary", "anywhere"] = "boundary",
                initial_sigma: float = 0.0) -> Timed:
    """Follow the belief through headings and the measured duration of each drive.

    As :func:`track`, each stage also weighted by the density of its measured duration
    (:mod:`blindloc.belief.clock`). From anywhere the first drive's duration is not used (the
    robot's distance to the first wall is not modelled).

    Parameters
    ----------
    durations : sequence of float
        Seconds, one per heading (the execute log's ``drive_s``).
    clock : DriveClock
        The drive-time model.

    Returns
    -------
    Timed
        The beliefs, each stage's evidence, and the first impossible stage, if any.
    """
    if len(durations) != len(headings):
        raise InputError(f"{len(durations)} drive durations for {len(headings)} headings: "
                         "give one per stage")
    if not (sigma > 0):
        raise InputError("tracking with the clock needs sigma > 0 radians")
    m = len(profiles)
    beliefs = [np.asarray(prior, dtype=np.float64) if start == "boundary" else np.zeros(m)]
    evidence: list[float] = []
    rest = list(zip(headings, durations, strict=True))
    joint: JointBelief | None = None
    if start == "anywhere" and rest:
        first = anywhere_belief(cells, rest[0][0], sigma, initial_sigma, len(rest))
        beliefs.append(first.marginal())
        evidence.append(math.nan)
        joint = first if model == "joint" else None
        rest = rest[1:]
    elif model == "joint":
        joint = joint_prior(beliefs[0], sigma, len(rest), initial=initial_sigma)
    for k, (u, seconds) in enumerate(rest, start=len(beliefs)):
        if joint is not None:
            moved, ev = timed_step(joint, profiles, cells, u, sigma, seconds, clock)
            p = moved.marginal()
        else:
            p, ev = timed_paper_step(beliefs[-1], profiles, cells, u, k, sigma, seconds, clock,
                                     initial_sigma)
        evidence.append(ev)
        if ev < INCONSISTENT:
            return Timed(beliefs, evidence, k)
        if joint is not None:
            joint = moved
        beliefs.append(p)
    return Timed(beliefs, evidence, None)
