"""Passive localization through a list of headings, in either belief model (Algorithm 1).

Examples
--------
>>> from blindloc.maps import parse_map
>>> from blindloc.cspace import configuration_space
>>> from blindloc.cells import discretize
>>> from blindloc.visibility import visibility_profiles
>>> from blindloc.belief import uniform_prior
>>> c = configuration_space(parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]", "sq"), 0.05)
>>> cells = discretize(c)
>>> beliefs = track(uniform_prior(cells), visibility_profiles(c, cells), [0.0, 1.5708])
>>> len(beliefs), round(float(beliefs[-1].sum()), 12)
(3, 1.0)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray

from blindloc.belief import step
from blindloc.cells import Cells
from blindloc.errors import InputError
from blindloc.interior import anywhere_belief, landing_areas
from blindloc.joint import JointBelief, joint_prior, joint_step
from blindloc.visibility import Profiles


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
        (:mod:`blindloc.interior`). Needs ``cells``.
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
