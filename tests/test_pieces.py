"""Free space in pieces (issue 14): pockets dropped with a warning, a real choice is an error.

Polygon maps and ROS occupancy grids alike, through the core, ``world.load`` and the CLI; and
the map options (``--region`` and the ROS tracing options) carried by a plan.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from blindloc.cli import main
from blindloc.errors import InputError, MapError
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.pieces import ABOUT_AS_LARGE
from blindloc.world import MapOptions, load
from tests.test_rosmap import rasterize, ros_files

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")

#: A 4 x 4 m room with a closet (1 x 1 m) behind a 0.2 m opening: too narrow for r = 0.17.
CLOSET = ("robot_radius: 0.17\nouter: [[0, 0], [4, 0], [4, 1.9], [4.1, 1.9], [4.1, 1.5], "
          "[5.1, 1.5], [5.1, 2.5], [4.1, 2.5], [4.1, 2.1], [4, 2.1], [4, 4], [0, 4]]\n")
#: A pillar shaped like a U, open towards the wall 0.2 m away: a pocket behind it.
PILLAR = ("robot_radius: 0.17\nouter: [[0, 0], [5, 0], [5, 4], [0, 4]]\n"
          "holes: [[[1, 0.2], [1.3, 0.2], [1.3, 1.2], [2.7, 1.2], [2.7, 0.2], [3, 0.2], "
          "[3, 1.5], [1, 1.5]]]\n")
#: Two 3 x 3 m rooms joined by a 0.2 m gap the robot cannot pass.
TWINS = ("robot_radius: 0.17\nouter: [[0, 0], [3, 0], [3, 1.4], [3.2, 1.4], [3.2, 0], "
         "[6.2, 0], [6.2, 3], [3.2, 3], [3.2, 1.6], [3, 1.6], [3, 3], [0, 3]]\n")


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, ANSI.sub("", out), ANSI.sub("", err)


@pytest.fixture(autouse=True)
def _env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("COLUMNS", "200")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg-cache"))


def cspace(text: str, region: tuple[float, float] | None = None):  # type: ignore[no-untyped-def]
    return configuration_space(parse_map(text, "room.yaml"), 0.05, region)


@pytest.mark.parametrize(("text", "pocket"), [(CLOSET, (4.6, 2.0)), (PILLAR, (2.0, 0.6))],
                         ids=["closet", "pillar"])
def test_a_pocket_is_dropped_and_named(text: str, pocket: tuple[float, float]) -> None:
    c = cspace(text)
    assert len(c.dropped) == 1
    piece = c.dropped[0]
    poly = c.polygon()
    # The room is kept; the pocket is the piece dropped, named by a point inside it.
    assert poly.area > 10 and not poly.buffer(0.05).contains(Polygon.from_bounds(
        pocket[0] - 0.01, pocket[1] - 0.01, pocket[0] + 0.01, pocket[1] + 0.01))
    assert 0 < piece.area < ABOUT_AS_LARGE * poly.area
    assert abs(piece.point[0] - pocket[0]) < 0.6 and abs(piece.point[1] - pocket[1]) < 0.6
    # Its point chooses it: the pocket alone is then C, and the room is dropped.
    alone = cspace(text, piece.point)
    assert alone.polygon().area == pytest.approx(piece.area, rel=1e-2)   # arcs re-cut
    assert [p.area for p in alone.dropped] == [pytest.approx(poly.area, rel=1e-2)]


def test_two_rooms_about_as_large_are_an_error_naming_both() -> None:
    with pytest.raises(MapError) as caught:
        cspace(TWINS)
    text = str(caught.value)
    assert "2 pieces" in text and "2 of them large" in text and "choose one with --region" in text
    points = [tuple(map(float, m)) for m in re.findall(r"--region (-?[\d.]+),(-?[\d.]+)\)",
                                                       text)]
    assert len(points) == 2
    # Each point named picks its own room.
    sides = sorted(float(cspace(TWINS, p).polygon().centroid.x) < 3.1 for p in points)
    assert sides == [False, True]


@pytest.mark.parametrize(("region", "left"), [((1.5, 1.5), True), ((4.7, 1.5), False)])
def test_region_picks_either_room(region: tuple[float, float], left: bool) -> None:
    c = cspace(TWINS, region)
    xs = np.concatenate(c.rings)[:, 0]
    assert (xs.max() < 3.0) if left else (xs.min() > 3.2)
    assert len(c.dropped) == 1 and c.dropped[0].area == pytest.approx(c.polygon().area, 1e-3)


@pytest.mark.parametrize("region", [(3.1, 1.5), (20.0, 20.0), (0.05, 0.05)],
                         ids=["in-the-gap", "far-away", "too-near-a-wall"])
def test_a_region_point_in_no_piece_is_a_clear_error(region: tuple[float, float]) -> None:
    with pytest.raises(MapError, match=r"--region .* is not in the free space of a robot of "
                                       r"radius 0.17 m \(the nearest piece, area .* m\^2 near"):
        cspace(TWINS, region)


def test_a_region_in_an_unsplit_map_keeps_it_whole() -> None:
    whole = cspace(CLOSET.replace("robot_radius: 0.17", "robot_radius: 0.05"), (1.0, 1.0))
    assert whole.dropped == ()


def test_cli_warns_once_per_dropped_piece_on_stderr_and_quiet_silences_it(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = tmp_path / "closet.yaml"
    path.write_text(CLOSET)
    code, out, err = run(capsys, "discretize", path, "--json")
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert code == 0 and len(warnings) == 1
    assert "dropped a piece of free space the robot cannot reach: area" in warnings[0]
    assert json.loads(out)["pieces_dropped"] == 1 and "warning" not in out
    code, out, err = run(capsys, "discretize", path, "--json", "-q")
    assert code == 0 and err == "" and json.loads(out)["pieces_dropped"] == 1


def test_cli_error_for_twin_rooms_then_region(capsys: pytest.CaptureFixture[str],
                                              tmp_path: Path) -> None:
    path = tmp_path / "twins.yaml"
    path.write_text(TWINS)
    code, out, err = run(capsys, "discretize", path)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 1 and out == "" and len(lines) == 1 and "--region" in lines[0]
    code, _, err = run(capsys, "discretize", path, "--region", "4.7,1.5")
    assert code == 0 and "dropped a piece" in err


def grid_with_rooms(tmp_path: Path, gap: float) -> Path:
    """A ROS map of two 3 x 3 m rooms joined by a corridor ``gap`` metres wide, 0.05 m pixels."""
    shape = Polygon([(0, 0), (3, 0), (3, 1.5 - gap / 2), (3.2, 1.5 - gap / 2), (3.2, 0),
                     (6.2, 0), (6.2, 3), (3.2, 3), (3.2, 1.5 + gap / 2), (3, 1.5 + gap / 2),
                     (3, 3), (0, 3)])
    pixels, origin = rasterize(shape, 0.05)
    return ros_files(tmp_path, pixels, (origin[0], origin[1], 0.0), 0.05)


def test_ros_grid_with_two_large_regions_needs_a_region(tmp_path: Path) -> None:
    yaml_path = grid_with_rooms(tmp_path, 0.0)   # two rooms, no corridor: two pixel regions
    with pytest.raises(MapError, match="2 of them large.*--region"):
        load(yaml_path, cache=False)
    w = load(yaml_path, cache=False, options=MapOptions(region=(4.7, 1.5)))
    assert np.concatenate(w.cspace.rings)[:, 0].min() > 3.0
    assert len(w.dropped) == 1 and w.dropped[0].area == pytest.approx(9, rel=0.1)


def test_ros_grid_gap_narrower_than_the_robot_drops_at_erosion(tmp_path: Path) -> None:
    yaml_path = grid_with_rooms(tmp_path, 0.2)   # one pixel region, split by the erosion
    with pytest.raises(MapError, match="2 of them large"):
        load(yaml_path, cache=False)
    assert len(load(yaml_path, cache=False, options=MapOptions(region=(1.5, 1.5))).dropped) == 1


def test_ros_options_on_a_polygon_map_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "closet.yaml"
    path.write_text(CLOSET)
    with pytest.raises(InputError, match="are for ROS occupancy-grid maps"):
        load(path, cache=False, options=MapOptions(unknown_free=True))


def test_a_plan_made_with_region_replays_without_repeating_it(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = tmp_path / "twins.yaml"
    path.write_text(TWINS)
    plan = tmp_path / "plan.json"
    code, _, _ = run(capsys, "plan", path, "--region", "4.7,1.5", "--max-steps", "12",
                     "-o", plan, "-q")
    doc = json.loads(plan.read_text())
    assert code in (0, 3) and doc["map"]["options"]["region"] == [4.7, 1.5]
    assert doc["result"]["point"][0] > 3.2       # the plan ends in the room it was made for
    code, out, _ = run(capsys, "simulate", plan, "--map", path, "--trials", "300", "--json")
    report = json.loads(out)
    assert code in (0, 3) and report["predicted"] == doc["result"]["probability"]
    assert report["success"] > 0.5
    code, out, _ = run(capsys, "execute", plan, "--map", path, "--dry-run")
    assert code == 0 and "stage 1: drive straight" in out
    code, _, err = run(capsys, "render", path, "--plan", plan, "-o", tmp_path / "p.png", "-q")
    assert code == 0
    code, _, err = run(capsys, "simulate", plan, "--map", path, "--region", "1.5,1.5")
    assert code == 1 and "differs from the plan's" in err


def test_the_cache_key_covers_the_region(capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path) -> None:
    path = tmp_path / "twins.yaml"
    path.write_text(TWINS)
    cache = tmp_path / "cache"
    for region in ("1.5,1.5", "4.7,1.5", "1.5,1.5"):
        code, _, _ = run(capsys, "visibility", path, "--region", region, "-e", "0.1",
                         "--cache-dir", cache, "-q")
        assert code == 0
    assert len(list(cache.glob("visibility-*"))) == 2


def test_at_most_ten_pieces_are_named_then_the_rest_counted(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    # Twelve U-shaped pillars along the south wall, each hiding a pocket behind a 0.2 m gap.
    holes = []
    for i in range(12):
        x = 0.5 + 1.6 * i
        holes.append(f"[[{x}, 0.2], [{x + 0.3}, 0.2], [{x + 0.3}, 1.2], [{x + 1.1}, 1.2], "
                     f"[{x + 1.1}, 0.2], [{x + 1.4}, 0.2], [{x + 1.4}, 1.5], [{x}, 1.5]]")
    path = tmp_path / "pillars.yaml"
    path.write_text("robot_radius: 0.17\nouter: [[0, 0], [20, 0], [20, 4], [0, 4]]\n"
                    f"holes: [{', '.join(holes)}]\n")
    code, out, err = run(capsys, "discretize", path, "--json")
    lines = [line for line in err.splitlines() if line.startswith("warning:")]
    assert code == 0 and json.loads(out)["pieces_dropped"] == 12
    assert len(lines) == 11 and all("dropped a piece" in line for line in lines[:10])
    assert "dropped 2 more such pieces" in lines[10]
