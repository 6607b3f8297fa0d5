"""Reading map and plan files: polygon maps, GeoJSON, ROS map_server maps, and stdin.

This and :mod:`blindloc.world.world` are the only modules of the package that read files.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import shapely.errors

from blindloc.errors import InputError, MapError
from blindloc.geometry.maps import ROOMBA_RADIUS, Map, parse_map
from blindloc.geometry.pieces import Piece
from blindloc.geometry.rosmap import (
    Underlay,
    free_region,
    is_ros_map,
    map_text,
    occupancy,
    parse_meta,
    polygonize,
    ros_sha256,
)
from blindloc.robot.profile import RobotProfile, parse_profile
from blindloc.world.bundled import is_name, resolve_map, resolve_robot, shipped_robots


def read_text(path: str, what: str) -> tuple[str, str]:
    """Return the text of a file (``-``: stdin) and the name to use in messages.

    Raises
    ------
    InputError
        The file cannot be read or is not UTF-8; the message names it and says why.
    """
    if path == "-":
        return sys.stdin.read(), "<stdin>"
    try:
        return Path(path).read_text(encoding="utf-8"), path
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise InputError(f"{path}: cannot read the {what}: {reason}") from None


def read_robot(path: str) -> RobotProfile:
    """Read a robot profile (``-``: stdin), or the shipped one it names (``create2``).

    Calibration files of earlier releases load too, as their model's nominal profile with
    what they measured.
    """
    found = resolve_robot(path)
    if found == path and is_name(path) and not Path(path).exists():
        names = ", ".join(shipped_robots()) or "none in this install"
        raise InputError(f"{path}: no such robot profile (a file, or a shipped one: {names})")
    return parse_profile(*read_text(found, "robot profile"))


@dataclass(frozen=True)
class MapOptions:
    """How a map file becomes C: the piece of free space to keep, how a ROS grid is traced.

    Attributes
    ----------
    region : tuple of float, optional
        A point (metres) in the piece of free space to keep (default: the largest piece).
    unknown_free : bool
        ROS maps: treat unknown pixels as free.
    simplify : float, optional
        ROS maps: outline simplification tolerance, metres (default: one pixel).
    min_hole_area : float, optional
        ROS maps: drop obstacles smaller than this, square metres (default: 4 pixels).
    """

    region: tuple[float, float] | None = None
    unknown_free: bool = False
    simplify: float | None = None
    min_hole_area: float | None = None

    def __post_init__(self) -> None:
        for name in ("simplify", "min_hole_area"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise InputError(f"--{name.replace('_', '-')} must be a number >= 0, "
                                 f"got {value:g}")
        if self.region is not None and not all(math.isfinite(v) for v in self.region):
            raise InputError(f"--region must be two finite numbers, got {self.region}")

    @property
    def traces(self) -> bool:
        """Whether any option for tracing a ROS grid is set."""
        return self.unknown_free or self.simplify is not None or self.min_hole_area is not None

    def record(self) -> dict[str, Any]:
        """Return the options as a JSON object (for plans and cache keys; None: default)."""
        return {"region": None if self.region is None else list(self.region),
                "unknown_free": self.unknown_free, "simplify": self.simplify,
                "min_hole_area": self.min_hole_area}

    @classmethod
    def from_record(cls, doc: Any, source: str) -> MapOptions:
        """Read options written by :meth:`record` (a plan's ``map.options``; absent: none)."""
        if doc is None:
            return cls()
        try:
            region = doc.get("region")
            return cls(region=None if region is None else (float(region[0]), float(region[1])),
                       unknown_free=bool(doc.get("unknown_free", False)),
                       simplify=_maybe(doc.get("simplify")),
                       min_hole_area=_maybe(doc.get("min_hole_area")))
        except (AttributeError, TypeError, ValueError, IndexError, KeyError):
            raise InputError(f"{source}: map.options must be an object like "
                             f"{cls().record()}, got {doc!r}") from None


def _maybe(value: Any) -> float | None:
    return None if value is None else float(value)


def read_map(path: str, robot_radius: float | None = None,
             options: MapOptions | None = None) -> Map:
    """Read and parse a map file, ``-`` for stdin; a ROS map_server yaml is converted.

    Parameters
    ----------
    path : str
        A polygon map (YAML or JSON), a GeoJSON polygon, a ROS ``map.yaml``, or ``-``.
    robot_radius : float, optional
        Metres; overrides the map's own radius.
    options : MapOptions, optional
        The region to keep and, for a ROS map, how to trace it.

    Returns
    -------
    Map
        The map, its ``sha256`` that of the file's bytes (for a ROS map: the yaml's and the
        image's).
    """
    return read_map_file(resolve_map(path), robot_radius, options)[0]


def read_map_file(path: str, robot_radius: float | None, options: MapOptions | None = None
                  ) -> tuple[Map, Underlay | None, tuple[Piece, ...]]:
    """Return the map, a ROS map's occupancy grid, and the free regions its tracing dropped.

    ``path`` is a file or ``-``: an example map's name is resolved by the caller.
    """
    o = options or MapOptions()
    if path == "-":
        data, source = sys.stdin.buffer.read(), "<stdin>"
    else:
        source = path
        try:
            data = Path(path).read_bytes()
        except OSError as exc:
            raise MapError(path, _unreadable(path, exc)) from None
        if Path(path).suffix.lower() in (".yaml", ".yml") and is_ros_map(
                data.decode("utf-8", "replace")):
            world, _, grid, dropped = read_ros_map(path, data, robot_radius, o)
            return world, grid, dropped
    if o.traces:
        raise InputError(f"{source}: --unknown-free, --simplify and --min-hole-area are for "
                         "ROS occupancy-grid maps; this is a polygon map")
    return parse_map(data, source, robot_radius), None, ()


def _unreadable(path: str, exc: OSError) -> str:
    reason = f"cannot read the map: {exc.strerror or exc}"
    if isinstance(exc, FileNotFoundError) and is_name(path):
        return f"{reason}, and no example map has that name (blindloc maps lists them)"
    return reason


def read_ros_map(path: str, data: bytes, robot_radius: float | None,
                 options: MapOptions | None = None
                 ) -> tuple[Map, str, Underlay, tuple[Piece, ...]]:
    """Convert a ROS map (yaml + image) to a polygon map.

    Parameters
    ----------
    path : str
        The yaml's path (the image's is relative to it).
    data : bytes
        The yaml's bytes.
    robot_radius : float, optional
        Metres (default: 0.17, a Roomba).
    options : MapOptions, optional
        The region to keep and how to trace the grid.

    Returns
    -------
    tuple of (Map, str, Underlay, tuple of Piece)
        The map, its polygon-map YAML text, the occupancy grid it was traced from, and the
        free regions that could hold the robot but were dropped (not connected to the one
        kept), largest first.
    """
    o = options or MapOptions()
    meta = parse_meta(data.decode("utf-8", "replace"), path)
    image_path = Path(path).parent / meta.image
    try:
        image = image_path.read_bytes()
    except OSError as exc:
        raise MapError(path, f"cannot read the image {image_path}: "
                             f"{exc.strerror or exc}") from None
    grid = occupancy(meta, image, path)
    radius = ROOMBA_RADIUS if robot_radius is None else robot_radius
    mask, dropped = free_region(grid, meta, path, o.region, o.unknown_free, radius)
    tolerance = meta.resolution if o.simplify is None else o.simplify
    speck = 4 * meta.resolution ** 2 if o.min_hole_area is None else o.min_hole_area
    try:
        poly = polygonize(mask, meta, tolerance, speck)
    except shapely.errors.GEOSException as exc:
        # GEOS gives up on outlines it cannot node: say so on one line, with what to try.
        raise MapError(path, f"cannot trace the free space of {meta.image} ({exc}); try "
                             "other --simplify or --min-hole-area values") from None
    name = Path(path).parent.name if Path(path).stem == "map" else Path(path).stem
    text = map_text(poly, meta, name or "ros-map", radius)
    try:
        world = parse_map(text, path, robot_radius)
    except MapError as exc:
        # The lines would be those of the generated polygons, not of the user's yaml.
        raise MapError(path, f"the polygons traced from {meta.image} are not a valid map "
                             f"({exc.detail}); try other --simplify or --min-hole-area "
                             "values with blindloc convert") from None
    under = Underlay(grid=grid, resolution=meta.resolution, origin=meta.origin)
    return replace(world, sha256=ros_sha256(data, image)), text, under, dropped


def convert_ros_map(path: str, robot_radius: float | None = None,
                    options: MapOptions | None = None) -> tuple[Map, str]:
    """Read a ROS map_server yaml and return it as a polygon map and that map's YAML text.

    The options are those of :func:`read_ros_map`.

    Raises
    ------
    MapError
        The file is unreadable or not a ROS map_server yaml.
    """
    path = resolve_map(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MapError(path, _unreadable(path, exc)) from None
    if not is_ros_map(data.decode("utf-8", "replace")):
        raise MapError(path, "not a ROS map_server yaml (it needs 'image' and 'resolution')")
    world, text, _, _ = read_ros_map(path, data, robot_radius, options)
    return world, text
