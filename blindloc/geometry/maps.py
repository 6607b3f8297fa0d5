"""Read and validate map files (``spec/map-format.md``) into :class:`Map` values.

The parser works on the YAML node tree so that every rejection can name the line of the
offending ring or vertex. JSON is YAML, so one path reads both; GeoJSON ``Polygon`` and
``Feature`` objects are recognised by their ``type`` key.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field
from pathlib import PurePath

import numpy as np
import shapely
import yaml
from numpy.typing import NDArray
from shapely.geometry import LinearRing, Polygon

from blindloc.documents import too_deep
from blindloc.errors import MapError

FORMAT = "blindloc.map/1"
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
KEYS = ("format", "name", "units", "robot_radius", "outer", "holes")
_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
#: Largest coordinate accepted, in the file's units (10,000 km in metres).
MAX_COORD = 1e7
#: Radius of a Roomba, metres: the default for formats that carry no robot size.
ROOMBA_RADIUS = 0.17


@dataclass(frozen=True)
class Map:
    """A validated workspace W.

    Attributes
    ----------
    name : str
        The map's name (the file stem when the file gives none).
    outer : ndarray of shape (n, 2)
        Outer boundary in metres, counter-clockwise, no repeated closing vertex.
    holes : tuple of ndarray of shape (n_h, 2)
        Obstacles in metres, each clockwise.
    robot_radius : float
        Radius of the disk robot in metres; 0 for a point robot.
    sha256 : str
        SHA-256 of the map file's bytes: the map's identity in plans and caches.
    source : str
        Where the map came from, for messages.
    """

    name: str
    outer: NDArray[np.float64]
    holes: tuple[NDArray[np.float64], ...]
    robot_radius: float
    sha256: str
    source: str = field(default="<map>", compare=False)

    def polygon(self) -> Polygon:
        """Return W as a shapely polygon."""
        return Polygon(self.outer, [h for h in self.holes])


@dataclass(frozen=True)
class _Ring:
    name: str
    points: NDArray[np.float64]
    lines: tuple[int, ...]  # 1-based line of each vertex
    line: int


def parse_map(
    data: bytes | str,
    source: str = "<map>",
    robot_radius: float | None = None,
    default_radius: float = 0.0,
) -> Map:
    """Parse and validate a map file's contents.

    Parameters
    ----------
    data : bytes or str
        The file's contents (YAML, JSON or GeoJSON).
    source : str
        The file name, used in error messages and as the default map name.
    robot_radius : float, optional
        Robot radius in metres overriding the file's own (``--robot-radius``).
    default_radius : float
        Radius in metres for a blindloc map that gives none. GeoJSON always defaults to
        :data:`ROOMBA_RADIUS`.

    Returns
    -------
    Map
        The validated map, in metres.

    Raises
    ------
    MapError
        On any rejection listed in the map format, naming the file and line.

    Examples
    --------
    >>> m = parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]", "square.yaml")
    >>> m.name, m.outer.shape, m.robot_radius
    ('square', (4, 2), 0.0)
    """
    raw = data.encode() if isinstance(data, str) else data
    digest = hashlib.sha256(raw).hexdigest()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MapError(source, f"not UTF-8 text (byte {exc.start})") from None
    if too_deep(text):
        raise MapError(source, "not a map blindloc reads: nested too deeply")
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise MapError(source, f"not valid YAML/JSON: {problem}",
                       mark.line + 1 if mark else None) from None
    except RecursionError:
        raise MapError(source, "not a map blindloc reads: nested too deeply") from None
    if root is None:
        raise MapError(source, "empty file: expected a map with an 'outer' ring")
    if not isinstance(root, yaml.MappingNode):
        raise MapError(source, "expected a mapping with an 'outer' ring at the top level",
                       _line(root))
    top = _mapping(root, source)
    stem = PurePath(source).stem if source not in ("-", "<stdin>") else "stdin"
    if "type" in top:
        name, rings, scale, radius = _geojson(top, source, stem)
    else:
        name, rings, scale, radius = _blindloc(top, source, stem, default_radius)
    if robot_radius is not None:
        if not math.isfinite(robot_radius) or robot_radius < 0:
            raise MapError(source, f"robot radius must be a finite number >= 0, "
                                   f"got {robot_radius}")
        radius = robot_radius
    rings = [_Ring(r.name, r.points * scale, r.lines, r.line) for r in rings]
    outer, holes = _validate(rings, source)
    return Map(name=name, outer=outer, holes=tuple(holes), robot_radius=float(radius),
               sha256=digest, source=source)


def _line(node: yaml.Node) -> int:
    return int(node.start_mark.line) + 1


def _mapping(node: yaml.MappingNode, source: str) -> dict[str, yaml.Node]:
    out: dict[str, yaml.Node] = {}
    for key, value in node.value:
        if not isinstance(key, yaml.ScalarNode):
            raise MapError(source, "keys must be plain strings", _line(key))
        if key.value in out:
            raise MapError(source, f"duplicate key '{key.value}'", _line(key))
        out[key.value] = value
    return out


def _scalar(node: yaml.Node, source: str, what: str) -> object:
    if not isinstance(node, yaml.ScalarNode):
        raise MapError(source, f"{what} must be a single value", _line(node))
    return yaml.SafeLoader("").construct_object(node)  # type: ignore[no-untyped-call]


def _number(node: yaml.Node, source: str, what: str) -> float:
    value = _scalar(node, source, what)
    if isinstance(value, str) and getattr(node, "style", None) is None and _NUMBER.match(value):
        value = float(value)  # YAML 1.1 reads JSON's 1e-9 (no dot) as a string
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MapError(source, f"{what} must be a number, got {node.value!r}",  # type: ignore[attr-defined]
                       _line(node))
    try:
        x = float(value)
    except OverflowError:
        x = math.inf  # an integer too large for a float
    if not math.isfinite(x):
        raise MapError(source, f"{what} must be finite, got {node.value!r}"[:200],  # type: ignore[attr-defined]
                       _line(node))
    return x


def _string(node: yaml.Node, source: str, what: str) -> str:
    value = _scalar(node, source, what)
    if not isinstance(value, str):
        raise MapError(source, f"{what} must be a string", _line(node))
    return value


def _blindloc(
    top: dict[str, yaml.Node], source: str, stem: str, default_radius: float
) -> tuple[str, list[_Ring], float, float]:
    for key, node in top.items():
        if key not in KEYS:
            raise MapError(source, f"unknown top-level key '{key}' (valid: {', '.join(KEYS)})",
                           _line(node))
    if "format" in top:
        fmt = _string(top["format"], source, "format")
        if fmt != FORMAT:
            raise MapError(source, f"unknown format '{fmt}' (expected '{FORMAT}')",
                           _line(top["format"]))
    name = _string(top["name"], source, "name") if "name" in top else stem
    units = "m"
    if "units" in top:
        units = _string(top["units"], source, "units")
        if units not in UNITS:
            raise MapError(source, f"unknown units '{units}' (valid: m, cm, mm)",
                           _line(top["units"]))
    scale = UNITS[units]
    radius = default_radius
    if "robot_radius" in top:
        r = _number(top["robot_radius"], source, "robot_radius")
        if r < 0:
            raise MapError(source, f"robot_radius must be >= 0, got {r:g}",
                           _line(top["robot_radius"]))
        radius = r * scale
    if "outer" not in top:
        raise MapError(source, "missing the 'outer' ring")
    rings = [_ring(top["outer"], source, "outer", 2)]
    if "holes" in top:
        node = top["holes"]
        if isinstance(node, yaml.ScalarNode) and node.value in ("", "~", "null"):
            pass
        elif not isinstance(node, yaml.SequenceNode):
            raise MapError(source, "'holes' must be a list of rings", _line(node))
        else:
            rings += [_ring(h, source, f"holes[{i}]", 2) for i, h in enumerate(node.value)]
    return name, rings, scale, radius


def _geojson(
    top: dict[str, yaml.Node], source: str, stem: str
) -> tuple[str, list[_Ring], float, float]:
    kind = _string(top["type"], source, "type")
    name = stem
    if kind == "Feature":
        if "properties" in top and isinstance(top["properties"], yaml.MappingNode):
            props = _mapping(top["properties"], source)
            if "name" in props:
                name = _string(props["name"], source, "properties.name")
        if "geometry" not in top or not isinstance(top["geometry"], yaml.MappingNode):
            raise MapError(source, "GeoJSON Feature needs a Polygon 'geometry'", _line(top["type"]))
        geometry = _mapping(top["geometry"], source)
        if "type" not in geometry:
            raise MapError(source, "GeoJSON geometry has no 'type'", _line(top["geometry"]))
        kind = _string(geometry["type"], source, "geometry.type")
        top = geometry
    if kind != "Polygon":
        raise MapError(source, f"GeoJSON type '{kind}' is not a map (expected Polygon or a "
                               "Feature holding one)", _line(top["type"]))
    coords = top.get("coordinates")
    if not isinstance(coords, yaml.SequenceNode) or not coords.value:
        raise MapError(source, "GeoJSON Polygon needs a non-empty 'coordinates' list of rings",
                       _line(top["type"]))
    rings = [_ring(r, source, "outer" if i == 0 else f"holes[{i - 1}]", 3)
             for i, r in enumerate(coords.value)]
    return name, rings, 1.0, ROOMBA_RADIUS


def _ring(node: yaml.Node, source: str, name: str, max_dim: int) -> _Ring:
    if not isinstance(node, yaml.SequenceNode):
        raise MapError(source, f"{name} must be a list of [x, y] vertices", _line(node))
    points: list[tuple[float, float]] = []
    lines: list[int] = []
    for j, vertex in enumerate(node.value):
        what = f"{name} vertex {j}"
        if not isinstance(vertex, yaml.SequenceNode) or not 2 <= len(vertex.value) <= max_dim:
            raise MapError(source, f"{what} must be an [x, y] pair", _line(vertex))
        x = _number(vertex.value[0], source, f"{what} x")
        y = _number(vertex.value[1], source, f"{what} y")
        if max(abs(x), abs(y)) > MAX_COORD:
            raise MapError(source, f"{what} [{x:g}, {y:g}] is out of range (coordinates "
                                   f"must lie within +-{MAX_COORD:g})", _line(vertex))
        points.append((x, y))
        lines.append(_line(vertex))
    if len(points) > 1 and points[0] == points[-1]:
        points.pop()
        lines.pop()
    for j in range(len(points)):
        nxt = (j + 1) % len(points)
        if len(points) > 1 and points[j] == points[nxt]:
            raise MapError(source, f"{name} vertices {j} and {nxt} are the same point "
                                   f"{list(points[j])}: zero-length edge", lines[nxt])
    if len(set(points)) < 3:
        raise MapError(source, f"{name} has {len(set(points))} distinct vertices; a ring needs "
                               "at least 3", _line(node))
    return _Ring(name, np.array(points, dtype=np.float64), tuple(lines), _line(node))


def _validate(rings: list[_Ring], source: str) -> tuple[NDArray[np.float64],
                                                       list[NDArray[np.float64]]]:
    for ring in rings:
        _check_simple(ring, source)
    outer = rings[0]
    outer_poly = Polygon(outer.points)
    outer_ring = LinearRing(outer.points)
    shells: list[tuple[_Ring, Polygon]] = []
    for hole in rings[1:]:
        hole_poly = Polygon(hole.points)
        hole_ring = LinearRing(hole.points)
        if hole_ring.intersects(outer_ring):
            x, y = hole_ring.intersection(outer_ring).representative_point().coords[0]
            raise MapError(source, f"{hole.name} crosses or touches outer near "
                                   f"[{x:g}, {y:g}]", hole.line)
        if not outer_poly.contains(hole_poly):
            where = "encloses outer" if hole_poly.contains(outer_poly) else "lies outside outer"
            raise MapError(source, f"{hole.name} {where}", hole.line)
        for other, other_poly in shells:
            if hole_poly.intersects(other_poly):
                verb = "overlaps" if hole_poly.intersection(other_poly).area > 0 else "touches"
                raise MapError(source, f"{hole.name} {verb} {other.name}", hole.line)
        shells.append((hole, hole_poly))
    return _oriented(outer.points, ccw=True), [_oriented(h.points, ccw=False) for h in rings[1:]]


def _oriented(points: NDArray[np.float64], ccw: bool) -> NDArray[np.float64]:
    out = points if LinearRing(points).is_ccw == ccw else points[::-1]
    out = np.ascontiguousarray(out, dtype=np.float64)
    out.setflags(write=False)
    return out


def _check_simple(ring: _Ring, source: str) -> None:
    p = ring.points
    d = p - p[0]
    cross = d[1:, 0, None] * d[None, 1:, 1] - d[1:, 1, None] * d[None, 1:, 0]
    if np.all(cross == 0):
        raise MapError(source, f"{ring.name} has zero area (all vertices collinear)", ring.line)
    if LinearRing(p).is_simple:
        return
    # Name the first pair of edges that meet where they should not, for the message.
    n = len(p)
    edges = shapely.linestrings(np.stack([p, np.roll(p, -1, axis=0)], axis=1))
    left, right = shapely.STRtree(edges).query(edges, predicate="intersects")
    for i, j in sorted(zip(left.tolist(), right.tolist(), strict=True)):
        if j <= i:
            continue
        adjacent = j == i + 1 or (i == 0 and j == n - 1)
        if adjacent and shapely.intersection(edges[i], edges[j]).length == 0:
            continue
        raise MapError(source, f"{ring.name} intersects itself: edge {i}-{(i + 1) % n} "
                               f"meets edge {j}-{(j + 1) % n}", ring.lines[j])
    raise MapError(source, f"{ring.name} intersects itself", ring.line)
