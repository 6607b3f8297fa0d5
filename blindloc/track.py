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
from numpy.typing import NDArray

from blindloc.belief import step
from blindloc.joint import joint_prior, joint_step
from blindloc.visibility import Profiles


def track(prior: NDArray[np.float64], profiles: Profiles, headings: Sequence[float],
          sigma: float = 0.01, model: Literal["joint", "paper"] = "joint"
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

    Returns
    -------
    list of ndarray of shape (m,)
        ``len(headings) + 1`` beliefs (position marginals in the joint model).
    """
    beliefs = [np.asarray(prior, dtype=np.float64)]
    # With sigma 0 the two models are the same and the joint one has nothing to track.
    joint = joint_prior(beliefs[0], sigma, len(headings)) \
        if model == "joint" and sigma > 0 else None
    for k, u in enumerate(headings, start=1):
        if joint is not None:
            joint = joint_step(joint, profiles, u, k, sigma)
            beliefs.append(joint.marginal())
        else:
            beliefs.append(step(beliefs[-1], profiles, u, k, sigma))
    return beliefs
