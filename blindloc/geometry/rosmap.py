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
import json
import math
from dataclasses import dataclass

import numpy as np
import shapely
import yaml
from numpy.typing import NDArray
from scipy import ndimage
from shapely import affinity
from shapely.geometry import Polygon, box

from blindloc.documents import number as finite
from blindloc.documents import too_deep
from blindloc.errors import InputError, MapError
from blindloc.geometry.pieces import ABOUT_AS_LARGE, Piece, ambiguous

FREE, OCCUPIED, UNKNOWN = 0, 1, 2

#: Largest image read (pixels): a SLAM map is a few million at most.
MAX_PIXELS = 50_000_000
MODES = ("trinary", "scale", "raw")


#: Metres per pixel a map may have: a grid finer than 0.1 mm or coarser than 100 m is not a
#: room's, and the tracing's precision (a thousandth of a pixel) must stay far above a
#: float's at the map's coordinates.
MIN_RESOLUTION, MAX_RESOLUTION = 1e-4, 100.0
#: The farthest an origin may lie from 0, metres (and radians of yaw).
MAX_ORIGIN = 1e6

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


@dataclass(frozen=True)
class Underlay:
    """An occupancy grid drawn under the polygons (a ROS map), to show the polygons' fit.

    Attributes
    ----------
    grid : ndarray of shape (h, w)
        0 free, 1 occupied, 2 unknown; row 0 is the image's top.
    resolution : float
        Metres per pixel.
    origin : tuple of float
        (x, y, yaw) of the lower-left pixel.
    """

    grid: NDArray[np.int8]
    resolution: float
    origin: tuple[float, float, float]


def is_ros_map(text: str) -> bool:
    """Whether a yaml file's text is a map_server map (``image`` and ``resolution``, no ring)."""
    if too_deep(text):
        return False
    try:
        doc = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError):
        return False
    return isinstance(doc, dict) and "image" in doc and "resolution" in doc \
        and "outer" not in doc


def parse_meta(text: str, source: str) -> RosMeta:
    """Read and check a map_server yaml; a bad field is one MapError line."""
    if too_deep(text):
        raise MapError(source, "not a ROS map yaml: nested too deeply")
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise MapError(source, f"not valid YAML: {str(exc).splitlines()[0]}") from None
    except RecursionError:
        raise MapError(source, "not a ROS map yaml: nested too deeply") from None
    if not isinstance(doc, dict):
        raise MapError(source, "a ROS map yaml must be a mapping")

    def number(key: str, default: float | None = None) -> float:
        value = doc.get(key, default)
        if value is None:
            raise MapError(source, f"missing '{key}'")
        try:
            return finite(value, f"'{key}'", source)
        except InputError:
            raise MapError(source, f"'{key}' must be a finite number, got {value!r}"[:200]
                           ) from None

    image = doc.get("image")
    if not isinstance(image, str) or not image:
        raise MapError(source, "missing 'image' (the occupancy image next to the yaml)")
    resolution = number("resolution")
    if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:
        raise MapError(source, f"'resolution' must lie in {MIN_RESOLUTION:g}..{MAX_RESOLUTION:g} "
                               f"metres per pixel, got {resolution}")
    origin = doc.get("origin", [0.0, 0.0, 0.0])
    if not (isinstance(origin, list) and len(origin) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) <= MAX_ORIGIN
            for v in origin)):
        raise MapError(source, f"'origin' must be [x, y, yaw], each within +-{MAX_ORIGIN:g}, "
                               f"got {origin!r}"[:200])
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
            if img.width * img.height > MAX_PIXELS:
                raise MapError(source, f"the image {meta.image} has {img.width} x "
                                       f"{img.height} pixels, more than {MAX_PIXELS:,}")
            if img.mode.startswith("I"):
                # 16-bit grey: map_server reads it scaled to 0..255.
                pixels = np.asarray(img, dtype=np.float64) / 257.0
            else:
                pixels = np.asarray(img.convert("L"), dtype=np.float64)
    except UnidentifiedImageError:
        raise MapError(source, f"cannot read the image {meta.image}: not a PGM, PNG or other "
                               "image Pillow knows") from None
    except (OSError, ValueError, Image.DecompressionBombError) as exc:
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
                region: tuple[float, float] | None = None, unknown_free: bool = False,
                robot_radius: float = 0.0) -> tuple[NDArray[np.bool_], tuple[Piece, ...]]:
    """Return the free pixels of one 4-connected region, and the regions dropped.

    Pixels touching only at a corner are not connected: a disk cannot pass there. A region
    counts as a piece when it can hold the robot (a free pixel at least ``robot_radius`` from
    every other pixel); smaller specks are dropped silently. The region kept is the one around
    ``region``, or else the largest piece; without ``region``, a second piece of at least
    :data:`~blindloc.geometry.pieces.ABOUT_AS_LARGE` of its area is an error naming the pieces.

    Returns
    -------
    mask : ndarray of bool, shape (h, w)
        The pixels of the region kept.
    dropped : tuple of Piece
        The other pieces, largest first (area in m^2, the point farthest from their walls).
    """
    free = (grid == FREE) | (unknown_free & (grid == UNKNOWN))
    labels, count = ndimage.label(free)
    if count == 0:
        raise MapError(source, "the map has no free cells")
    ids = np.arange(1, count + 1)
    area = np.bincount(labels.ravel(), minlength=count + 1)[1:] * meta.resolution ** 2
    # Distance (pixels) from each free pixel to the nearest non-free one, and where each
    # region's largest is: the region's most open point.
    depth = ndimage.distance_transform_edt(free)
    deepest = np.asarray(ndimage.maximum(depth, labels, ids), dtype=np.float64)
    where = ndimage.maximum_position(depth, labels, ids)
    holds = deepest * meta.resolution >= max(robot_radius, meta.resolution)
    pieces = [i for i in np.argsort(-area, kind="stable") if holds[i]]
    if region is not None:
        keep = _region_label(labels, meta, region, source) - 1
    elif not pieces:
        keep = int(np.argmax(area))
    else:
        keep = pieces[0]
        large = [i for i in pieces if area[i] >= ABOUT_AS_LARGE * area[keep]]
        if len(large) > 1:
            raise ambiguous(source, robot_radius, len(pieces),
                            [_pixel_piece(area[i], where[i], grid.shape[0], meta)
                             for i in large])
    dropped = tuple(_pixel_piece(area[i], where[i], grid.shape[0], meta)
                    for i in pieces if i != keep)
    return np.asarray(labels == keep + 1, dtype=bool), dropped


