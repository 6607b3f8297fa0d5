"""The one way from a map file to everything blindloc computes: map, C-space, cells, caches.

:func:`load` reads a polygon map (YAML, JSON), a GeoJSON polygon or a ROS map_server
``map.yaml`` (``-`` is standard input), builds the configuration space of the disk robot
and its cells, and returns a :class:`World` that serves the visibility profiles and the path
geometry lazily, from the cache when a sound entry exists. Every command, the robot
commands, the benchmarks and the Python API get them from here: this module and the CLI are
the only ones that touch files.

Examples
--------
>>> import blindloc as bl
>>> world = bl.load("maps/square.yaml", cache=False)
>>> len(world.cells), round(world.cells.perimeter, 3)
(160, 16.0)
"""

from __future__ import annotations

import math
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from blindloc.belief import uniform_prior
from blindloc.cache import (
    cache_key,
    cache_path,
    default_cache_dir,
    graph_key,
    load_graph,
    load_profiles,
    save_graph,
    save_profiles,
)
from blindloc.cells import Cells, discretize
from blindloc.cspace import CSpace, configuration_space
from blindloc.errors import BlindlocWarning, CacheError, InputError, MapError
from blindloc.maps import ROOMBA_RADIUS, Map, parse_map
from blindloc.paths import Geometry, path_graph
from blindloc.planio import parse_plan
from blindloc.planner import Model, Plan, Settings
from blindloc.planner import plan as make_plan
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
from blindloc.simulate import Outcome
from blindloc.simulate import simulate as run_simulation
from blindloc.track import track as track_beliefs
from blindloc.visibility import Profiles, visibility_profiles

#: ``progress(done, total)``, called as long work advances.
Progress = Callable[[int, int], None]


def _warn(message: str) -> None:
    warnings.warn(message, BlindlocWarning, stacklevel=3)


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
    return _read(path, robot_radius)[0]


def _read(path: str, robot_radius: float | None) -> tuple[Map, Underlay | None]:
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


