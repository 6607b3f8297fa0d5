"""ROS map_server occupancy grids (``map.yaml`` + PGM/PNG) as polygon maps.

The conventions are map_server's: the image path is relative to the yaml file; a pixel's
occupancy is ``(255 - p) / 255`` (``p / 255`` with ``negate``), occupied above
``occupied_thresh``, free below ``free_thresh``, unknown between (``raw`` mode reads the
value itself, 0..100); ``origin`` is the pose (x, y, yaw) of the lower-left pixel.

The free cells become a polygon with shapely: the union of each image row's runs of free
pixels is exact on the pixel grid (no contour interpolation to get wrong at one-pixel
corridors), fast for the few hundred thousand pixels of a SLAM map, and needs no library
beyond the ones the project already uses. It is then simplified with a tolerance, and specks
(holes smaller than an area) are dropped.
"""

from __future__ import annotations

import hashlib
import io
import math
from dataclasses import dataclass

import numpy as np
import shapely
import yaml
from numpy.typing import NDArray
from scipy import ndimage
from shapely import affinity
from shapely.geometry import Polygon, box

from blindloc.errors import MapError

FREE, OCCUPIED, UNKNOWN = 0, 1, 2
MODES = ("trinary", "scale", "raw")


@dataclass(frozen=True)
class RosMeta:
    """The fields of a map_server yaml (lengths in metres, yaw in radians)."""

    image: str
    resolution: float
    origin: tuple[float, float, float]
    occupied_thresh: float
    free_thresh: float
    negate: bool
    mode: str


def is_ros_map(text: str) -> bool:
    """Whether a yaml file's text is a map_server map (``image`` and ``resolution``, no ring)."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError:
        return False
    return isinstance(doc, dict) and "image" in doc and "resolution" in doc \
        and "outer" not in doc


def parse_meta(text: str, source: str) -> RosMeta:
    """Read and check a map_server yaml; a bad field is one MapError line."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise MapError(source, f"not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(doc, dict):
        raise MapError(source, "a ROS map yaml must be a mapping")

    def number(key: str, default: float | None = None) -> float:
        value = doc.get(key, default)
        if value is None:
            raise MapError(source, f"missing '{key}'")
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise MapError(source, f"'{key}' must be a number, got {value!r}")
        return float(value)

    image = doc.get("image")
    if not isinstance(image, str) or not image:
        raise MapError(source, "missing 'image' (the occupancy image next to the yaml)")
    resolution = number("resolution")
    if not resolution > 0:
        raise MapError(source, f"'resolution' must be > 0 metres per pixel, got {resolution}")
    origin = doc.get("origin", [0.0, 0.0, 0.0])
    if not (isinstance(origin, list) and len(origin) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in origin)):
        raise MapError(source, f"'origin' must be [x, y, yaw], got {origin!r}")
    occ, free = number("occupied_thresh", 0.65), number("free_thresh", 0.196)
    if not 0 <= free < occ <= 1:
        raise MapError(source, f"thresholds must satisfy 0 <= free_thresh < occupied_thresh "
                               f"<= 1, got free_thresh {free}, occupied_thresh {occ}")
    negate = doc.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise MapError(source, f"'negate' must be 0 or 1, got {negate!r}")
    mode = doc.get("mode", "trinary")
    if mode not in MODES:
        raise MapError(source, f"'mode' must be one of {', '.join(MODES)}, got {mode!r}")
    return RosMeta(image=image, resolution=resolution,
                   origin=(float(origin[0]), float(origin[1]), float(origin[2])),
                   occupied_thresh=occ, free_thresh=free, negate=bool(negate), mode=str(mode))


