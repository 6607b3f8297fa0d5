"""The example maps and robot profiles that ship with blindloc, found by name.

``blindloc plan lab`` finds ``maps/lab.yaml``; ``--robot create2`` finds
``robots/create2.yaml``.

They live at the top of the repository (``maps/``), where users of a checkout find them, and
the wheel carries the same files as package data (``blindloc/maps``, see pyproject.toml), so
an installed blindloc has them too. A name is a map's file stem (``lab``) or, for a ROS map
in a folder of its own, the folder's name (``turtlebot3-world``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from PIL import Image, UnidentifiedImageError

from blindloc.errors import MapError
from blindloc.geometry.maps import parse_map
from blindloc.geometry.rosmap import is_ros_map, parse_meta

_PACKAGE = Path(__file__).resolve().parent.parent


def maps_dir() -> Path | None:
    """Return the folder of the example maps, or None when this install has none.

    An installed wheel holds them inside the package; an editable install or a checkout on
    ``sys.path`` finds them beside the package, at the top of the repository.
    """
    return _shipped("maps")


def robots_dir() -> Path | None:
    """Return the folder of the shipped robot profiles, or None when this install has none."""
    return _shipped("robots")


def _shipped(folder: str) -> Path | None:
    if (_PACKAGE / folder).is_dir():
        return _PACKAGE / folder
    # Only a checkout: beside an installed package, such a folder is somebody else's.
    checkout = _PACKAGE.parent
    if (checkout / folder).is_dir() and (checkout / "pyproject.toml").is_file():
        return checkout / folder
    return None


@dataclass(frozen=True)
class BundledMap:
    """One example map.

    Attributes
    ----------
    name : str
        What to type instead of a path (``blindloc plan lab``).
    path : Path
        The map file (for a ROS map, its ``map.yaml``).
    kind : str
        ``polygon`` or ``ROS grid``.
    width, height : float
        The extent of the map, metres (a ROS map: its whole grid).
    detail : str
        A short description of its size: vertices and holes, or grid pixels.
    nbytes : int
        The files' size on disk (a ROS map: the yaml and its image).
    """

    name: str
    path: Path
    kind: str
    width: float
    height: float
    detail: str
    nbytes: int


def _map_files(root: Path) -> dict[str, Path]:
    found = {p.stem: p for p in sorted(root.glob("*.yaml"))}
    found.update({p.parent.name: p for p in sorted(root.glob("*/map.yaml"))})
    return dict(sorted(found.items()))


def bundled_maps() -> list[BundledMap]:
    """Return the example maps, by name, with their sizes.

    Raises
    ------
    MapError
        An example map is unreadable (a broken install).
    """
    root = maps_dir()
    if root is None:
        return []
    return [_describe(name, path) for name, path in _map_files(root).items()]


def _describe(name: str, path: Path) -> BundledMap:
    text = path.read_text(encoding="utf-8")
    if is_ros_map(text):
        meta = parse_meta(text, str(path))
        image = path.parent / meta.image
        try:
            with Image.open(image) as im:
                w, h = im.size
        except (OSError, UnidentifiedImageError) as exc:
            raise MapError(str(path), f"cannot read the image {image}: {exc}") from None
        return BundledMap(name, path, "ROS grid", w * meta.resolution, h * meta.resolution,
                          f"{w} x {h} px at {meta.resolution:g} m",
                          path.stat().st_size + image.stat().st_size)
    m = parse_map(text, str(path))
    lo, hi = m.outer.min(axis=0), m.outer.max(axis=0)
    vertices = len(m.outer) + sum(len(h) for h in m.holes)
    holes = len(m.holes)
    return BundledMap(name, path, "polygon", float(hi[0] - lo[0]), float(hi[1] - lo[1]),
                      f"{vertices} vertices, {holes} hole{'' if holes == 1 else 's'}",
                      path.stat().st_size)


def is_name(path: str) -> bool:
    """Whether ``path`` could name an example map: no folder in it, not stdin."""
    return path != "-" and "/" not in path and "\\" not in path


def resolve_map(path: str) -> str:
    """Return ``path``, or the file of the example map it names when no such file exists.

    A file always wins: ``lab`` is the example map only where there is no file ``lab``.
    """
    root = maps_dir()
    if not is_name(path) or root is None or Path(path).exists():
        return path
    found = _map_files(root).get(path)
    return path if found is None else str(found)


def shipped_robots() -> dict[str, Path]:
    """Return the shipped robot profiles by name (``create2``: ``robots/create2.yaml``)."""
    root = robots_dir()
    return {} if root is None else {p.stem: p for p in sorted(root.glob("*.yaml"))}


def resolve_robot(path: str) -> str:
    """Return ``path``, or the shipped profile it names when no such file exists."""
    if not is_name(path) or Path(path).exists():
        return path
    found = shipped_robots().get(path)
    return path if found is None else str(found)
