"""The shipped maps the tables plan on, named as the CLI names them, with the options each gets.

Every table loads its maps here, with :func:`blindloc.world.load` as ``blindloc plan MAP``
does, and labels each row with what to type after ``blindloc plan``: a row is what that
command prints (tests/test_tables.py runs one row of each table through the CLI).
"""

from __future__ import annotations

from pathlib import Path

from blindloc.world import World, load

#: The example maps, by the names ``blindloc maps`` lists.
MAPS = ["square", "lab", "two-holes", "jagged", "arms", "office", "turtlebot3-world"]

#: Robot radii (metres) the tables give a map on the command line (``-r``). The ROS map
#: carries no radius, so the CLI would plan for a Roomba's 0.17 m; its tables plan for the
#: TurtleBot3 Burger (0.105 m) its arena was mapped with, as the README says to.
RADIUS = {"turtlebot3-world": 0.105}


def world(name: str, cache: bool | str | Path = True) -> World:
    """Load a shipped map as ``blindloc plan`` does with the options of :func:`label`."""
    return load(name, robot_radius=RADIUS.get(name), cache=cache)


def label(name: str) -> str:
    """The map's cell in a table: its name and the options it was planned with."""
    radius = RADIUS.get(name)
    return name if radius is None else f"{name} -r {radius:g}"
