"""Map parsing and validation: every rejection of spec/map-format.md, and what is accepted."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from blindloc.errors import MapError
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import ROOMBA_RADIUS, Map, parse_map

MAPS = Path(__file__).resolve().parent.parent / "maps"
SHIPPED = sorted(MAPS.glob("*.yaml"))

SQUARE = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]
SQUARE_YAML = "outer: [[0, 0], [10, 0], [10, 10], [0, 10]]\n"


def rejects(data: str | bytes, pattern: str, line: int | None,
            source: str = "bad.yaml") -> MapError:
    """Parse ``data``, expect a MapError naming ``source`` and ``line``, matching ``pattern``."""
    where = re.escape(source) + (f":{line}" if line is not None else "")
    with pytest.raises(MapError, match=rf"^{where}: .*{pattern}") as info:
        parse_map(data, source)
    err = info.value
    assert err.source == source
    assert err.line == line
    assert re.search(pattern, err.detail), err.detail
    assert str(err) == (f"{source}:{line}: {err.detail}" if line is not None
                        else f"{source}: {err.detail}")
    return err


def signed_area(ring: np.ndarray) -> float:
    """Shoelace area: > 0 for a counter-clockwise ring."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def same_cycle(a: np.ndarray, b: list[list[float]]) -> bool:
    """True if ``a`` is ``b`` up to a rotation of the start vertex and a reversal."""
    b_arr = np.asarray(b, dtype=float)
    if a.shape != b_arr.shape:
        return False
    for cand in (b_arr, b_arr[::-1]):
        for k in range(len(cand)):
            if np.array_equal(a, np.roll(cand, k, axis=0)):
                return True
    return False


# ---------------------------------------------------------------------------- rejections


@pytest.mark.parametrize(("text", "ring", "distinct", "line"), [
    ("outer:\n  - [0, 0]\n  - [1, 0]\n", "outer", 2, 2),
    # The repeated closing vertex is dropped, leaving two.
    ("outer:\n  - [0, 0]\n  - [1, 0]\n  - [0, 0]\n", "outer", 2, 2),
    # Four vertices, two distinct, no two consecutive equal.
    ("outer:\n  - [0, 0]\n  - [1, 0]\n  - [0, 0]\n  - [1, 0]\n", "outer", 2, 2),
    ("outer:\n  - [5, 5]\n", "outer", 1, 2),
    (SQUARE_YAML + "holes:\n  - [[1, 1], [2, 2]]\n", r"holes\[0\]", 2, 3),
], ids=["two", "two-closed", "two-alternating", "one", "hole"])
def test_rejects_fewer_than_three_distinct_vertices(text: str, ring: str, distinct: int,
                                                    line: int) -> None:
    rejects(text, rf"{ring} has {distinct} distinct vertices; a ring needs at least 3", line)


def test_rejects_zero_length_edge_in_outer() -> None:
    text = "outer:\n  - [0, 0]\n  - [4, 0]\n  - [4, 0]\n  - [4, 4]\n  - [0, 4]\n"
    # The line is that of the repeated vertex (vertex 2, line 4).
    rejects(text, r"outer vertices 1 and 2 are the same point \[4\.0, 0\.0\]: zero-length edge",
            4)


def test_rejects_zero_length_edge_in_hole() -> None:
    text = SQUARE_YAML + ("holes:\n  - - [1, 1]\n    - [2, 1]\n    - [2, 2]\n    - [2, 2]\n"
                          "    - [1, 2]\n")
    rejects(text, r"holes\[0\] vertices 2 and 3 are the same point \[2\.0, 2\.0\]", 6)


def test_rejects_doubled_closing_vertex() -> None:
    # One closing repeat is dropped; a second one is a zero-length edge back to vertex 0.
    text = "outer:\n  - [0, 0]\n  - [4, 0]\n  - [4, 4]\n  - [0, 4]\n  - [0, 0]\n  - [0, 0]\n"
    rejects(text, r"outer vertices 4 and 0 are the same point \[0\.0, 0\.0\]", 2)