@dataclass(frozen=True)
class World:
    """A map with its configuration space and cells; profiles and paths on demand.

    Build one with :func:`load`. The visibility profiles and the path geometry are computed
    the first time they are asked for, or read from the cache, and kept.

    Attributes
    ----------
    map : Map
        The workspace W as read.
    cspace : CSpace
        W eroded by the robot radius.
    cells : Cells
        The boundary of C cut into cells at most ``2 * epsilon`` long.
    source : str
        Where the map came from (a path, or ``-``).
    cache_dir : Path or None
        Where profiles and path graphs are cached; None: no cache.
    underlay : Underlay or None
        For a ROS map, the occupancy grid the polygons were traced from.
    """

    map: Map
    cspace: CSpace
    cells: Cells
    source: str = "<memory>"
    cache_dir: Path | None = None
    underlay: Underlay | None = field(default=None, repr=False)
    warn: Callable[[str], None] = field(default=_warn, repr=False, compare=False)
    _memo: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def epsilon(self) -> float:
        """Cell half-length, metres (also the success radius of a plan)."""
        return float(self.cells.epsilon)

    def _key(self) -> dict[str, Any]:
        return cache_key(self.map.sha256, self.cells.epsilon, self.map.robot_radius, self.cells)

    def visibility(self, progress: Progress | None = None) -> Profiles:
        """Return the visibility profiles, from the cache when a sound entry exists.

        A stale or corrupt cache entry is reported through ``warn`` and recomputed; a cache
        that cannot be written is reported and skipped. :attr:`profiles_origin` then says
        where the profiles came from.

        Parameters
        ----------
        progress : callable, optional
            ``progress(done, total)`` while the profiles are computed (not when cached).
        """
        if "profiles" in self._memo:
            return self._memo["profiles"]  # type: ignore[no-any-return]
        key = self._key()
        path = None if self.cache_dir is None else cache_path(self.cache_dir, key)
        profiles, origin = None, "computed"
        if path is not None:
            try:
                profiles, origin = load_profiles(path, key, len(self.cells)), f"cache {path}"
            except FileNotFoundError:
                pass
            except CacheError as exc:
                self.warn(f"ignoring the visibility cache: {exc}; recomputing")
        if profiles is None:
            profiles = visibility_profiles(self.cspace, self.cells, progress=progress)
            if path is not None:
                try:
                    save_profiles(path, profiles, key)
                    origin = f"computed, cached in {path}"
                except OSError as exc:
                    self.warn(f"could not write the visibility cache {path}: {exc}")
        self._memo["profiles"], self._memo["origin"] = profiles, origin
        return profiles

    @property
    def profiles(self) -> Profiles:
        """The visibility profiles (see :meth:`visibility`)."""
        return self.visibility()

    @property
    def profiles_origin(self) -> str:
        """Where the profiles came from: ``cache PATH``, ``computed`` or ``computed, ...``."""
        self.visibility()
        return str(self._memo["origin"])

    @property
    def geometry(self) -> Geometry:
        """The path geometry of C; its reflex-vertex graph from the cache when sound."""
        if "geometry" in self._memo:
            return self._memo["geometry"]  # type: ignore[no-any-return]
        key = graph_key(self._key())
        path = None if self.cache_dir is None else cache_path(self.cache_dir, key)
        graph = None
        if path is not None:
            try:
                graph = load_graph(path, key)
            except FileNotFoundError:
                pass
            except CacheError as exc:
                self.warn(f"ignoring the path cache: {exc}; recomputing")
        if graph is None:
            graph = path_graph(self.cspace)
            if path is not None:
                try:
                    save_graph(path, graph, key)
                except OSError as exc:
                    self.warn(f"could not write the path cache {path}: {exc}")
        geometry = Geometry(self.cspace, graph)
        self._memo["geometry"] = geometry
        return geometry

    def track(self, headings: Sequence[float], sigma: float = 0.01, model: Model = "joint",
              prior: NDArray[np.float64] | None = None) -> list[NDArray[np.float64]]:
        """Passive localization: the belief before the first stage and after every stage.

        Parameters
        ----------
        headings : sequence of float
            Commanded absolute headings, radians, one per stage.
        sigma : float
            Per-stage heading error std. dev., radians.
        model : {"joint", "paper"}
            The belief model (see :func:`blindloc.track.track`).
        prior : ndarray of shape (m,), optional
            The belief before the first stage; uniform along the boundary by default.

        Returns
        -------
        list of ndarray of shape (m,)
            ``len(headings) + 1`` beliefs over the cells.
        """
        p0 = uniform_prior(self.cells) if prior is None else prior
        return track_beliefs(p0, self.profiles, headings, sigma, model)

    def plan(self, settings: Settings | None = None, *, prior: NDArray[np.float64] | None = None,
             jobs: int = 1, progress: Callable[[int, float, float], None] | None = None,
             **overrides: Any) -> Plan:
        """Plan the headings that gather the belief into one cell (active localization).

        Parameters
        ----------
        settings : Settings, optional
            Planner parameters (default: ``Settings()``, the default planner).
        prior : ndarray of shape (m,), optional
            Initial belief; uniform along the boundary (the paper's eq. 2) by default.
        jobs : int
            Worker processes for the candidates; the plan does not depend on it.
        progress : callable, optional
            ``progress(stages, entropy, peak)`` as the search advances.
        **overrides
            Settings fields by name, e.g. ``delta=0.01, search="rooms"``.

        Returns
        -------
        Plan
            The headings, with the predicted belief after each stage.
        """
        s = settings or Settings()
        if overrides:
            try:
                s = replace(s, **overrides)
            except TypeError as exc:
                raise InputError(f"not a planner setting: {exc}") from None
        return make_plan(self.cells, self.profiles, self.geometry, s, prior=prior, jobs=jobs,
                         progress=progress)

    def simulate(self, plan: Plan | Mapping[str, Any], trials: int = 10_000, seed: int = 1, *,
                 sigma: float | None = None, start: tuple[float, float] | None = None,
                 independent: bool = False, keep: int = 0,
                 progress: Progress | None = None) -> Outcome:
        """Check a plan by Monte Carlo simulation of the robot's physics in this C-space.

        Parameters
        ----------
        plan : Plan or mapping
            A :class:`~blindloc.planning.Plan`, or a plan document (the plan format, as
            :func:`blindloc.planio.parse_plan` returns it) made for this world.
        trials, seed : int
            Simulated robots; the random seed (the outcome depends on nothing else).
        sigma : float, optional
            Per-stage heading error std. dev., radians (default: the plan's).
        start : tuple of float, optional
            Start every robot here, metres (default: uniformly along the boundary of C).
        independent : bool
            Draw each stage's error afresh from N(0, k sigma^2), as the seed's model
            assumes, instead of accumulating one error.
        keep : int
            Record the paths of this many robots.
        progress : callable, optional
            ``progress(stages_done, stages)``.

        Returns
        -------
        Outcome
            Success within epsilon of the plan's result point, with its 95% interval.
        """
        headings, plan_sigma, target = plan_terms(plan)
        return run_simulation(self.cspace, headings, plan_sigma if sigma is None else sigma,
                              target, self.epsilon, trials=trials, seed=seed, start=start,
                              independent=independent, keep=keep, progress=progress)


def plan_terms(plan: Plan | Mapping[str, Any]) -> tuple[list[float], float, tuple[float, float]]:
    """Return a plan's headings, its sigma and its result point, from a Plan or a document."""
    if isinstance(plan, Plan):
        return [s.heading for s in plan.steps], plan.settings.sigma, plan.point
    point = plan["result"]["point"]
    return ([float(s["heading"]) for s in plan["steps"]], float(plan["model"]["sigma"]),
            (float(point[0]), float(point[1])))


