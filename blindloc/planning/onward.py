"""The closed loop's goal: from a localized belief on to a point, by the goal's endgame.

Once the closed loop says localized it knows more than an open-loop plan ever does: its
belief, and the heading error and the spin-rate and speed biases the drives' durations
taught it (:mod:`~blindloc.planning.rates`). :func:`onward_settings` makes the goal's plan
(:mod:`~blindloc.planning.reach`) in the frame of the robot's true heading: it starts from
the belief, facing the estimated true heading, with that estimate's spread as its initial
heading error. :func:`commands` turns the plan into what the robot is told: each turn
divided by the estimated spin factor, each stopped drive's distance by the estimated speed
factor, so that the robot turns and drives what the plan meant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.interior import MAX_INITIAL_SIGMA
from blindloc.planning.localizer import Localizer
from blindloc.planning.settings import Plan, Settings


@dataclass(frozen=True)
class Onward:
    """What a localized closed loop knows, for the goal's plan.

    Attributes
    ----------
    prior : ndarray of shape (m,)
        Its belief over the cells.
    heading, heading_sd : float
        The robot's true heading, estimated, and that estimate's std. dev., radians.
    spin, speed : float
        The estimated spin-rate and speed biases: a commanded turn turns ``1 + spin`` times
        as far, a drive goes ``1 + speed`` times as fast as the model says.
    speed_sd : float
        The speed estimate's std. dev.: the robot's true speed factor is off the estimate by
        that much, the same in every drive on to the goal.
    """

    prior: NDArray[np.float64]
    heading: float
    heading_sd: float
    spin: float
    speed: float
    speed_sd: float = 0.0


def onward(loc: Localizer) -> Onward:
    """Return what a localized closed loop knows, for its goal's plan."""
    mean, var = loc.rates.heading_error(loc.turned)
    (spin, _), (speed, speed_sd) = loc.estimates()
    p = np.maximum(loc.marginal, 0.0)
    return Onward(p / p.sum(), loc.facing + mean, math.sqrt(var), spin, speed, speed_sd)


def onward_settings(o: Onward, s: Settings) -> Settings:
    """Return the goal plan's settings (``s`` with its goal) in the robot's true frame.

    The stopped drives are commanded for the estimated speed (:func:`commands`); what the
    estimate may be off by goes into the plan's model of them (``Stopping.speed_sd``), so
    that the endgame prefers legs it hurts least and predicts what it gives: a speed 1.5%
    off, taken as exact, stops a 2.7 m leg 4 cm short.
    """
    stopping = replace(s.stopping, speed_sd=min(o.speed_sd, 0.5))
    return replace(s, initial_heading=o.heading, stopping=stopping,
                   initial_sigma=min(o.heading_sd, MAX_INITIAL_SIGMA), start="boundary")


def commands(plan: Plan, o: Onward) -> list[tuple[float, float | None]]:
    """Return the turns (radians) and stopped drives' distances (metres, or None) to command.

    The plan's turns and distances are the robot's true ones; the robot turns ``1 + spin``
    times what it is told and its clock counts distance at the model's speed.
    """
    return [(st.turn / (1 + o.spin),
             None if st.distance is None else st.distance / (1 + o.speed))
            for st in plan.steps]