def test_rejects_self_intersecting_outer() -> None:
    # Bow-tie: edge 1-2 (4,0)-(1,3) crosses edge 3-0 (4,4)-(0,0) at (2,2).
    text = "outer:\n  - [0, 0]\n  - [4, 0]\n  - [1, 3]\n  - [4, 4]\n"
    rejects(text, r"outer intersects itself: edge 1-2 meets edge 3-0", 5)


def test_rejects_self_intersecting_hole() -> None:
    text = SQUARE_YAML + "holes:\n  - - [1, 1]\n    - [4, 1]\n    - [2, 3]\n    - [4, 4]\n"
    rejects(text, r"holes\[0\] intersects itself: edge 1-2 meets edge 3-0", 6)


def test_rejects_self_intersecting_ring_with_more_vertices() -> None:
    # Edge 3-4 (3,4)-(2,-1) dips through edge 0-1 (the bottom wall); so does edge 4-5.
    text = "outer:\n  - [0, 0]\n  - [4, 0]\n  - [4, 4]\n  - [3, 4]\n  - [2, -1]\n  - [0, 4]\n"
    rejects(text, r"outer intersects itself: edge 0-1 meets edge 3-4", 5)


@pytest.mark.parametrize("text", [
    "outer:\n  - [0, 0]\n  - [4, 0]\n  - [0, 4]\n  - [4, 4]\n",
    SQUARE_YAML + "holes:\n  - - [1, 1]\n    - [4, 1]\n    - [1, 4]\n    - [4, 4]\n",
], ids=["outer", "hole"])
def test_rejects_symmetric_bow_tie_as_self_intersecting(text: str) -> None:
    with pytest.raises(MapError, match="intersects itself"):
        parse_map(text, "bad.yaml")


def test_rejects_collinear_ring() -> None:
    rejects("outer:\n  - [0, 0]\n  - [1, 0]\n  - [2, 0]\n", r"outer has zero area", 2)


def test_rejects_hole_crossing_outer() -> None:
    text = SQUARE_YAML + "holes:\n  - [[8, 4], [11, 4], [11, 6], [8, 6]]\n"
    rejects(text, r"holes\[0\] crosses or touches outer near \[10, [46]\]", 3)


def test_rejects_hole_half_outside_outer() -> None:
    # Half in, half out: rejected whichever of the two messages is chosen.
    text = SQUARE_YAML + "holes:\n  - [[8, 4], [12, 4], [12, 6], [8, 6]]\n"
    rejects(text, r"holes\[0\] (crosses or touches|lies outside) outer", 3)


@pytest.mark.parametrize("hole", [
    "[[8, 4], [10, 4], [10, 6], [8, 6]]",  # shares part of the east wall
    "[[10, 5], [9, 6], [8, 5], [9, 4]]",  # one vertex on the east wall
    "[[0, 0], [2, 1], [1, 2]]",  # one vertex on a corner of outer
], ids=["edge", "vertex", "corner"])
def test_rejects_hole_touching_outer(hole: str) -> None:
    rejects(SQUARE_YAML + f"holes:\n  - {hole}\n", r"holes\[0\] crosses or touches outer near", 3)


def test_rejects_hole_outside_outer() -> None:
    text = SQUARE_YAML + ("holes:\n  - [[1, 1], [2, 1], [2, 2], [1, 2]]\n"
                          "  - [[20, 20], [21, 20], [21, 21], [20, 21]]\n")
    rejects(text, r"holes\[1\] lies outside outer", 4)


def test_rejects_hole_enclosing_outer() -> None:
    text = SQUARE_YAML + "holes:\n  - [[-1, -1], [11, -1], [11, 11], [-1, 11]]\n"
    with pytest.raises(MapError, match=r"holes\[0\]"):
        parse_map(text, "bad.yaml")


