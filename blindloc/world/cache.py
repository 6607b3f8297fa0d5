"""Reading and writing ``.npz`` files of cells and visibility profiles, and the profile cache.

This is I/O, used only by :mod:`blindloc.world` (the caches) and the CLI (``-o`` files). A cache
file is keyed by the map's SHA-256, epsilon, the robot radius and :data:`FORMAT_VERSION`; its
metadata repeats the key and a SHA-256 of the arrays, so a stale, truncated or corrupted file
is detected and never trusted.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from blindloc.errors import CacheError
from blindloc.geometry.cells import Cells
from blindloc.geometry.paths import PathGraph
from blindloc.geometry.visibility import Profiles

#: Bump when the meaning or layout of the stored profiles changes.
FORMAT_VERSION = 2
PROFILE_ARRAYS = ("offsets", "lo", "hi", "target", "normal_angle")
CELL_ARRAYS = ("start", "end", "mid", "length", "edge", "ring", "normal", "edge_first")


def default_cache_dir() -> Path:
    """Return ``$XDG_CACHE_HOME/blindloc`` (``~/.cache/blindloc`` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "blindloc"


def cache_dir_of(cache: bool | str | Path | None) -> Path | None:
    """Return the cache folder ``load(cache=...)`` means: the default for True, else none."""
    if cache is True:
        return default_cache_dir()
    if cache is False or cache is None:
        return None
    return Path(cache)


def cache_key(sha256: str, epsilon: float, robot_radius: float,
              cells: Cells | None = None) -> dict[str, Any]:
    """Return the metadata a cached profile must match.

    With ``cells``, the key also holds a digest of the cell endpoints, so that profiles built
    on other cells (another shapely, a changed erosion) are never reused.
    """
    key: dict[str, Any] = {"kind": "blindloc.geometry.visibility", "version": FORMAT_VERSION,
                           "map_sha256": sha256, "epsilon": float(epsilon),
                           "robot_radius": float(robot_radius)}
    if cells is not None:
        key["cells_sha256"] = _digest({"start": cells.start, "end": cells.end})
    return key


def cache_path(cache_dir: Path, key: dict[str, Any]) -> Path:
    """Return the file name of a cache entry for ``key``."""
    tag = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]
    kind = str(key["kind"]).rsplit(".", 1)[-1]
    return cache_dir / f"{kind}-{key['map_sha256'][:12]}-{tag}.npz"


def graph_key(visibility_key: dict[str, Any]) -> dict[str, Any]:
    """Return the key of the path graph cached beside the profiles with ``visibility_key``."""
    return {**visibility_key, "kind": "blindloc.geometry.paths"}


def save_graph(path: Path, graph: PathGraph, key: dict[str, Any]) -> None:
    """Write a path graph to ``path`` atomically."""
    _write(path, {"points": graph.points, "dist": graph.dist}, key)


def load_graph(path: Path, key: dict[str, Any]) -> PathGraph:
    """Read a path graph written by :func:`save_graph`; errors as :func:`load_profiles`."""
    arrays, meta = _read(path, ("points", "dist"))
    stale = [k for k, v in key.items() if meta.get(k) != v]
    if stale:
        raise CacheError(f"{path}: stale (differs in {', '.join(stale)})")
    pts, dist = arrays["points"].astype(np.float64), arrays["dist"].astype(np.float64)
    if pts.ndim != 2 or pts.shape[1:] != (2,) or dist.shape != (len(pts), len(pts)):
        raise CacheError(f"{path}: inconsistent (array shapes)")
    return PathGraph(points=pts, dist=dist)


def save_arrays(path: Path, arrays: dict[str, NDArray[Any]], key: dict[str, Any]) -> None:
    """Write named arrays (a planner's derived data, say) to ``path`` atomically."""
    _write(path, {**arrays}, key)


def load_arrays(path: Path, key: dict[str, Any]) -> dict[str, NDArray[Any]]:
    """Read arrays written by :func:`save_arrays` with this key; errors as :func:`load_profiles`."""
    arrays, meta = _read(path, None)
    stale = [k for k, v in key.items() if meta.get(k) != v]
    if stale:
        raise CacheError(f"{path}: stale (differs in {', '.join(stale)})")
    return arrays


def _digest(arrays: dict[str, NDArray[Any]]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` beside ``path`` and rename it there, so no reader sees half a file.

    The file gets the mode ``open()`` would give it (not mkstemp's private 0600); the
    temporary file is removed if anything fails.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write(path: Path, arrays: dict[str, NDArray[Any]], meta: dict[str, Any]) -> None:
    meta = {**meta, "digest": _digest(arrays)}
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta, sort_keys=True)),
             **arrays)  # type: ignore[arg-type]
    atomic_write(path, buf.getvalue())


def _read(path: Path, names: tuple[str, ...] | None
          ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """Read the named arrays (None: all) and the metadata, checked against its digest."""
    try:
        fh = open(path, "rb")  # noqa: SIM115 - closed below
    except FileNotFoundError:
        raise  # a cache miss, for the caller
    except OSError as exc:
        raise CacheError(f"{path}: unreadable ({exc.strerror or exc})") from None
    with fh:
        try:
            with np.load(fh, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"][()]))
                wanted = [n for n in data.files if n != "meta"] if names is None else names
                arrays = {name: np.array(data[name]) for name in wanted}
        except Exception as exc:  # noqa: BLE001 - a damaged zip fails in many ways
            raise CacheError(f"{path}: unreadable ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("digest") != _digest(arrays):
        raise CacheError(f"{path}: contents do not match their checksum (corrupt)")
    return arrays, meta


def save_profiles(path: Path, profiles: Profiles, key: dict[str, Any],
                  cells: Cells | None = None) -> None:
    """Write profiles (and optionally their cells) to ``path`` atomically."""
    arrays: dict[str, NDArray[Any]] = {n: getattr(profiles, n) for n in PROFILE_ARRAYS}
    if cells is not None:
        arrays.update({f"cells_{n}": getattr(cells, n) for n in CELL_ARRAYS})
    _write(path, arrays, key)


def load_profiles(path: Path, key: dict[str, Any], cells: int) -> Profiles:
    """Read profiles written by :func:`save_profiles` and check them.

    Raises
    ------
    FileNotFoundError
        When there is no such file (a cache miss, not an error).
    CacheError
        When the file is truncated, corrupt, stale (another key) or inconsistent.
    """
    arrays, meta = _read(path, PROFILE_ARRAYS)
    stale = [k for k, v in key.items() if meta.get(k) != v]
    if stale:
        raise CacheError(f"{path}: stale (differs in {', '.join(stale)})")
    profiles = Profiles(
        offsets=arrays["offsets"].astype(np.int64), lo=arrays["lo"].astype(np.float64),
        hi=arrays["hi"].astype(np.float64), target=arrays["target"].astype(np.int32),
        normal_angle=arrays["normal_angle"].astype(np.float64))
    problem = profiles.check(cells)
    if problem is not None:
        raise CacheError(f"{path}: inconsistent ({problem})")
    return profiles


def save_cells(path: Path, cells: Cells, meta: dict[str, Any]) -> None:
    """Write cells to ``path`` (the ``discretize -o`` file)."""
    _write(path, {n: getattr(cells, n) for n in CELL_ARRAYS},
           {**meta, "kind": "blindloc.geometry.cells", "version": FORMAT_VERSION})
