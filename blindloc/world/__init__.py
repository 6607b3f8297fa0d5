"""The one way from a map file to everything blindloc computes: map, C-space, cells, caches.

:func:`load` reads a polygon map (YAML, JSON), a GeoJSON polygon or a ROS map_server
``map.yaml`` (``-`` is standard input), builds the configuration space of the disk robot
and its cells, and returns a :class:`World` that serves the visibility profiles and the path
geometry lazily, from the cache when a sound entry exists. Every command, the benchmarks and
the Python API get them from here; with the CLI, this is the only part of blindloc that
touches files (:mod:`~blindloc.world.files` reads them, :mod:`~blindloc.world.world` keeps
the caches, :mod:`~blindloc.world.plans` pairs a plan file with its map,
:mod:`~blindloc.world.terms` reads what a simulation needs from a plan,
:mod:`~blindloc.world.bundled` finds the example maps by name).
"""

from blindloc.world.bundled import BundledMap, bundled_maps, maps_dir, resolve_map
from blindloc.world.files import (
    MapOptions,
    convert_ros_map,
    read_map,
    read_robot,
    read_ros_map,
    read_text,
)
from blindloc.world.plans import PlanRun, load_plan, plan
from blindloc.world.terms import plan_terms
from blindloc.world.world import World, load

__all__ = ["BundledMap", "MapOptions", "PlanRun", "World", "bundled_maps", "convert_ros_map",
           "load", "load_plan", "maps_dir", "plan", "plan_terms", "read_map", "read_robot",
           "read_ros_map", "read_text", "resolve_map"]