@pytest.mark.parametrize(("second", "verb"), [
    ("[[3, 3], [6, 3], [6, 6], [3, 6]]", "overlaps"),  # partial overlap
    ("[[2, 2], [3, 2], [3, 3], [2, 3]]", "overlaps"),  # inside the first hole
    ("[[0.5, 0.5], [5, 0.5], [5, 5], [0.5, 5]]", "overlaps"),  # encloses the first hole
], ids=["partial", "inside", "enclosing"])
def test_rejects_overlapping_holes(second: str, verb: str) -> None:
    text = SQUARE_YAML + f"holes:\n  - [[1, 1], [4, 1], [4, 4], [1, 4]]\n  - {second}\n"
    rejects(text, rf"holes\[1\] {verb} holes\[0\]", 4)


@pytest.mark.parametrize("second", [
    "[[4, 1], [6, 1], [6, 4], [4, 4]]",  # shared edge
    "[[4, 4], [6, 4], [6, 6], [4, 6]]",  # shared corner
    "[[4, 2], [6, 1], [6, 3]]",  # vertex on an edge
], ids=["edge", "corner", "vertex"])
def test_rejects_touching_holes(second: str) -> None:
    text = SQUARE_YAML + f"holes:\n  - [[1, 1], [4, 1], [4, 4], [1, 4]]\n  - {second}\n"
    rejects(text, r"holes\[1\] touches holes\[0\]", 4)


def test_rejects_touching_holes_names_the_later_hole() -> None:
    text = SQUARE_YAML + ("holes:\n  - [[7, 7], [8, 7], [8, 8], [7, 8]]\n"
                          "  - [[1, 1], [4, 1], [4, 4], [1, 4]]\n"
                          "  - [[4, 1], [6, 1], [6, 4], [4, 4]]\n")
    rejects(text, r"holes\[2\] touches holes\[1\]", 5)


@pytest.mark.parametrize(("value", "shown"), [
    ("abc", "'abc'"), ("'4'", "'4'"), ("true", "'true'"), ("~", "'~'"), ('"1.0"', "'1.0'"),
], ids=["word", "quoted", "bool", "null", "json-string"])
def test_rejects_non_numeric_coordinate(value: str, shown: str) -> None:
    text = f"outer:\n  - [0, 0]\n  - [4, {value}]\n  - [4, 4]\n"
    rejects(text, rf"outer vertex 1 y must be a number, got {re.escape(shown)}", 3)


def test_rejects_non_numeric_coordinate_in_hole() -> None:
    text = SQUARE_YAML + "holes:\n  - - [1, 1]\n    - [2, 1]\n    - [x, 2]\n"
    rejects(text, r"holes\[0\] vertex 2 x must be a number, got 'x'", 5)


@pytest.mark.parametrize("vertex", ["[1]", "[1, 2, 3]", "7", "{x: 1, y: 2}"],
                         ids=["short", "long", "scalar", "mapping"])
def test_rejects_vertex_that_is_not_a_pair(vertex: str) -> None:
    text = f"outer:\n  - [0, 0]\n  - {vertex}\n  - [4, 4]\n"
    rejects(text, r"outer vertex 1 must be an \[x, y\] pair", 3)


@pytest.mark.parametrize("nan", [".nan", ".NaN", ".NAN"])
def test_rejects_nan_coordinate_in_yaml(nan: str) -> None:
    text = f"outer:\n  - [0, 0]\n  - [4, 0]\n  - [{nan}, 4]\n"
    rejects(text, rf"outer vertex 2 x must be finite, got '{re.escape(nan)}'", 4)


def test_rejects_nan_coordinate_in_json() -> None:
    # YAML does not read JSON's NaN as a float: it is rejected as not a number.
    text = '{\n  "outer": [\n    [0, 0],\n    [4, NaN],\n    [4, 4]\n  ]\n}\n'
    rejects(text, r"outer vertex 1 y must be a number, got 'NaN'", 4, source="bad.json")


