"""ROS occupancy-grid maps: loading, polygonization, round trips, errors, the shipped example."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely import affinity
from shapely.geometry import Polygon

from blindloc.cli import main
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.rosmap import FREE, OCCUPIED, UNKNOWN, occupancy, parse_meta

MAPS = Path(__file__).resolve().parent.parent / "maps"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
ROOM = ("outer: [[0, 0], [4, 0], [4, 3], [2.5, 3], [2.5, 2.2], [0, 2.2]]\n"
        "holes: [[[1.0, 0.8], [1.6, 0.8], [1.6, 1.3], [1.0, 1.3]]]\nrobot_radius: 0.1\n")


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, ANSI.sub("", out), ANSI.sub("", err)


def write_pgm(path: Path, pixels: np.ndarray) -> None:
    h, w = pixels.shape
    path.write_bytes(f"P5\n{w} {h}\n255\n".encode() + pixels.astype(np.uint8).tobytes())


def rasterize(poly: Polygon, resolution: float, margin: float = 0.3
              ) -> tuple[np.ndarray, tuple[float, float]]:
    """A map_server image of a polygon: free 254 inside, occupied 0 outside."""
    lo = np.array(poly.bounds[:2]) - margin
    hi = np.array(poly.bounds[2:]) + margin
    w, h = (np.ceil((hi - lo) / resolution)).astype(int)
    xs = lo[0] + (np.arange(w) + 0.5) * resolution
    ys = lo[1] + (np.arange(h)[::-1] + 0.5) * resolution   # row 0 is the top
    gx, gy = np.meshgrid(xs, ys)
    inside = shapely.contains_xy(poly, gx, gy)
    return np.where(inside, 254, 0), (float(lo[0]), float(lo[1]))


def ros_files(folder: Path, pixels: np.ndarray, origin: tuple[float, float, float],
              resolution: float, extra: str = "") -> Path:
    write_pgm(folder / "room.pgm", pixels)
    yaml_path = folder / "map.yaml"
    yaml_path.write_text(f"image: room.pgm\nresolution: {resolution}\norigin: "
                         f"[{origin[0]}, {origin[1]}, {origin[2]}]\nnegate: 0\n"
                         f"occupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}")
    return yaml_path


def cspace_of(path: Path, radius: float) -> shapely.Geometry:
    code = main(["convert", str(path), "-o", str(path.with_suffix(".poly.yaml")), "-q",
                 "--robot-radius", str(radius)])
    assert code == 0
    world = parse_map(path.with_suffix(".poly.yaml").read_bytes(), "converted.yaml", radius)
    return configuration_space(world, 0.05).polygon()


@pytest.mark.parametrize("yaw_deg", [0.0, 30.0])
def test_round_trip_stays_within_two_cells(tmp_path: Path, yaw_deg: float) -> None:
    world = parse_map(ROOM, "room.yaml")
    poly = world.polygon()
    res = 0.025
    pixels, (x0, y0) = rasterize(poly, res)
    yaw = math.radians(yaw_deg)
    # The image is the room in its own frame; the origin's yaw turns it about (x0', y0').
    ox, oy = 0.7, -0.4
    path = ros_files(tmp_path, pixels, (ox, oy, yaw), res)
    got = cspace_of(path, 0.1)
    # Where the room should be: its raster frame moved to the origin pose.
    want = configuration_space(world, 0.05).polygon()
    want = affinity.translate(want, -x0, -y0)
    want = affinity.rotate(want, yaw, origin=(0, 0), use_radians=True)
    want = affinity.translate(want, ox, oy)
    assert len(got.interiors) == len(want.interiors) == 1
    assert shapely.hausdorff_distance(got.boundary, want.boundary) <= 2 * res


def test_slam_like_border_specks_and_unknown(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(4)
    pixels = np.full((120, 160), 254)
    pixels[:8], pixels[-8:], pixels[:, :8], pixels[:, -8:] = 0, 0, 0, 0
    # A ragged wall, unknown beyond it, salt specks and one real pillar.
    for j in range(160):
        pixels[: 8 + rng.integers(0, 3), j] = 0
    pixels[:4] = 205
    pixels[60:70, 60:75] = 0
    for _ in range(25):
        i, j = rng.integers(15, 105), rng.integers(15, 145)
        if not (55 <= i <= 75 and 55 <= j <= 80):
            pixels[i, j] = 0
    pixels[30:40, 100:120] = 205   # an unknown patch inside the room
    path = ros_files(tmp_path, pixels, (-1.0, -2.0, 0.0), 0.05)
    out = tmp_path / "room.yaml"
    code, _, err = run(capsys, "convert", path, "-o", out)
    assert code == 0, err
    world = parse_map(out.read_bytes(), str(out))
    # The specks are gone; the pillar and the unknown patch stay obstacles.
    assert len(world.holes) == 2
    code, _, _ = run(capsys, "convert", path, "-o", out, "--unknown-free")
    assert code == 0
    freer = parse_map(out.read_bytes(), str(out))
    assert len(freer.holes) == 1 and freer.polygon().area > world.polygon().area + 0.4


def test_pixel_classes_follow_map_server(tmp_path: Path) -> None:
    meta = parse_meta("image: x.pgm\nresolution: 0.05\nnegate: 0\n", "m.yaml")
    path = tmp_path / "x.pgm"
    write_pgm(path, np.array([[254, 0, 128]]))   # occupancy 0.004, 1, 0.498
    assert list(occupancy(meta, path.read_bytes(), "m.yaml")[0]) == [FREE, OCCUPIED, UNKNOWN]
    neg = parse_meta("image: x.pgm\nresolution: 0.05\nnegate: 1\n", "m.yaml")
    assert list(occupancy(neg, path.read_bytes(), "m.yaml")[0]) == [OCCUPIED, FREE, UNKNOWN]
    raw = parse_meta("image: x.pgm\nresolution: 0.05\nmode: raw\n", "m.yaml")
    write_pgm(path, np.array([[0, 100, 50, 255]]))
    assert list(occupancy(raw, path.read_bytes(), "m.yaml")[0]) == \
        [FREE, OCCUPIED, UNKNOWN, UNKNOWN]


@pytest.mark.parametrize(("yaml_text", "image", "says"), [
    ("resolution: 0.05\norigin: [0, 0, 0]\nimage: ''\n", True, "missing 'image'"),
    ("image: gone.pgm\nresolution: 0.05\n", False, "cannot read the image"),
    ("image: room.pgm\nresolution: 0.05\nfree_thresh: 0.9\noccupied_thresh: 0.6\n", True,
     "thresholds must satisfy"),
    ("image: junk.pgm\nresolution: 0.05\n", True, "cannot read the image junk.pgm"),
    ("image: room.pgm\nresolution: -1\n", True, "'resolution' must lie in 0.0001..100"),
    ("image: room.pgm\nresolution: 1.0e-300\n", True, "'resolution' must lie in"),
    ("image: room.pgm\nresolution: 0.05\norigin: [0, 0]\n", True, "'origin' must be"),
])
def test_malformed_ros_maps_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         yaml_text: str, image: bool, says: str) -> None:
    if image:
        write_pgm(tmp_path / "room.pgm", np.full((20, 20), 254))
        (tmp_path / "junk.pgm").write_bytes(b"not an image")
    path = tmp_path / "map.yaml"
    path.write_text(yaml_text)
    code, out, err = run(capsys, "plan", path, "-q")
    assert code == 1 and out == "" and says in err and len(err.strip().splitlines()) == 1


def test_region_must_be_free(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pixels = np.full((40, 40), 254)
    pixels[:, 18:22] = 0   # two rooms
    path = ros_files(tmp_path, pixels, (0.0, 0.0, 0.0), 0.05)
    code, _, err = run(capsys, "convert", path, "--region", "1.0,1.0")
    assert code == 1 and "not on a free cell" in err
    code, left, _ = run(capsys, "convert", path, "--region", "0.5,1.0", "-q")
    code2, right, _ = run(capsys, "convert", path, "--region", "1.6,1.0", "-q")
    assert code == code2 == 0 and left != right


def test_shipped_ros_example_localizes(capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    path = MAPS / "turtlebot3-world" / "map.yaml"
    out = tmp_path / "plan.json"
    code, _, err = run(capsys, "plan", path, "--robot-radius", 0.105, "-o", out,
                       "--cache-dir", tmp_path)
    assert code == 0, err
    doc = json.loads(out.read_text())
    assert doc["result"]["localized"] and doc["model"]["robot_radius"] == 0.105
    # The map's identity covers the image too.
    assert doc["map"]["name"] == "turtlebot3-world" and len(doc["map"]["sha256"]) == 64


def test_corner_contacts_thin_walls_names_and_radius(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    # Free pixels meeting only at corners, a one-pixel diagonal wall, and a folder whose
    # name YAML would read as a number.
    pixels = np.full((40, 40), 254)
    pixels[0], pixels[-1], pixels[:, 0], pixels[:, -1] = 0, 0, 0, 0
    for i in range(8, 32):
        pixels[i, i] = 0                      # the diagonal wall
    pixels[1, 2], pixels[2, 1] = 0, 0         # a notch touching the border at a corner
    pixels[2, 2] = 254
    folder = tmp_path / "12"
    folder.mkdir()
    path = ros_files(folder, pixels, (0.0, 0.0, 0.0), 0.05)
    out = tmp_path / "room.yaml"
    code, _, err = run(capsys, "convert", path, "-o", out, "-r", 0.05)
    assert code == 0, err
    world = parse_map(out.read_bytes(), str(out))
    assert world.name == "12" and world.robot_radius == 0.05
    # The wall survives as an obstacle at least as long as the 24 pixels it is made of.
    assert len(world.holes) == 1 and Polygon(world.holes[0]).length > 2 * 24 * 0.05 * 0.9


def test_sixteen_bit_images_and_a_region_far_away(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    grey = np.array([[65535, 0, 205 * 257, 65535]], dtype=np.uint16)
    Image.fromarray(grey).save(tmp_path / "x.png")
    meta = parse_meta("image: x.png\nresolution: 0.05\n", "m.yaml")
    got = occupancy(meta, (tmp_path / "x.png").read_bytes(), "m.yaml")
    assert list(got[0]) == [FREE, OCCUPIED, UNKNOWN, FREE]
    path = ros_files(tmp_path, np.full((20, 20), 254), (0.0, 0.0, 0.0), 0.05)
    code, _, err = run(capsys, "convert", path, "--region", "1e308,0")
    assert code == 1 and "not on a free cell" in err
