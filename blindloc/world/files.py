"""Reading map and plan files: polygon maps, GeoJSON, ROS map_server maps, and stdin.

This and :mod:`blindloc.world.world` are the only modules of the package that read files.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from blindloc.errors import InputError, MapError
from blindloc.maps import ROOMBA_RADIUS, Map, parse_map
from blindloc.rosmap import (
    Underlay,
    free_region,
    is_ros_map,
    map_text,
    occupancy,
    parse_meta,
    polygonize,
    ros_sha256,
)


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


def read_map(path: str, robot_radius: float | None = None) -> Map:
    """Read and parse a map file, ``-`` for stdin; a ROS map_server yaml is converted.

    Parameters
    ----------
    path : str
        A polygon map (YAML or JSON), a GeoJSON polygon, a ROS ``map.yaml``, or ``-``.
    robot_radius : float, optional
        Metres; overrides the map's own radius.

    Returns
    -------
    Map
        The map, its ``sha256`` that of the file's bytes (for a ROS map: the yaml's and the
        image's).
    """
    return read_map_file(path, robot_radius)[0]


def read_map_file(path: str, robot_radius: float | None) -> tuple[Map, Underlay | None]:
    """Return the map and, for a ROS map, the occupancy grid it was traced from."""
    if path == "-":
        return parse_map(sys.stdin.buffer.read(), "<stdin>", robot_radius), None
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MapError(path, f"cannot read the map: {exc.strerror or exc}") from None
    if Path(path).suffix.lower() in (".yaml", ".yml") and is_ros_map(data.decode("utf-8",
                                                                                  "replace")):
        world, _, grid = read_ros_map(path, data, robot_radius)
        return world, grid
    return parse_map(data, path, robot_radius), None


def read_ros_map(path: str, data: bytes, robot_radius: float | None,
                 simplify: float | None = None, min_hole_area: float | None = None,
                 region: tuple[float, float] | None = None, unknown_free: bool = False
                 ) -> tuple[Map, str, Underlay]:
    """Convert a ROS map (yaml + image) to a polygon map.

    Parameters
    ----------
    path : str
        The yaml's path (the image's is relative to it).
    data : bytes
        The yaml's bytes.
    robot_radius : float, optional
        Metres (default: 0.17, a Roomba).
    simplify : float, optional
        Outline simplification tolerance, metres (default: one pixel).
    min_hole_area : float, optional
        Obstacles smaller than this (square metres) are dropped (default: 4 pixels).
    region : tuple of float, optional
        Keep the free region around this point, metres (default: the largest).
    unknown_free : bool
        Treat unknown pixels as free.

    Returns
    -------
    tuple of (Map, str, Underlay)
        The map, its polygon-map YAML text, and the occupancy grid it was traced from.
    """
    meta = parse_meta(data.decode("utf-8", "replace"), path)
    image_path = Path(path).parent / meta.image
    try:
        image = image_path.read_bytes()
    except OSError as exc:
        raise MapError(path, f"cannot read the image {image_path}: "
                             f"{exc.strerror or exc}") from None
    grid = occupancy(meta, image, path)
    mask = free_region(grid, meta, path, region, unknown_free)
    tolerance = meta.resolution if simplify is None else simplify
    speck = 4 * meta.resolution ** 2 if min_hole_area is None else min_hole_area
    if tolerance < 0 or speck < 0:
        raise InputError("--simplify and --min-hole-area must be >= 0")
    poly = polygonize(mask, meta, tolerance, speck)
    name = Path(path).parent.name if Path(path).stem == "map" else Path(path).stem
    radius = ROOMBA_RADIUS if robot_radius is None else robot_radius
    text = map_text(poly, meta, name or "ros-map", radius)
    try:
        world = parse_map(text, path, robot_radius)
    except MapError as exc:
        # The lines would be those of the generated polygons, not of the user's yaml.
        raise MapError(path, f"the polygons traced from {meta.image} are not a valid map "
                             f"({exc.detail}); try other --simplify or --min-hole-area "
                             "values with blindloc convert") from None
    under = Underlay(grid=grid, resolution=meta.resolution, origin=meta.origin)
    return replace(world, sha256=ros_sha256(data, image)), text, under


def convert_ros_map(path: str, robot_radius: float | None = None, simplify: float | None = None,
                    min_hole_area: float | None = None,
                    region: tuple[float, float] | None = None, unknown_free: bool = False
                    ) -> tuple[Map, str]:
    """Read a ROS map_server yaml and return it as a polygon map and that map's YAML text.

    The options are those of :func:`read_ros_map`.

    Raises
    ------
    MapError
        The file is unreadable or not a ROS map_server yaml.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MapError(path, f"cannot read the map: {exc.strerror or exc}") from None
    if not is_ros_map(data.decode("utf-8", "replace")):
        raise MapError(path, "not a ROS map_server yaml (it needs 'image' and 'resolution')")
    world, text, _ = read_ros_map(path, data, robot_radius, simplify, min_hole_area, region,
                                  unknown_free)
    return world, text