@pytest.mark.parametrize("inf", [".inf", "-.inf", "+.Inf", "1.0e+999", "-1.0e+400", "1e999"])
def test_rejects_infinite_coordinate(inf: str) -> None:
    text = f"outer:\n  - [0, 0]\n  - [4, 0]\n  - [{inf}, 4]\n"
    rejects(text, rf"outer vertex 2 x must be finite, got '{re.escape(inf)}'", 4)


def test_rejects_infinite_coordinate_in_json() -> None:
    text = '{"outer": [[0, 0],\n  [4, 0],\n  [4, 1.0e+999]]}'
    rejects(text, r"outer vertex 2 y must be finite", 3, source="bad.json")


def test_rejects_infinite_robot_radius() -> None:
    rejects(SQUARE_YAML + "robot_radius: .inf\n", r"robot_radius must be finite", 2)


@pytest.mark.parametrize(("key", "line"), [("colour: red", 3), ("Outer: []", 3)])
def test_rejects_unknown_top_level_key(key: str, line: int) -> None:
    text = f"name: x\n{SQUARE_YAML}{key}\n"
    name = key.split(":")[0]
    rejects(text, rf"unknown top-level key '{name}' \(valid: format, name, units, "
                  r"robot_radius, outer, holes\)", line)


def test_rejects_unknown_top_level_key_in_json() -> None:
    text = '{\n  "outer": [[0, 0], [4, 0], [4, 4]],\n  "hole": []\n}\n'
    rejects(text, r"unknown top-level key 'hole'", 3, source="bad.json")


def test_geojson_foreign_members_are_accepted() -> None:
    # RFC 7946 allows foreign members beside "type" and "coordinates".
    text = ('{"type": "Polygon",\n "coordinates": [[[0, 0], [4, 0], [4, 4], [0, 0]]],\n'
            ' "outer": 1}\n')
    assert parse_map(text, "ok.geojson").outer.shape == (3, 2)


@pytest.mark.parametrize("units", ["inch", "M", "metres", "km"])
def test_rejects_unknown_units(units: str) -> None:
    text = f"name: x\nunits: {units}\n{SQUARE_YAML}"
    rejects(text, rf"unknown units '{units}' \(valid: m, cm, mm\)", 2)


def test_rejects_unknown_format() -> None:
    rejects(f"format: blindloc.map/2\n{SQUARE_YAML}",
            r"unknown format 'blindloc.map/2' \(expected 'blindloc.map/1'\)", 1)


@pytest.mark.parametrize("value", ["-0.1", "-1", "-1.0e-9"])
def test_rejects_negative_robot_radius(value: str) -> None:
    rejects(f"{SQUARE_YAML}\nrobot_radius: {value}\n", r"robot_radius must be >= 0, got -", 3)


@pytest.mark.parametrize("radius", [-0.1, float("nan"), float("inf")])
def test_rejects_bad_robot_radius_override(radius: float) -> None:
    with pytest.raises(MapError, match=r"^bad\.yaml: robot radius must be a finite number "
                                       r">= 0") as info:
        parse_map(SQUARE_YAML, "bad.yaml", robot_radius=radius)
    assert info.value.line is None


def test_rejects_missing_outer() -> None:
    rejects("name: x\nholes: []\n", r"missing the 'outer' ring", None)


@pytest.mark.parametrize("text", ["", "# only a comment\n"], ids=["empty", "comment"])
def test_rejects_empty_file(text: str) -> None:
    rejects(text, r"empty file", None)


def test_rejects_non_mapping_top_level() -> None:
    rejects("- [0, 0]\n- [1, 0]\n", r"expected a mapping with an 'outer' ring", 1)


def test_rejects_non_utf8() -> None:
    rejects(b"name: caf\xe9\n" + SQUARE_YAML.encode(), r"not UTF-8 text \(byte 9\)", None)


