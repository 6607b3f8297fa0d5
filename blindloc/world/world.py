"""The World value and :func:`load`: a map, its C-space and cells, and cached profiles and paths.

Examples
--------
>>> import blindloc as bl
>>> world = bl.load("maps/square.yaml", cache=False)
>>> len(world.cells), round(world.cells.perimeter, 3)
(160, 16.0)
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import shapely
from numpy.typing import NDArray

from blindloc.belief.cell import uniform_prior
from blindloc.belief.track import track as track_beliefs
from blindloc.errors import BlindlocWarning, CacheError, InputError
from blindloc.geometry.cells import Cells, discretize
from blindloc.geometry.cspace import CSpace, configuration_space
from blindloc.geometry.maps import Map
from blindloc.geometry.paths import Geometry, path_graph
from blindloc.geometry.physics import boundary_gap, physics_space
from blindloc.geometry.pieces import Piece
from blindloc.geometry.rosmap import Underlay
from blindloc.geometry.visibility import Profiles, visibility_profiles
from blindloc.planning import Model, Plan, Settings, Start
from blindloc.planning import plan as make_plan
from blindloc.planning.planio import dumps
from blindloc.planning.reach import reachable_goal
from blindloc.robot.profile import RobotProfile
from blindloc.sim.simulate import Outcome, Stopping
from blindloc.world.bundled import resolve_map
from blindloc.world.cache import (
    cache_dir_of,
    cache_key,
    cache_path,
    graph_key,
    load_arrays,
    load_graph,
    load_profiles,
    save_arrays,
    save_graph,
    save_profiles,
)
from blindloc.world.files import MapOptions, read_map_file
from blindloc.world.terms import plan_terms, robustness, simulate_terms, verifier

#: ``progress(done, total)``, called as long work advances.
Progress = Callable[[int, int], None]


#: Simulated robots that verify a plan by default (``World.plan``, ``blindloc plan``).
VERIFY_TRIALS = 20_000


def _warn(message: str) -> None:
    warnings.warn(message, BlindlocWarning, stacklevel=3)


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
    options : MapOptions
        The region kept and, for a ROS map, how it was traced.
    traced_out : tuple of Piece
        For a ROS map, the free regions of the grid that could hold the robot but are not
        connected to the one kept (``cspace.dropped`` has the pieces the erosion split off).
    """

    map: Map
    cspace: CSpace
    cells: Cells
    source: str = "<memory>"
    cache_dir: Path | None = None
    underlay: Underlay | None = field(default=None, repr=False)
    options: MapOptions = field(default_factory=MapOptions)
    traced_out: tuple[Piece, ...] = ()
    warn: Callable[[str], None] = field(default=_warn, repr=False, compare=False)
    _memo: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def epsilon(self) -> float:
        """Cell half-length, metres (also the success radius of a plan)."""
        return float(self.cells.epsilon)

    @property
    def physics(self) -> CSpace:
        """The C-space simulated robots move in (:func:`~.physics.physics_space`)."""
        if "physics" not in self._memo:
            self._memo["physics"] = physics_space(self.map, self.options.region)
        return self._memo["physics"]  # type: ignore[no-any-return]

    @property
    def snap(self) -> float:
        """How far (metres) a point of C may lie outside :attr:`physics` and start on it."""
        return boundary_gap(self.epsilon, self.map.robot_radius)

    @property
    def dropped(self) -> tuple[Piece, ...]:
        """Every piece of free space the robot cannot reach from C, largest first."""
        return tuple(sorted(self.traced_out + self.cspace.dropped, key=lambda p: -p.area))

    def _key(self) -> dict[str, Any]:
        key = cache_key(self.map.sha256, self.cells.epsilon, self.map.robot_radius, self.cells)
        if self.options != MapOptions():
            key["map_options"] = self.options.record()
        return key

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
              prior: NDArray[np.float64] | None = None, *, start: Start = "boundary",
              initial_sigma: float = 0.0, region: shapely.Geometry | None = None
              ) -> list[NDArray[np.float64]]:
        """Passive localization: the belief before the first stage and after every stage.

        Parameters
        ----------
        headings : sequence of float
            Commanded absolute headings, radians, one per stage.
        sigma : float
            Per-stage heading error std. dev., radians.
        model : {"joint", "paper"}
            The belief model (see :func:`blindloc.belief.track.track`).
        prior : ndarray of shape (m,), optional
            The belief before the first stage; uniform along the boundary by default.
        start : {"boundary", "anywhere"}
            "anywhere": the robot starts uniformly by area in C (within ``region``, a
            convex polygon, if given); ``prior`` is then ignored.
        initial_sigma : float
            Std. dev. of the initial heading error, radians.

        Returns
        -------
        list of ndarray of shape (m,)
            ``len(headings) + 1`` beliefs over the cells (from anywhere, the first is all
            zeros: before its first drive the robot is on no wall).
        """
        p0 = uniform_prior(self.cells) if prior is None else prior
        return track_beliefs(p0, self.profiles, headings, sigma, model, start=start,
                             initial_sigma=initial_sigma, cells=self.cells, region=region)

    def get(self, name: str, params: dict[str, Any]) -> dict[str, NDArray[Any]] | None:
        """Return a planner's derived arrays from the cache (the planning ``Store``), or None."""
        path = self._derived_path(name, params)
        if path is None:
            return None
        try:
            return load_arrays(path[0], path[1])
        except FileNotFoundError:
            return None
        except CacheError as exc:
            self.warn(f"ignoring the planner cache: {exc}; recomputing")
            return None

    def put(self, name: str, params: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> None:
        """Keep a planner's derived arrays in the cache (the planning ``Store``)."""
        path = self._derived_path(name, params)
        if path is not None:
            try:
                save_arrays(path[0], arrays, path[1])
            except OSError as exc:
                self.warn(f"could not write the planner cache {path[0]}: {exc}")

    def _derived_path(self, name: str, params: dict[str, Any]
                      ) -> tuple[Path, dict[str, Any]] | None:
        if self.cache_dir is None:
            return None
        # Derived from the profiles: keyed by everything that keys them, and the name.
        key = {**self._key(), "kind": "blindloc.planner", "name": name, "params": params}
        return cache_path(self.cache_dir, key), key

    def plan(self, settings: Settings | None = None, *, prior: NDArray[np.float64] | None = None,
             jobs: int = 0, progress: Callable[[int, float, float], None] | None = None,
             phase: Callable[[str], None] | None = None, verify: int = VERIFY_TRIALS,
             verify_seed: int = 1, time_limit: float | None = None,
             **overrides: Any) -> Plan:
        """Plan the headings that gather the belief into one cell (active localization).

        Parameters
        ----------
        settings : Settings, optional
            Planner parameters (default: ``Settings()``, the default planner).
        prior : ndarray of shape (m,), optional
            Initial belief; uniform along the boundary (the paper's eq. 2) by default.
        jobs : int
            Worker processes for the candidates; the plan does not depend on it. 0: the
            machine's cores on a large map, else one process.
        progress : callable, optional
            ``progress(stages, entropy, peak)`` as the search advances.
        phase : callable, optional
            Receives one line whenever the planner enters a new phase or sweep.
        verify : int
            Simulated robots that check each plan the model says localizes (0: none); a
            plan counts as localized only if their success reaches 1 - delta too.
        verify_seed : int
            Their random seed.
        time_limit : float, optional
            Seconds from now by which the plan, verified, is returned: the searches stop in
            time and the best plan found by then is returned (``out_of_time`` if it does not
            localize). None: no limit.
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
        if s.goal is not None:
            s = replace(s, goal=self.check_goal(s.goal))
        if verify < 0 or verify_seed < 0:
            raise InputError(f"verification needs trials >= 0 and a seed >= 0, got {verify} "
                             f"and {verify_seed}")

        if time_limit is not None and not (math.isfinite(time_limit) and time_limit > 0):
            raise InputError(f"the time limit must be a positive number of seconds, got "
                             f"{time_limit}")
        deadline = None if time_limit is None else time.monotonic() + time_limit
        check = verifier(self.physics, self.epsilon, self.snap, s, verify, verify_seed, phase)
        made = make_plan(self.cells, self.profiles, lambda: self.geometry, s, prior=prior,
                         jobs=jobs, progress=progress, store=self, phase=phase,
                         verify=check if verify else None,
                         endgame=(self.cspace, self.physics), deadline=deadline)
        if not (verify and made.localized):
            return made
        if phase is not None:
            phase(f"robustness: the plan under other noise and spin rates ({verify:,} each)")
        return replace(made, robustness=robustness(self.physics, self.epsilon, self.snap, made,
                                                   verify, verify_seed))

    def check_goal(self, point: tuple[float, float]) -> tuple[float, float]:
        """Return the goal the robot's centre can reach (:func:`~.reach.reachable_goal`)."""
        return reachable_goal(self.map, self.cspace, point, self.warn)

    def plan_json(self, plan: Plan, robot: RobotProfile | None = None) -> str:
        """Return a plan made on this world as plan-format JSON, with the map options.

        ``robot``, when given, is recorded as the profile the plan was made for.
        """
        return dumps(plan, self.map, self.epsilon, self.options.record(),
                     None if robot is None else robot.to_dict())

    def simulate(self, plan: Plan | Mapping[str, Any], trials: int = 10_000, seed: int = 1, *,
                 sigma: float | None = None,
                 start: tuple[float, float] | Literal["anywhere", "boundary"] | None = None,
                 independent: bool = False, keep: int = 0,
                 progress: Progress | None = None, initial_sigma: float | None = None,
                 bias: float = 0.0, bias_sigma: float | None = None,
                 stopping: Stopping | None = None, jobs: int = 1) -> Outcome:
        """Check a plan by Monte Carlo simulation of the robot's physics.

        The robots move in :attr:`physics`, whose arcs are far finer than the model's.

        Parameters
        ----------
        plan : Plan or mapping
            A :class:`~blindloc.planning.Plan`, or a plan document (the plan format, as
            :func:`blindloc.planning.planio.parse_plan` returns it) made for this world.
        trials, seed : int
            Simulated robots; the random seed (the outcome depends on nothing else).
        sigma : float, optional
            Per-stage heading error std. dev., radians (default: the plan's).
        start : tuple of float, "anywhere" or "boundary", optional
            Start every robot here, metres; or uniformly by area in C ("anywhere"), or
            along its boundary ("boundary"). Default: where the plan says its robot starts.
        independent : bool
            Draw each stage's error afresh from N(0, k sigma^2), as the seed's model
            assumes, instead of accumulating one error.
        keep : int
            Record the paths of this many robots.
        progress : callable, optional
            ``progress(stages_done, stages)``.
        initial_sigma : float, optional
            Std. dev. of the initial heading error, radians (default: the plan's).
        bias : float
            Spin-rate bias: every turn is ``1 + bias`` times the plan's.
        bias_sigma : float, optional
            Std. dev. of a spin-rate bias drawn per robot and added (default: the plan's).
        stopping : Stopping, optional
            How far the drives the clock stops go (default: the plan's).
        jobs : int
            Worker processes for the blocks of robots (0: every core); the same outcome.

        Returns
        -------
        Outcome
            Success within epsilon of the plan's result point, with its 95% interval.
        """
        return simulate_terms(self.physics, self.epsilon, self.snap, plan_terms(plan), trials,
                              seed, sigma=sigma, start=start, independent=independent,
                              keep=keep, progress=progress, initial_sigma=initial_sigma,
                              bias=bias, bias_sigma=bias_sigma, stopping=stopping,
                              jobs=jobs)


def load(path: str | Path, epsilon: float = 0.05, robot_radius: float | None = None,
         cache: bool | str | Path | None = True, warn: Callable[[str], None] | None = None,
         options: MapOptions | None = None) -> World:
    """Read a map and build its configuration space and cells.

    Parameters
    ----------
    path : str or Path
        A polygon map (YAML or JSON), a GeoJSON polygon, a ROS ``map.yaml``, ``-`` for
        standard input, or the name of an example map (``lab``; see :func:`bundled_maps`).
    epsilon : float
        Cell half-length, metres: cells are at most ``2 * epsilon`` long.
    robot_radius : float, optional
        Metres; overrides the map's own radius (GeoJSON and ROS maps: 0.17, a Roomba).
    cache : bool, str or Path
        True: cache profiles and path graphs in ``$XDG_CACHE_HOME/blindloc``; a directory:
        cache there; False: no cache.
    warn : callable, optional
        Receives one line per cache problem (default: a :class:`BlindlocWarning`).
    options : MapOptions, optional
        The piece of free space to keep (``region``) and, for a ROS map, how to trace it.
        Pieces the robot cannot reach are dropped and listed in :attr:`World.dropped`.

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
    source = resolve_map(str(path))
    o = options or MapOptions()
    world, under, traced_out = read_map_file(source, robot_radius, o)
    cspace = configuration_space(world, epsilon, o.region)
    return World(world, cspace, discretize(cspace), source=source, cache_dir=cache_dir_of(cache),
                 underlay=under, options=o, traced_out=traced_out, warn=warn or _warn)