def _pixel_piece(area: float, rc: tuple[int, int], h: int, meta: RosMeta) -> Piece:
    """Return a region of pixels as a Piece: its area and the map point of pixel (row, col)."""
    ox, oy, yaw = meta.origin
    px, py = (rc[1] + 0.5) * meta.resolution, (h - 1 - rc[0] + 0.5) * meta.resolution
    c, s = math.cos(yaw), math.sin(yaw)
    return Piece(float(area), (round(ox + c * px - s * py, 2), round(oy + s * px + c * py, 2)))


def _region_label(labels: NDArray[np.int32], meta: RosMeta, region: tuple[float, float],
                  source: str) -> int:
    """Return the label of the free region at the map point ``region``."""
    h = labels.shape[0]
    # Back from the map frame to pixel indices: undo the origin's translation and yaw.
    ox, oy, yaw = meta.origin
    dx, dy = region[0] - ox, region[1] - oy
    c, s = math.cos(-yaw), math.sin(-yaw)
    px, py = c * dx - s * dy, s * dx + c * dy
    fx, fy = px / meta.resolution, py / meta.resolution
    inside = math.isfinite(fx) and math.isfinite(fy) and 0 <= fx < labels.shape[1] \
        and 0 <= fy < h
    row, col = (h - 1 - int(fy), int(fx)) if inside else (0, 0)
    if not inside or labels[row, col] == 0:
        raise MapError(source, f"--region {region[0]:g},{region[1]:g} is not on a free cell "
                               "of the map")
    return int(labels[row, col])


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
    shape = _open(shapely.union_all(boxes, grid_size=r / 1000), r)
    outer = Polygon(shape.exterior.coords)
    holes = [Polygon(hole.coords) for hole in shape.interiors]
    holes = [h for h in holes if h.area >= min_hole_area]
    if simplify > 0:
        outer = outer.simplify(simplify, preserve_topology=True)
        # A thin wall (a diagonal one pixel wide) simplifies to nothing: keep such holes as
        # they are rather than lose an obstacle.
        holes = [t if t.area >= 0.5 * h.area else h
                 for h, t in ((h, h.simplify(simplify, preserve_topology=True)) for h in holes)]
    shape = Polygon(outer.exterior.coords, [h.exterior.coords for h in holes])
    if _touching(shape):
        # Simplifying brought two rings together again: part them once more.
        shape = _open(shape, r)
    ox, oy, yaw = meta.origin
    shape = affinity.rotate(shape, yaw, origin=(0, 0), use_radians=True)
    return affinity.translate(shape, ox, oy)  # type: ignore[no-any-return]


def _open(shape: shapely.Geometry, resolution: float) -> Polygon:
    """Undo contacts at single points; keep the largest piece.

    Free pixels that meet only at a corner make holes that touch the outline (or each
    other) at a point, and split a one-pixel diagonal wall into pixels that touch at their
    corners. Shrinking the free space by a fraction of a pixel and growing it back parts
    such contacts: the wall becomes one obstacle, and rings never touch.
    """
    d = resolution / 20
    # Grown back with bevelled corners, so that two corners that met at a point stay apart.
    shape = shape.buffer(-d, join_style="mitre").buffer(d, join_style="bevel")
    if shape.geom_type != "Polygon":
        shape = max(getattr(shape, "geoms", [shape]), key=lambda g: g.area)
    return shape  # type: ignore[no-any-return]


def _touching(shape: Polygon) -> bool:
    """Whether two rings of the polygon meet (or the polygon is not valid)."""
    if not shape.is_valid:
        return True
    rings = [shape.exterior, *shape.interiors]
    tree = shapely.STRtree(rings)
    a, b = tree.query(rings, predicate="intersects")
    return bool(np.any(a < b))


def map_text(poly: Polygon, meta: RosMeta, name: str, robot_radius: float) -> str:
    """Return the polygon as a blindloc map file (YAML) that says where it came from."""
    def ring(coords: object) -> str:
        # Micrometres: finer than any map, coarse enough that points that round together
        # are merged here rather than refused as a zero-length edge.
        pts: list[tuple[float, float]] = []
        for x, y in list(coords)[:-1]:  # type: ignore[call-overload]
            p = (round(x, 6) + 0.0, round(y, 6) + 0.0)
            if not pts or p != pts[-1]:
                pts.append(p)
        if len(pts) > 1 and pts[0] == pts[-1]:
            pts.pop()
        return "\n".join(f"  - [{x:.6f}, {y:.6f}]" for x, y in pts)

    lines = [f"# Converted from the ROS map {meta.image} ({meta.resolution:g} m/pixel, origin "
             f"{list(meta.origin)}) by blindloc convert.",
             "format: blindloc.map/1", f"name: {json.dumps(name)}", "units: m",
             f"robot_radius: {robot_radius:g}", "outer:",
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