@pytest.mark.parametrize(("text", "line"), [
    ("outer:\n  - [0, 0]\n  - [4, 0\n  - [4, 4]\n", 4),
    ("name: x\nouter: [[0, 0], [4, 0], [4, 4]]\n  foo: : bar\n", 3),
    ("name: x\n\touter: 1\n", 2),
    ('{"outer": [[0, 0], [4, 0], [4, 4]]\n "name": "x"}\n', 2),
    ("name: x\nname: y\nouter: [[0, 0], [4, 0], [4, 4]]\n", 2),
], ids=["unclosed-flow", "bad-indent", "tab", "json-missing-comma", "duplicate-key"])
def test_malformed_yaml_gives_map_error_with_line(text: str, line: int) -> None:
    with pytest.raises(MapError, match=rf"^bad\.yaml:{line}: ") as info:
        parse_map(text, "bad.yaml")
    assert info.value.line == line
    assert info.value.source == "bad.yaml"


# ---------------------------------------------------------------------------- configuration space

DUMBBELL = """name: dumbbell
robot_radius: 0.17
outer:
  - [0, 0]
  - [2, 0]
  - [2, 0.9]
  - [2.5, 0.9]
  - [2.5, 0]
  - [5.5, 0]
  - [5.5, 2]
  - [2.5, 2]
  - [2.5, 1.1]
  - [2, 1.1]
  - [2, 2]
  - [0, 2]
"""  # a 2 x 2 m and a 3 x 2 m room joined by a 0.5 m long, 0.2 m wide neck


@pytest.mark.parametrize("radius", [2.0, 3.0, 100.0])
def test_rejects_robot_radius_leaving_no_free_space(radius: float) -> None:
    m = parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\n", "room.yaml", robot_radius=radius)
    with pytest.raises(MapError, match=rf"^room\.yaml: a robot of radius {radius:g} m leaves "
                                       r"no free space in this map$") as info:
        configuration_space(m, 0.1)
    assert info.value.source == "room.yaml"


def test_rejects_robot_radius_from_file_leaving_no_free_space() -> None:
    m = parse_map(DUMBBELL.replace("0.17", "1.5"), "dumbbell.yaml")
    with pytest.raises(MapError, match=r"^dumbbell\.yaml: a robot of radius 1\.5 m leaves no "
                                       r"free space"):
        configuration_space(m, 0.1)


@pytest.mark.parametrize("radius", [None, 0.11])
def test_rejects_robot_radius_splitting_free_space(radius: float | None) -> None:
    m = parse_map(DUMBBELL, "dumbbell.yaml", robot_radius=radius)
    r = 0.17 if radius is None else radius
    with pytest.raises(MapError, match=rf"^dumbbell\.yaml: a robot of radius {r:g} m splits "
                                       r"the free space into 2 pieces") as info:
        configuration_space(m, 0.1)
    areas = [float(a) for a in re.findall(r"#\d area ([0-9.]+) m\^2", info.value.detail)]
    assert re.findall(r"#(\d) area", info.value.detail) == ["0", "1"]
    # Biggest first: the 3 x 2 m room, then the 2 x 2 m one, both eroded by r on every side.
    assert areas == pytest.approx([(3 - 2 * r) * (2 - 2 * r), (2 - 2 * r) ** 2], rel=0.01)
    assert info.value.detail.count(" near (") == 2


def test_dumbbell_is_one_piece_for_a_robot_that_fits_the_neck() -> None:
    m = parse_map(DUMBBELL, "dumbbell.yaml", robot_radius=0.09)
    c = configuration_space(m, 0.1)
    assert len(c.rings) == 1
    assert c.polygon().area == pytest.approx(8.47, abs=0.01)


# ---------------------------------------------------------------------------- accepted maps

TWO_HOLES_YAML = """# comment line
format: blindloc.map/1
name: two-holes
units: m
robot_radius: 0.25
outer:
  - [0.0, 0.0]
  - [6.0, 0.0]
  - [6.0, 4.0]
  - [0.0, 4.0]
holes:
  - [[1.0, 1.0], [1.0, 2.0], [2.0, 2.0], [2.0, 1.0]]
  - [[4.0, 1.0], [4.0, 3.0], [5.0, 2.0]]
"""