def occupancy(meta: RosMeta, image: bytes, source: str) -> NDArray[np.int8]:
    """Classify every pixel FREE, OCCUPIED or UNKNOWN (row 0 is the image's top)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(image)) as img:
            pixels = np.asarray(img.convert("L") if img.mode not in ("L", "I", "I;16")
                                else img, dtype=np.float64)
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise MapError(source, f"cannot read the image {meta.image}: {exc}") from None
    if pixels.ndim != 2 or pixels.size == 0:
        raise MapError(source, f"the image {meta.image} has no pixels")
    grid = np.full(pixels.shape, UNKNOWN, dtype=np.int8)
    if meta.mode == "raw":
        grid[pixels <= meta.free_thresh * 100] = FREE
        grid[(pixels >= meta.occupied_thresh * 100) & (pixels <= 100)] = OCCUPIED
        return grid
    occ = pixels / 255.0 if meta.negate else (255.0 - pixels) / 255.0
    grid[occ > meta.occupied_thresh] = OCCUPIED
    grid[occ < meta.free_thresh] = FREE
    return grid


def free_region(grid: NDArray[np.int8], meta: RosMeta, source: str,
                region: tuple[float, float] | None = None,
                unknown_free: bool = False) -> NDArray[np.bool_]:
    """Return the free pixels of one 4-connected region: around ``region``, or the largest.

    Pixels touching only at a corner are not connected: a disk cannot pass there.
    """
    free = (grid == FREE) | (unknown_free & (grid == UNKNOWN))
    labels, count = ndimage.label(free)
    if count == 0:
        raise MapError(source, "the map has no free cells")
    if region is None:
        sizes = np.bincount(labels.ravel())[1:]
        return np.asarray(labels == 1 + int(np.argmax(sizes)), dtype=bool)
    h = grid.shape[0]
    # Back from the map frame to pixel indices: undo the origin's translation and yaw.
    ox, oy, yaw = meta.origin
    dx, dy = region[0] - ox, region[1] - oy
    c, s = math.cos(-yaw), math.sin(-yaw)
    px, py = c * dx - s * dy, s * dx + c * dy
    col, row = int(math.floor(px / meta.resolution)), h - 1 - int(math.floor(py / meta.resolution))
    if not (0 <= row < h and 0 <= col < grid.shape[1]) or labels[row, col] == 0:
        raise MapError(source, f"--region {region[0]:g},{region[1]:g} is not on a free cell "
                               "of the map")
    return np.asarray(labels == labels[row, col], dtype=bool)


def polygonize(mask: NDArray[np.bool_], meta: RosMeta, simplify: float,
               min_hole_area: float) -> Polygon:
    """Return the free region as one polygon with holes, in the map frame (metres)."""
    h = mask.shape[0]
    r = meta.resolution
    boxes = []
    for i in range(h):
        row = np.concatenate([[False], mask[i], [False]])
        edges = np.flatnonzero(row[1:] != row[:-1])
        y0 = (h - 1 - i) * r
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            boxes.append(box(a * r, y0, b * r, y0 + r))
    shape = shapely.union_all(boxes, grid_size=r / 1000)
    if shape.geom_type != "Polygon":
        shape = max(getattr(shape, "geoms", [shape]), key=lambda g: g.area)
    if simplify > 0:
        shape = shape.simplify(simplify, preserve_topology=True)
    outer = Polygon(shape.exterior.coords)
    holes = [hole for hole in shape.interiors if Polygon(hole).area >= min_hole_area]
    shape = Polygon(outer.exterior.coords, [hole.coords for hole in holes])
    ox, oy, yaw = meta.origin
    shape = affinity.rotate(shape, yaw, origin=(0, 0), use_radians=True)
    return affinity.translate(shape, ox, oy)  # type: ignore[no-any-return]


def map_text(poly: Polygon, meta: RosMeta, name: str) -> str:
    """Return the polygon as a blindloc map file (YAML) that says where it came from."""
    def ring(coords: object) -> str:
        pts = list(coords)[:-1]  # type: ignore[call-overload]
        return "\n".join(f"  - [{x:.4f}, {y:.4f}]" for x, y in pts)

    lines = [f"# Converted from the ROS map {meta.image} ({meta.resolution:g} m/pixel, origin "
             f"{list(meta.origin)}) by blindloc convert.",
             "format: blindloc.map/1", f"name: {name}", "units: m", "outer:",
             ring(poly.exterior.coords)]
    if poly.interiors:
        lines.append("holes:")
        for hole in poly.interiors:
            body = ring(hole.coords).replace("  - [", "    - [")
            lines.append("  -\n" + body)
    return "\n".join(lines) + "\n"


def ros_sha256(yaml_bytes: bytes, image: bytes) -> str:
    """Return the identity of a ROS map: its yaml and its image together."""
    return hashlib.sha256(hashlib.sha256(yaml_bytes).digest()
                          + hashlib.sha256(image).digest()).hexdigest()
