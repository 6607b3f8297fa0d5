"""blindloc: probabilistic localization for a robot with only a bump switch and a clock.

Start from :func:`load`, which reads a map and serves everything computed from it::

    import blindloc as bl

    world = bl.load("maps/lab.yaml")
    plan = world.plan()
    report = world.simulate(plan, trials=10_000)

The core is pure: values in, values out. :mod:`blindloc.world` reads files and keeps the
caches; :mod:`blindloc.cli` is the command line on top of both.
"""

from blindloc.belief.cell import entropy, peak, point_prior, region_prior, step, uniform_prior
from blindloc.belief.track import track
from blindloc.errors import BlindlocError, BlindlocWarning, MapError
from blindloc.geometry.cells import Cells, discretize
from blindloc.geometry.cspace import CSpace, configuration_space
from blindloc.geometry.maps import Map, parse_map
from blindloc.geometry.visibility import Profiles, visibility_profiles
from blindloc.planning import Plan, Settings, plan_map
from blindloc.sim.simulate import Outcome
from blindloc.world import MapOptions, World, load, plan

__all__ = [
    "BlindlocError",
    "BlindlocWarning",
    "CSpace",
    "Cells",
    "Map",
    "MapOptions",
    "MapError",
    "Outcome",
    "Plan",
    "Profiles",
    "Settings",
    "World",
    "configuration_space",
    "discretize",
    "entropy",
    "load",
    "parse_map",
    "peak",
    "plan",
    "plan_map",
    "point_prior",
    "region_prior",
    "step",
    "track",
    "uniform_prior",
    "visibility_profiles",
]

__version__ = "0.1.0"