def test_parses_yaml() -> None:
    m = parse_map(TWO_HOLES_YAML, "maps/whatever.yaml")
    assert isinstance(m, Map)
    assert m.name == "two-holes"
    assert m.robot_radius == 0.25
    assert m.source == "maps/whatever.yaml"
    np.testing.assert_array_equal(m.outer, [[0, 0], [6, 0], [6, 4], [0, 4]])
    assert len(m.holes) == 2
    np.testing.assert_array_equal(m.holes[0], [[1, 1], [1, 2], [2, 2], [2, 1]])
    np.testing.assert_array_equal(m.holes[1], [[4, 1], [4, 3], [5, 2]])
    assert m.outer.dtype == np.float64
    assert not m.outer.flags.writeable
    assert m.polygon().area == pytest.approx(24 - 1 - 1)


def test_parses_json_like_yaml() -> None:
    doc = {"format": "blindloc.map/1", "name": "two-holes", "units": "m", "robot_radius": 0.25,
           "outer": [[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0]],
           "holes": [[[1.0, 1.0], [1.0, 2.0], [2.0, 2.0], [2.0, 1.0]],
                     [[4.0, 1.0], [4.0, 3.0], [5.0, 2.0]]]}
    text = json.dumps(doc, indent=2)
    from_json = parse_map(text, "room.json")
    from_yaml = parse_map(TWO_HOLES_YAML, "room.yaml")
    assert from_json.name == from_yaml.name == "two-holes"
    np.testing.assert_array_equal(from_json.outer, from_yaml.outer)
    for a, b in zip(from_json.holes, from_yaml.holes, strict=True):
        np.testing.assert_array_equal(a, b)
    assert from_json.robot_radius == 0.25
    assert from_json.sha256 != from_yaml.sha256


@pytest.mark.parametrize("number", ["1e-05", "1.5e3", "2E2", "-3e+1", "4.0e+0"])
def test_parses_json_exponent_numbers(number: str) -> None:
    # Python's json.dumps writes 1e-05: YAML 1.1 alone would read it as a string.
    text = f'{{"outer": [[0, 0], [{number}, 0], [0, 4]]}}'
    m = parse_map(text, "room.json")
    assert m.outer[1, 0] == float(number)


def test_name_defaults_to_file_stem() -> None:
    assert parse_map(SQUARE_YAML, "some/dir/kitchen.yaml").name == "kitchen"
    assert parse_map(SQUARE_YAML, "hall.json").name == "hall"


def test_name_of_stdin_map() -> None:
    assert parse_map(SQUARE_YAML, "<stdin>").name == "stdin"
    assert parse_map(SQUARE_YAML, "-").name == "stdin"


def test_robot_radius_defaults() -> None:
    assert parse_map(SQUARE_YAML, "a.yaml").robot_radius == 0.0
    assert parse_map(SQUARE_YAML, "a.yaml", default_radius=0.2).robot_radius == 0.2
    # A radius in the file wins over the default.
    text = SQUARE_YAML + "robot_radius: 0.1\n"
    assert parse_map(text, "a.yaml", default_radius=0.2).robot_radius == 0.1


GEOJSON_POLYGON = {
    "type": "Polygon",
    "coordinates": [
        [[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0], [0.0, 0.0]],
        [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0], [1.0, 1.0]],
    ],
}


def test_parses_geojson_polygon() -> None:
    m = parse_map(json.dumps(GEOJSON_POLYGON), "maps/room.geojson")
    assert m.name == "room"
    assert m.robot_radius == ROOMBA_RADIUS == 0.17
    np.testing.assert_array_equal(m.outer, [[0, 0], [6, 0], [6, 4], [0, 4]])
    assert len(m.holes) == 1
    assert same_cycle(m.holes[0], [[1, 1], [2, 1], [2, 2], [1, 2]])
    assert signed_area(m.holes[0]) == pytest.approx(-1.0)


