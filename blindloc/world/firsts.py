"""The closed loop's first heading, kept in the world's cache.

Every closed loop on a map starts with the same choice: the lookahead from the prior, before
anything is measured. On Willow Garage with the rates unknown it takes most of two minutes
(docs/benchmarks.md), which a robot would stand still for and every evaluation would repeat.
It depends on the map, the model, the policy, the seed of its draws and the prior, all of
which key the entry, and on the lookahead's code: a change to what it chooses must bump
:data:`VERSION`.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Literal

import numpy as np

from blindloc.belief.clock import DriveClock
from blindloc.planning.lookahead import Policy
from blindloc.planning.online import first_heading as choose_first
from blindloc.planning.rates import RatePrior
from blindloc.world.world import World

#: Bumped whenever the lookahead's first choice changes for the same inputs.
VERSION = 2


def first_heading(world: World, sigma: float, clock: DriveClock, policy: Policy, seed: int,
                  start: Literal["boundary", "anywhere"], initial_sigma: float = 0.0,
                  initial_heading: float = 0.0, rates: RatePrior | None = None) -> float:
    """Return the closed loop's first heading on ``world``, from its cache when it has one.

    As :func:`blindloc.planning.online.first_heading`, which computes it; the result is
    kept in the world's cache (none without one).
    """
    params = {"version": VERSION, "sigma": sigma, "clock": asdict(clock),
              "policy": asdict(policy), "seed": seed, "start": start,
              "initial_sigma": initial_sigma, "initial_heading": initial_heading,
              "rates": None if rates is None else asdict(rates)}
    found = world.get("first-heading", params)
    if found is not None and found.get("heading", np.zeros(0)).shape == (1,):
        return float(found["heading"][0])
    heading = choose_first(world.cells, world.profiles, sigma, clock, policy, seed, start,
                           initial_sigma, initial_heading, rates)
    world.put("first-heading", params, {"heading": np.array([heading])})
    return heading
