"""blindloc: probabilistic localization for a robot with only a bump switch and a clock.

The core is pure: values in, values out. :mod:`blindloc.cli` does the I/O.
"""

from blindloc.belief import entropy, peak, point_prior, region_prior, step, uniform_prior
from blindloc.cells import Cells, discretize
from blindloc.cspace import CSpace, configuration_space
from blindloc.errors import BlindlocError, MapError
from blindloc.maps import Map, parse_map
from blindloc.planning import Plan, Settings
from blindloc.planning import plan_map as plan
from blindloc.visibility import Profiles, visibility_profiles

__all__ = [
    "BlindlocError",
    "CSpace",
    "Cells",
    "Map",
    "Plan",
    "MapError",
    "Profiles",
    "Settings",
    "configuration_space",
    "discretize",
    "entropy",
    "parse_map",
    "peak",
    "plan",
    "point_prior",
    "region_prior",
    "step",
    "uniform_prior",
    "visibility_profiles",
]

__version__ = "0.1.0"