def test_parses_geojson_polygon_with_altitudes() -> None:
    doc = {"type": "Polygon",
           "coordinates": [[[0, 0, 5], [4, 0, 5], [4, 4, 5], [0, 4, 5], [0, 0, 5]]]}
    m = parse_map(json.dumps(doc), "room.geojson")
    np.testing.assert_array_equal(m.outer, [[0, 0], [4, 0], [4, 4], [0, 4]])


def test_parses_geojson_feature_with_name() -> None:
    doc = {"type": "Feature", "properties": {"name": "ward 7", "floor": 2},
           "geometry": GEOJSON_POLYGON}
    m = parse_map(json.dumps(doc), "export.geojson")
    assert m.name == "ward 7"
    assert m.robot_radius == 0.17
    np.testing.assert_array_equal(m.outer, [[0, 0], [6, 0], [6, 4], [0, 4]])
    assert len(m.holes) == 1


def test_parses_geojson_feature_without_name() -> None:
    doc = {"type": "Feature", "properties": None, "geometry": GEOJSON_POLYGON}
    assert parse_map(json.dumps(doc), "export.geojson").name == "export"


def test_geojson_robot_radius_override() -> None:
    m = parse_map(json.dumps(GEOJSON_POLYGON), "room.geojson", robot_radius=0.3)
    assert m.robot_radius == 0.3


@pytest.mark.parametrize("doc", [
    {"type": "LineString", "coordinates": [[0, 0], [1, 1]]},
    {"type": "Feature", "geometry": {"type": "Point", "coordinates": [0, 0]}},
], ids=["linestring", "feature-point"])
def test_rejects_geojson_that_is_not_a_polygon(doc: dict[str, object]) -> None:
    rejects(json.dumps(doc), r"GeoJSON type '(LineString|Point)' is not a map", 1,
            source="bad.geojson")


def test_geojson_self_intersection_names_hole() -> None:
    doc = {"type": "Polygon", "coordinates": [
        [[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]],
        [[1, 1], [4, 1], [2, 3], [4, 4], [1, 1]]]}
    text = json.dumps(doc)
    rejects(text, r"holes\[0\] intersects itself", 1, source="bad.geojson")


@pytest.mark.parametrize(("units", "scale"), [("m", 1.0), ("cm", 0.01), ("mm", 0.001)])
def test_units_are_converted_to_metres(units: str, scale: float) -> None:
    text = (f"units: {units}\nrobot_radius: 17\nouter: [[0, 0], [600, 0], [600, 400], [0, 400]]\n"
            "holes:\n  - [[100, 100], [100, 200], [200, 200], [200, 100]]\n")
    m = parse_map(text, "room.yaml")
    np.testing.assert_allclose(m.outer, np.array([[0, 0], [600, 0], [600, 400], [0, 400]]) * scale,
                               rtol=1e-12)
    np.testing.assert_allclose(m.holes[0], np.array([[100, 100], [100, 200], [200, 200],
                                                     [200, 100]]) * scale, rtol=1e-12)
    assert m.robot_radius == pytest.approx(17 * scale, rel=1e-12)


def test_robot_radius_override_is_in_metres_whatever_the_units() -> None:
    text = "units: mm\nrobot_radius: 170\nouter: [[0, 0], [4000, 0], [4000, 4000], [0, 4000]]\n"
    assert parse_map(text, "room.yaml").robot_radius == pytest.approx(0.17)
    assert parse_map(text, "room.yaml", robot_radius=0.25).robot_radius == 0.25
    assert parse_map(text, "room.yaml", robot_radius=0.0).robot_radius == 0.0


def test_robot_radius_override_changes_configuration_space() -> None:
    text = "robot_radius: 0.5\nouter: [[0, 0], [4, 0], [4, 4], [0, 4]]\n"
    own = configuration_space(parse_map(text, "room.yaml"), 0.1)
    point = configuration_space(parse_map(text, "room.yaml", robot_radius=0.0), 0.1)
    assert own.polygon().area == pytest.approx(9.0)
    assert point.polygon().area == pytest.approx(16.0)