def _cache_dir(cache: bool | str | Path | None) -> Path | None:
    if cache is True:
        return default_cache_dir()
    if cache is False or cache is None:
        return None
    return Path(cache)


def load(path: str | Path, epsilon: float = 0.05, robot_radius: float | None = None,
         cache: bool | str | Path | None = True,
         warn: Callable[[str], None] | None = None) -> World:
    """Read a map and build its configuration space and cells.

    Parameters
    ----------
    path : str or Path
        A polygon map (YAML or JSON), a GeoJSON polygon, a ROS ``map.yaml``, or ``-`` for
        standard input.
    epsilon : float
        Cell half-length, metres: cells are at most ``2 * epsilon`` long.
    robot_radius : float, optional
        Metres; overrides the map's own radius (GeoJSON and ROS maps: 0.17, a Roomba).
    cache : bool, str or Path
        True: cache profiles and path graphs in ``$XDG_CACHE_HOME/blindloc``; a directory:
        cache there; False: no cache.
    warn : callable, optional
        Receives one line per cache problem (default: a :class:`BlindlocWarning`).

    Returns
    -------
    World
        The map, C-space and cells; profiles and paths when first asked for.

    Raises
    ------
    MapError
        The map is unreadable or malformed, or its C-space is unusable.
    InputError
        ``epsilon`` or ``robot_radius`` is out of range.
    """
    if not (math.isfinite(epsilon) and epsilon > 0):
        raise InputError(f"--epsilon must be a positive number of metres, got {epsilon:g}")
    if robot_radius is not None and not (math.isfinite(robot_radius) and robot_radius >= 0):
        raise InputError(f"--robot-radius must be a number of metres >= 0, got {robot_radius:g}")
    source = str(path)
    world, under = _read(source, robot_radius)
    cspace = configuration_space(world, epsilon)
    return World(world, cspace, discretize(cspace), source=source, cache_dir=_cache_dir(cache),
                 underlay=under, warn=warn or _warn)


def plan(world: World, settings: Settings | None = None, **kwargs: Any) -> Plan:
    """Plan the localization of a robot in a loaded world: ``world.plan(...)``.

    Parameters
    ----------
    world : World
        From :func:`load`.
    settings : Settings, optional
        Planner parameters; further keywords as for :meth:`World.plan`.

    Returns
    -------
    Plan
        The plan.
    """
    return world.plan(settings, **kwargs)


@dataclass(frozen=True)
class PlanRun:
    """A plan file with the world it was made for, rebuilt at the plan's epsilon and radius.

    Attributes
    ----------
    doc : dict
        The plan document (the plan format).
    world : World
        The plan's map, at the plan's epsilon and robot radius.
    headings : list of float
        The commanded headings, radians.
    """

    doc: dict[str, Any]
    world: World
    headings: list[float]

    @property
    def epsilon(self) -> float:
        """The plan's cell half-length, metres (also the success radius)."""
        return float(self.doc["model"]["epsilon"])

    @property
    def sigma(self) -> float:
        """The per-stage heading error the plan was made for, radians."""
        return float(self.doc["model"]["sigma"])

    @property
    def model(self) -> Model:
        """The belief model the plan was made with (older plans: the paper's)."""
        return "joint" if self.doc["model"].get("belief") == "joint" else "paper"

    @property
    def target(self) -> tuple[float, float]:
        """The plan's result point, metres."""
        x, y = self.doc["result"]["point"]
        return float(x), float(y)

    def predicted(self, sigma: float | None = None, model: Model | None = None
                  ) -> list[NDArray[np.float64]]:
        """Return the predicted belief before the first stage and after every stage."""
        return self.world.track(self.headings, self.sigma if sigma is None else sigma,
                                model or self.model)


def load_plan(plan_file: str, map_file: str, cache: bool | str | Path | None = True,
              warn: Callable[[str], None] | None = None) -> PlanRun:
    """Read a plan and its map; refuse a map other than the one the plan was made for.

    Raises
    ------
    InputError
        The plan is malformed, both come from stdin, or the map's SHA-256 is not the plan's.
    """
    if plan_file == "-" and map_file == "-":
        raise InputError("the plan and the map cannot both come from stdin")
    text, source = read_text(plan_file, "plan")
    doc = parse_plan(text, source)
    model = doc["model"]
    w = load(map_file, float(model["epsilon"]), float(model["robot_radius"]), cache, warn)
    want = doc["map"]["sha256"]
    if w.map.sha256 != want:
        raise InputError(f"{source} was made for the map {doc['map']['name']!r} "
                         f"(sha256 {str(want)[:12]}...), not for {map_file} "
                         f"(sha256 {w.map.sha256[:12]}...)")
    return PlanRun(doc, w, [float(st["heading"]) for st in doc["steps"]])


__all__ = ["PlanRun", "World", "convert_ros_map", "load", "load_plan", "plan", "plan_terms",
           "read_map", "read_ros_map", "read_text"]