@pytest.mark.parametrize("closed", [False, True])
def test_closing_vertex_is_dropped(closed: bool) -> None:
    ring = "[[0, 0], [4, 0], [4, 4], [0, 4]" + (", [0, 0]]" if closed else "]")
    hole = "[[1, 1], [1, 2], [2, 2], [2, 1]" + (", [1, 1]]" if closed else "]")
    m = parse_map(f"outer: {ring}\nholes: [{hole}]\n", "room.yaml")
    np.testing.assert_array_equal(m.outer, [[0, 0], [4, 0], [4, 4], [0, 4]])
    np.testing.assert_array_equal(m.holes[0], [[1, 1], [1, 2], [2, 2], [2, 1]])


OUTER_CCW = [[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0]]
HOLE_CW = [[1.0, 1.0], [1.0, 2.0], [2.0, 2.0], [2.0, 1.0]]
HOLE2_CW = [[4.0, 1.0], [4.0, 3.0], [5.0, 2.0]]


@pytest.mark.parametrize("outer_ccw", [True, False])
@pytest.mark.parametrize("holes_ccw", [True, False])
def test_orientation_is_normalized(outer_ccw: bool, holes_ccw: bool) -> None:
    outer = OUTER_CCW if outer_ccw else OUTER_CCW[::-1]
    holes = [HOLE_CW[::-1], HOLE2_CW[::-1]] if holes_ccw else [HOLE_CW, HOLE2_CW]
    m = parse_map(json.dumps({"outer": outer, "holes": holes}), "room.json")
    assert signed_area(m.outer) == pytest.approx(24.0)
    assert same_cycle(m.outer, OUTER_CCW)
    assert [signed_area(h) for h in m.holes] == pytest.approx([-1.0, -1.0])
    assert same_cycle(m.holes[0], HOLE_CW)
    assert same_cycle(m.holes[1], HOLE2_CW)


def test_sha256_is_of_the_bytes() -> None:
    data = TWO_HOLES_YAML.encode()
    m = parse_map(data, "room.yaml")
    assert m.sha256 == hashlib.sha256(data).hexdigest()
    # A str is hashed as its UTF-8 bytes.
    assert parse_map(TWO_HOLES_YAML, "room.yaml").sha256 == m.sha256
    # Same geometry, other bytes: another identity.
    other = parse_map(data + b"# trailing comment\n", "room.yaml")
    np.testing.assert_array_equal(other.outer, m.outer)
    assert other.sha256 != m.sha256
    # The file name is not part of the identity.
    assert parse_map(data, "elsewhere/copy.yaml").sha256 == m.sha256


def test_utf8_bom_is_accepted_and_hashed() -> None:
    data = b"\xef\xbb\xbf" + SQUARE_YAML.encode()
    m = parse_map(data, "room.yaml")
    assert m.sha256 == hashlib.sha256(data).hexdigest()
    assert m.outer.shape == (4, 2)


def test_empty_holes_are_accepted() -> None:
    for holes in ("holes: []", "holes:", "holes: ~"):
        assert parse_map(f"{SQUARE_YAML}{holes}\n", "room.yaml").holes == ()


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_maps_parse(path: Path) -> None:
    data = path.read_bytes()
    m = parse_map(data, str(path))
    assert m.name == path.stem
    assert m.sha256 == hashlib.sha256(data).hexdigest()
    assert signed_area(m.outer) > 0
    assert all(signed_area(h) < 0 for h in m.holes)
    assert m.polygon().is_valid
    c = configuration_space(m, 0.1)
    assert 0 < c.polygon().area <= m.polygon().area


def test_rejects_coordinates_out_of_range() -> None:
    text = "outer:\n  - [0, 0]\n  - [1e20, 0]\n  - [0, 4]\n"
    rejects(text, r"outer vertex 1 \[1e\+20, 0\] is out of range", 3)
