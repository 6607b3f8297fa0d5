"""The ``blindloc`` command line: parse, call one core function, present the result.

Data goes to stdout, talk (summaries, progress, warnings, errors) to stderr. Every error on
bad input is one red line naming the file and what is wrong, with exit code 1.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import typing
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, replace
from enum import IntEnum
from pathlib import Path
from typing import Annotated, Any, Literal, cast

import numpy as np
import typer
from numpy.typing import NDArray
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text
from shapely.geometry import box

from blindloc import __version__
from blindloc.belief import (
    EntropyKind,
    entropy,
    nearest_cell,
    peak,
    point_prior,
    region_prior,
    step,
    uniform_prior,
)
from blindloc.cache import (
    atomic_write,
    cache_key,
    cache_path,
    default_cache_dir,
    graph_key,
    load_graph,
    load_profiles,
    save_cells,
    save_graph,
    save_profiles,
)
from blindloc.cells import Cells, discretize
from blindloc.cspace import CSpace, configuration_space
from blindloc.errors import BlindlocError, CacheError, InputError, MapError
from blindloc.joint import joint_prior, joint_step
from blindloc.maps import ROOMBA_RADIUS, Map, parse_map
from blindloc.paths import Geometry, path_graph
from blindloc.planio import dumps, parse_plan
from blindloc.planning import Model, Search, Settings
from blindloc.planning import plan as make_plan
from blindloc.rosmap import (
    free_region,
    is_ros_map,
    map_text,
    occupancy,
    parse_meta,
    polygonize,
    ros_sha256,
)
from blindloc.simulate import SLACK as SUCCESS_SLACK
from blindloc.simulate import simulate as run_simulation
from blindloc.visibility import Profiles, visibility_profiles


class ExitCode(IntEnum):
    """Exit codes a shell script can rely on."""

    OK = 0
    #: Bad input: a malformed map, an unreadable file, a value out of range.
    BAD_INPUT = 1
    #: Bad usage: an unknown option or a missing argument.
    USAGE = 2
    #: The job ran but did not reach its goal (a plan that does not localize).
    NOT_REACHED = 3
    #: ``execute`` stopped the robot for safety (a wheel drop, a cliff, no bump in time).
    SAFETY_ABORT = 4
    #: The serial link to the robot failed.
    LINK_ERROR = 5
    INTERRUPTED = 130
    #: The reader of stdout went away (128 + SIGPIPE).
    BROKEN_PIPE = 141


EPILOG = ("Exit codes: 0 ok, 1 bad input (one line on stderr says what), 2 bad usage, "
          "3 goal not reached (a plan that does not localize, a simulation below 1 - delta), "
          "4 execute aborted for safety, 5 serial link error, "
          "130 interrupted, 141 stdout closed by its reader. Lengths are metres, angles "
          "radians counter-clockwise from +x.")

app = typer.Typer(
    name="blindloc",
    help="Localize a blind robot (bump switch + clock) in a known polygonal map.",
    epilog=EPILOG,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)
err = Console(stderr=True, highlight=False, soft_wrap=True, markup=False)

MapArg = Annotated[str, typer.Argument(
    metavar="MAP", help="Map file (YAML, JSON or GeoJSON; see the map format), or - for stdin.",
    show_default=False)]
EpsilonOpt = Annotated[float, typer.Option(
    "--epsilon", "-e", metavar="M", help="Cell half-length in metres: cells are at most "
    "2*epsilon long, and arcs of C are cut into segments no longer than epsilon.")]
RadiusOpt = Annotated[float | None, typer.Option(
    "--robot-radius", "-r", metavar="M", show_default="the map's own",
    help="Robot radius in metres, overriding the map's (GeoJSON default: 0.17, a Roomba).")]
CacheDirOpt = Annotated[Path | None, typer.Option(
    "--cache-dir", metavar="DIR", show_default="$XDG_CACHE_HOME/blindloc",
    help="Where visibility profiles are cached, keyed by map SHA-256, epsilon and radius.")]
NoCacheOpt = Annotated[bool, typer.Option(
    "--no-cache", help="Neither read nor write the visibility cache.")]
EntropyOpt = Annotated[str, typer.Option(
    "--entropy", metavar="true|paper",
    help="true: the differential entropy -sum P log(P/len); paper: the paper's eq. (6).")]
QuietOpt = Annotated[bool, typer.Option(
    "--quiet", "-q", help="No summary or progress on stderr (errors still show).")]


def _show_version(value: bool) -> None:
    if value:
        typer.echo(f"blindloc {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    traceback: Annotated[bool, typer.Option(
        "--traceback", help="On an error, show the Python traceback (for debugging).")] = False,
    version: Annotated[bool, typer.Option(
        "--version", help="Print the version and exit.", is_eager=True,
        callback=_show_version)] = False,
) -> None:
    """Localize a blind robot (bump switch + clock) in a known polygonal map.

    Read a map, build the configuration space of the disk robot, cut its boundary into
    cells, compute what a straight drive from each cell reaches, and track the belief.
    """


def warn(message: str) -> None:
    """Print a warning line on stderr (plain text: no markup is interpreted)."""
    err.print(Text.assemble(("warning:", "yellow"), " ", message))


# ---------------------------------------------------------------------------- loading


def read_map(path: str, robot_radius: float | None) -> Map:
    """Read and parse a map file, ``-`` for stdin; a ROS map_server yaml is converted."""
    if path == "-":
        return parse_map(sys.stdin.buffer.read(), "<stdin>", robot_radius)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MapError(path, f"cannot read the map: {exc.strerror or exc}") from None
    if Path(path).suffix.lower() in (".yaml", ".yml") and is_ros_map(data.decode("utf-8",
                                                                                  "replace")):
        return read_ros_map(path, data, robot_radius)[0]
    return parse_map(data, path, robot_radius)


def _underlay(path: str) -> Any:
    """Return the occupancy grid under a ROS map, for render (None for a polygon map)."""
    from blindloc.render import Underlay

    if path == "-" or Path(path).suffix.lower() not in (".yaml", ".yml"):
        return None
    data = Path(path).read_bytes()
    text = data.decode("utf-8", "replace")
    if not is_ros_map(text):
        return None
    meta = parse_meta(text, path)
    grid = occupancy(meta, (Path(path).parent / meta.image).read_bytes(), path)
    return Underlay(grid=grid, resolution=meta.resolution, origin=meta.origin)


def read_ros_map(path: str, data: bytes, robot_radius: float | None,
                 simplify: float | None = None, min_hole_area: float | None = None,
                 region: tuple[float, float] | None = None, unknown_free: bool = False
                 ) -> tuple[Map, str]:
    """Convert a ROS map (yaml + image) to a polygon map; also return the map's YAML text."""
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
    return replace(world, sha256=ros_sha256(data, image)), text


@dataclass(frozen=True)
class World:
    """A map with its configuration space and cells."""

    map: Map
    cspace: CSpace
    cells: Cells


def build(path: str, epsilon: float, robot_radius: float | None) -> World:
    """Read a map and discretize its configuration space."""
    if not (math.isfinite(epsilon) and epsilon > 0):
        raise InputError(f"--epsilon must be a positive number of metres, got {epsilon:g}")
    if robot_radius is not None and not (math.isfinite(robot_radius) and robot_radius >= 0):
        raise InputError(f"--robot-radius must be a number of metres >= 0, got {robot_radius:g}")
    world = read_map(path, robot_radius)
    cspace = configuration_space(world, epsilon)
    return World(world, cspace, discretize(cspace))


@contextmanager
def progress_bar(label: str, quiet: bool) -> Iterator[Any]:
    """Yield a ``callback(done, total)`` that drives a rich progress bar on stderr."""
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/"
                  "{task.total}"), TimeElapsedColumn(), console=err, transient=True,
                  disable=quiet or not err.is_terminal) as bar:
        task = bar.add_task(label, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update


def profiles_for(w: World, cache_dir: Path | None, no_cache: bool,
                 quiet: bool) -> tuple[Profiles, str]:
    """Return the visibility profiles, from the cache when a sound entry exists."""
    key = cache_key(w.map.sha256, w.cells.epsilon, w.map.robot_radius, w.cells)
    path = cache_path(cache_dir or default_cache_dir(), key)
    if not no_cache:
        try:
            return load_profiles(path, key, len(w.cells)), f"cache {path}"
        except FileNotFoundError:
            pass
        except CacheError as exc:
            warn(f"ignoring the visibility cache: {exc}; recomputing")
    with progress_bar("visibility", quiet) as update:
        profiles = visibility_profiles(w.cspace, w.cells, progress=update)
    if no_cache:
        return profiles, "computed"
    try:
        save_profiles(path, profiles, key)
    except OSError as exc:
        warn(f"could not write the visibility cache {path}: {exc}")
        return profiles, "computed"
    return profiles, f"computed, cached in {path}"


class _PipeClosed(Exception):
    """Stdout's reader went away; not an OSError, so that no layer below reports it."""


def emit(data: str | Table) -> None:
    """Write a line (or a rich table) of data to stdout."""
    try:
        if isinstance(data, str):
            sys.stdout.write(data + "\n")
        else:
            Console(highlight=False).print(data)
        sys.stdout.flush()
    except BrokenPipeError:
        raise _PipeClosed() from None


def check_sigma(sigma: float) -> None:
    """Reject a heading error outside [0, 10] radians."""
    if not (math.isfinite(sigma) and 0 <= sigma <= 10):
        raise InputError(f"--sigma must be a number of radians in [0, 10], got {sigma:g}")


def check_entropy(kind: str) -> EntropyKind:
    """Return a valid --entropy value."""
    if kind not in ("true", "paper"):
        raise InputError(f"--entropy must be 'true' or 'paper', got {kind!r}")
    return "true" if kind == "true" else "paper"


def check_search(kind: str) -> Search:
    """Return a valid --search value."""
    for ok in typing.get_args(Search):
        if kind == ok:
            return cast(Search, ok)
    raise InputError(f"--search must be 'greedy', 'beam', 'rooms' or 'auto', got {kind!r}")


def check_model(kind: str) -> Model:
    """Return a valid --model value."""
    if kind not in ("joint", "paper"):
        raise InputError(f"--model must be 'joint' or 'paper', got {kind!r}")
    return "joint" if kind == "joint" else "paper"


ModelOpt = Annotated[str, typer.Option(
    "--model", metavar="joint|paper",
    help="joint: a belief over (cell, accumulated heading error), as the robot's physics "
         "is; paper: the seed's update (a fresh N(0, k sigma^2) error each stage).")]


def write_output(path: Path, write: Callable[[], None]) -> None:
    """Run ``write``; a file system error becomes a one-line InputError naming ``path``."""
    try:
        write()
    except OSError as exc:
        where = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(path) else ""
        raise InputError(f"{path}: cannot write: {exc.strerror or exc}{where}") from None


def geometry_for(w: World, cache_dir: Path | None, no_cache: bool) -> Geometry:
    """Return the path geometry of C, its reflex-vertex graph from the cache when sound."""
    key = graph_key(cache_key(w.map.sha256, w.cells.epsilon, w.map.robot_radius, w.cells))
    path = cache_path(cache_dir or default_cache_dir(), key)
    graph = None
    if not no_cache:
        try:
            graph = load_graph(path, key)
        except FileNotFoundError:
            pass
        except CacheError as exc:
            warn(f"ignoring the path cache: {exc}; recomputing")
    if graph is None:
        graph = path_graph(w.cspace)
        if not no_cache:
            try:
                save_graph(path, graph, key)
            except OSError as exc:
                warn(f"could not write the path cache {path}: {exc}")
    return Geometry(w.cspace, graph)


def parse_floats(text: str, what: str, count: int | None = None) -> list[float]:
    """Parse a comma-separated list of finite numbers."""
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise InputError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise InputError(f"{what}: expected finite numbers, got {text!r}")
    if count is not None and len(values) != count:
        raise InputError(f"{what}: expected {count} numbers, got {len(values)}")
    return values


def _rounded(a: Any) -> Any:
    return np.round(np.asarray(a, dtype=np.float64), 9).tolist()


# ---------------------------------------------------------------------------- commands


@app.command("discretize",
             epilog="Example: blindloc discretize maps/lab.yaml --epsilon 0.05 --json > cells.json")
def discretize_cmd(
    map_file: MapArg,
    epsilon: EpsilonOpt = 0.05,
    robot_radius: RadiusOpt = None,
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", metavar="FILE", help="Write the cells to this .npz file.")] = None,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print the cells as one JSON object on stdout.")] = False,
    quiet: QuietOpt = False,
) -> None:
    """Build the configuration space and cut its boundary into cells.

    A summary (cells, perimeter, edges, shortest and longest cell) goes to stderr; the cells
    go to the -o file and, with --json, to stdout.
    """
    w = build(map_file, epsilon, robot_radius)
    c = w.cells
    summary = {
        "map": {"name": w.map.name, "sha256": w.map.sha256},
        "epsilon": epsilon, "robot_radius": w.map.robot_radius,
        "cells": len(c), "edges": len(c.edge_first) - 1, "rings": len(w.cspace.rings),
        "perimeter": round(c.perimeter, 9), "shortest": round(float(c.length.min()), 9),
        "longest": round(float(c.length.max()), 9),
    }
    if not quiet:
        err.print(f"{w.map.name}: {len(c)} cells on {summary['edges']} edges "
                  f"({summary['rings']} rings), perimeter {c.perimeter:.3f} m, "
                  f"cells {c.length.min():.4f}..{c.length.max():.4f} m")
    if output is not None:
        meta = {"map_sha256": w.map.sha256, "epsilon": epsilon,
                "robot_radius": w.map.robot_radius}
        write_output(output, lambda: save_cells(output, c, meta))
        if not quiet:
            err.print(f"wrote {output}")
    if as_json:
        data = {**summary, "cell_data": {
            "start": _rounded(c.start), "end": _rounded(c.end), "mid": _rounded(c.mid),
            "length": _rounded(c.length), "edge": c.edge.tolist(), "ring": c.ring.tolist(),
            "normal": _rounded(c.normal)}}
        emit(json.dumps(data))


@app.command(epilog="Example: blindloc visibility maps/office.yaml -o office-vis.npz")
def visibility(
    map_file: MapArg,
    epsilon: EpsilonOpt = 0.05,
    robot_radius: RadiusOpt = None,
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", metavar="FILE",
        help="Also write the profiles and cells to this .npz file.")] = None,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Compute each cell's visibility profile: which cell a drive reaches at each heading.

    Profiles are cached (see --cache-dir); a summary goes to stderr.
    """
    t0 = time.perf_counter()
    w = build(map_file, epsilon, robot_radius)
    profiles, origin = profiles_for(w, cache_dir, no_cache, quiet)
    seconds = time.perf_counter() - t0
    if output is not None:
        key = cache_key(w.map.sha256, epsilon, w.map.robot_radius, w.cells)
        write_output(output, lambda: save_profiles(output, profiles, key, cells=w.cells))
    if not quiet:
        per = np.diff(profiles.offsets)
        err.print(f"{w.map.name}: {len(w.cells)} cells, {len(profiles.lo)} intervals "
                  f"({per.mean():.1f} per cell, at most {per.max()}), {seconds:.2f} s ({origin})")
        if output is not None:
            err.print(f"wrote {output}")


@app.command(epilog="Example: blindloc track maps/lab.yaml --headings 1.57,0,-1.57 --json")
def track(
    map_file: MapArg,
    headings: Annotated[str, typer.Option(
        "--headings", "-u", show_default=False, metavar="U1,U2,...",
        help="Commanded absolute headings, radians, comma-separated, one per stage; "
             "- reads them from stdin (commas or one per line).")],
    sigma: Annotated[float, typer.Option(
        metavar="RAD",
        help="Per-stage heading error std. dev., radians, 0..10 (it accumulates: "
             "sigma*sqrt(k) at stage k).")] = 0.01,
    epsilon: EpsilonOpt = 0.05,
    robot_radius: RadiusOpt = None,
    start: Annotated[str | None, typer.Option(
        metavar="X,Y",
        help="Known start point X,Y in metres: all mass on the nearest cell.")] = None,
    start_region: Annotated[str | None, typer.Option(
        metavar="X0,Y0,X1,Y1",
        help="Start region box X0,Y0,X1,Y1 in metres: uniform along the boundary inside it "
             "(default: uniform over the whole boundary).")] = None,
    entropy_kind: EntropyOpt = "true",
    model: ModelOpt = "joint",
    as_json: Annotated[bool, typer.Option(
        "--json", help="One JSON object per stage on stdout (JSON lines).")] = False,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Passive localization: follow the belief over cells through given headings.

    For an external decision maker: after each stage, print the entropy, the most probable
    cell, its mass (peak) and its midpoint.
    """
    if headings == "-":
        if map_file == "-":
            raise InputError("the map and --headings cannot both come from stdin")
        headings = sys.stdin.read().replace("\n", ",")
    us = parse_floats(headings, "--headings")
    check_sigma(sigma)
    kind = check_entropy(entropy_kind)
    w = build(map_file, epsilon, robot_radius)
    if start is not None and start_region is not None:
        raise InputError("give --start or --start-region, not both")
    if start is not None:
        x, y = parse_floats(start, "--start", 2)
        _, near = nearest_cell(w.cells, (x, y))
        if near > 2 * epsilon + w.map.robot_radius:
            raise InputError(f"--start {x:g},{y:g} is {near:.3g} m from the boundary of the "
                             "configuration space; a robot starts against a wall")
        belief = point_prior(w.cells, (x, y))
    elif start_region is not None:
        x0, y0, x1, y1 = parse_floats(start_region, "--start-region", 4)
        belief = region_prior(w.cells, box(min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)))
    else:
        belief = uniform_prior(w.cells)
    belief_model = check_model(model)
    profiles, _ = profiles_for(w, cache_dir, no_cache, quiet)
    rows: list[dict[str, Any]] = []
    # With sigma 0 the two models are the same and the joint one has nothing to track.
    joint = joint_prior(belief, sigma, len(us)) if belief_model == "joint" and sigma > 0 \
        else None
    for k, u in enumerate(us, start=1):
        if joint is not None:
            joint = joint_step(joint, profiles, u, k, sigma)
            belief = joint.marginal()
        else:
            belief = step(belief, profiles, u, k, sigma)
        cell, mass = peak(belief)
        row = {"stage": k, "heading": u,
               "entropy": round(entropy(belief, w.cells, kind), 9),
               "peak": round(mass, 12), "cell": cell,
               "point": [round(float(v), 9) for v in w.cells.mid[cell]]}
        rows.append(row)
        if as_json:
            emit(json.dumps(row))
    if not as_json:
        table = Table(title=f"{w.map.name}: belief after each stage (sigma {sigma:g} rad)")
        for col in ("stage", "heading", "entropy", "peak", "cell", "point"):
            table.add_column(col, justify="right")
        for r in rows:
            table.add_row(str(r["stage"]), f"{r['heading']:.4f}", f"{r['entropy']:.4f}",
                          f"{r['peak']:.4f}", str(r["cell"]),
                          f"({r['point'][0]:.3f}, {r['point'][1]:.3f})")
        emit(table)


@app.command(epilog="Example: blindloc plan maps/lab.yaml -o lab-plan.json; echo $?  "
                    "(0 localized, 3 stopped short)")
def plan(
    map_file: MapArg,
    output: Annotated[str, typer.Option(
        "--output", "-o", metavar="FILE",
        help="Where to write the plan (JSON, the plan format); - for stdout.")] = "-",
    epsilon: EpsilonOpt = 0.05,
    robot_radius: RadiusOpt = None,
    sigma: Annotated[float, typer.Option(
        metavar="RAD", help="Per-stage heading error std. dev., radians, 0..10.")] = 0.01,
    alpha: Annotated[float, typer.Option(
        metavar="P", help="Largest allowed chance, in (0, 0.5], that a drive fails to leave "
                          "its wall (AdjustAction).")] = 0.1,
    candidates: Annotated[int, typer.Option(
        "--candidates", "-n", metavar="N",
        help="Cell pairs (highest P_i P_j first) tried for each subplan.")] = 10,
    delta: Annotated[float, typer.Option(
        metavar="P", help="Stop once one cell holds at least 1 - delta of the mass.")] = 0.05,
    max_steps: Annotated[int, typer.Option(
        metavar="K", help="Most stages in the plan.")] = 200,
    initial_heading: Annotated[float, typer.Option(
        metavar="RAD", help="The heading the robot faces at the start, radians.")] = 0.0,
    entropy_kind: EntropyOpt = "true",
    alphas: Annotated[str | None, typer.Option(
        metavar="P1,P2,...", help="Beyond the paper: also try these alphas for every "
                                  "candidate pair.")] = None,
    widen: Annotated[int, typer.Option(
        metavar="W", help="Beyond the paper: when no top-N pair helps, try the top W*N "
                          "pairs before stopping (1: the paper's rule).")] = 1,
    directions: Annotated[int, typer.Option(
        metavar="D", help="Beyond the paper: also try D evenly spaced headings as "
                          "one-stage candidates (0: off).")] = 0,
    settle: Annotated[int, typer.Option(
        metavar="S", help="Beyond the paper: after a merge, repeat the last heading up to S "
                          "stages (0: off).")] = 0,
    rate: Annotated[bool, typer.Option(
        "--rate", help="Beyond the paper: pick the candidate that lowers the entropy most "
                       "per stage.")] = False,
    search: Annotated[str, typer.Option(
        metavar="auto|greedy|beam|rooms",
        help="greedy: the paper's Algorithm 4. beam (beyond the paper): keep the "
             "--beam-width beliefs whose mass is closest to one meeting place (shortest "
             "paths, metres) over --directions headings (32 when 0) each stage; ignores "
             "the pair options. rooms (beyond the paper): a beam search that gathers the "
             "mass into one room, then into one corner of it, scored by the expected number "
             "of noisy drives the mass needs to get there; one process. auto: greedy; while "
             "the plan does not localize, then beam, rooms and greedy with wider options "
             "(cheapest first); "
             "the best plan wins.")] = "auto",
    model: ModelOpt = "joint",
    beam_width: Annotated[int, typer.Option(
        metavar="B", help="Beliefs the beam search keeps per stage.")] = 10,
    jobs: Annotated[int, typer.Option(
        "--jobs", "-j", metavar="J", help="Worker processes for the candidates (the plan "
                                          "does not depend on it).")] = 1,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Active localization: plan the headings that gather the belief into one cell.

    Algorithms 2-4 of the paper. The plan goes to -o (stdout by default) as JSON; a summary
    and progress go to stderr. Exit 0 when the plan localizes (peak >= 1 - delta), 3 when the
    planner stopped short (the plan is still written, with "localized": false).
    """
    check_sigma(sigma)
    kind = check_entropy(entropy_kind)
    extra = tuple(parse_floats(alphas, "--alphas")) if alphas else ()
    if jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {jobs}")
    settings = Settings(sigma=sigma, alpha=alpha, candidates=candidates, delta=delta,
                        max_steps=max_steps, initial_heading=initial_heading, entropy=kind,
                        alphas=extra, widen=widen, directions=directions, rate=rate,
                        settle=settle, search=check_search(search),
                        beam_width=beam_width, model=check_model(model))
    if output != "-":
        _check_output(Path(output))
    t0 = time.perf_counter()
    w = build(map_file, epsilon, robot_radius)
    profiles, _ = profiles_for(w, cache_dir, no_cache, quiet)
    geometry = geometry_for(w, cache_dir, no_cache)
    with Progress(TextColumn("{task.description}"), TimeElapsedColumn(), console=err,
                  transient=True, disable=quiet or not err.is_terminal) as bar:
        task = bar.add_task("planning")

        def update(stages: int, h: float, mass: float) -> None:
            bar.update(task, description=f"planning: stage {stages}, entropy {h:.3f}, "
                                         f"peak {mass:.4f}")

        result = make_plan(w.cells, profiles, geometry, settings, jobs=jobs, progress=update)
    text = dumps(result, w.map, epsilon)
    put_text(output, text)
    if not quiet:
        x, y = result.point
        err.print(f"{w.map.name}: {len(result.steps)} stages, peak {result.probability:.4f} "
                  f"on the cell at ({x:.3f}, {y:.3f}), "
                  f"{'localized' if result.localized else 'NOT localized'}, "
                  f"{time.perf_counter() - t0:.1f} s"
                  + ("" if output == "-" else f"; wrote {output}"))
    if not result.localized:
        raise typer.Exit(ExitCode.NOT_REACHED)


def read_text(path: str, what: str) -> tuple[str, str]:
    """Return the text of a file (``-``: stdin) and the name to use in messages."""
    if path == "-":
        return sys.stdin.read(), "<stdin>"
    try:
        return Path(path).read_text(encoding="utf-8"), path
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise InputError(f"{path}: cannot read the {what}: {reason}") from None


@dataclass(frozen=True)
class PlanRun:
    """A plan file with the map it was made for, rebuilt at the plan's epsilon and radius."""

    doc: dict[str, Any]
    world: World
    headings: list[float]

    @property
    def epsilon(self) -> float:
        """The plan's cell half-length, metres (also the success radius)."""
        return float(self.doc["model"]["epsilon"])


def load_plan(plan_file: str, map_file: str) -> PlanRun:
    """Read a plan and its map; refuse a map other than the one the plan was made for."""
    if plan_file == "-" and map_file == "-":
        raise InputError("the plan and the map cannot both come from stdin")
    text, source = read_text(plan_file, "plan")
    doc = parse_plan(text, source)
    model = doc["model"]
    eps, radius = model["epsilon"], model["robot_radius"]
    w = build(map_file, float(eps), float(radius))
    want = doc["map"]["sha256"]
    if w.map.sha256 != want:
        raise InputError(f"{source} was made for the map {doc['map']['name']!r} "
                         f"(sha256 {str(want)[:12]}...), not for {map_file} "
                         f"(sha256 {w.map.sha256[:12]}...)")
    return PlanRun(doc, w, [float(st["heading"]) for st in doc["steps"]])


def replay(run: PlanRun, profiles: Profiles, sigma: float, model: Model
           ) -> list[NDArray[np.float64]]:
    """Return the predicted belief before the first stage and after every stage of a plan."""
    beliefs = [uniform_prior(run.world.cells)]
    joint = joint_prior(beliefs[0], sigma, len(run.headings)) \
        if model == "joint" and sigma > 0 else None
    for k, u in enumerate(run.headings, start=1):
        if joint is not None:
            joint = joint_step(joint, profiles, u, k, sigma)
            beliefs.append(joint.marginal())
        else:
            beliefs.append(step(beliefs[-1], profiles, u, k, sigma))
    return beliefs


def plan_model(run: PlanRun) -> Model:
    """Return the belief model a plan was made with (older plans: the paper's)."""
    return "joint" if run.doc["model"].get("belief") == "joint" else "paper"


def write_bytes(output: str, data: bytes) -> None:
    """Write binary output to a file (atomically) or, for ``-``, to stdout."""
    if output == "-":
        try:
            sys.stdout.buffer.write(data)
            sys.stdout.buffer.flush()
        except BrokenPipeError:
            raise _PipeClosed() from None
        return
    target = Path(output)
    _check_output(target)
    write_output(target, lambda: atomic_write(target, data))


@app.command(epilog="Example: blindloc simulate lab-plan.json --map maps/lab.yaml --json | "
                    "jq .success")
def simulate(
    plan_file: Annotated[str, typer.Argument(
        metavar="PLAN", help="Plan file (JSON, the plan format), or - for stdin.",
        show_default=False)],
    map_file: Annotated[str, typer.Option(
        "--map", "-m", metavar="MAP", show_default=False,
        help="The map the plan was made for (its SHA-256 must match the plan's).")],
    trials: Annotated[int, typer.Option(metavar="N", help="Simulated robots.")] = 10_000,
    seed: Annotated[int, typer.Option(
        metavar="S", help="Random seed: the same seed gives the same numbers.")] = 1,
    sigma: Annotated[float | None, typer.Option(
        metavar="RAD", show_default="the plan's",
        help="Per-stage heading error std. dev., radians.")] = None,
    noise_scale: Annotated[float, typer.Option(
        metavar="X", help="Multiply the heading error's std. dev. by X (robustness).")] = 1.0,
    start: Annotated[str | None, typer.Option(
        metavar="X,Y", help="Start every robot here, metres (default: uniformly along the "
                            "boundary of the configuration space).")] = None,
    independent: Annotated[bool, typer.Option(
        "--independent-errors",
        help="Draw each stage's error afresh from N(0, k sigma^2), as the seed's model "
             "assumes, instead of accumulating one error.")] = False,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print one JSON object on stdout instead of a table.")] = False,
    plot: Annotated[str | None, typer.Option(
        metavar="FILE", help="Also draw predicted vs observed final distances (PNG or SVG).")
    ] = None,
    model: Annotated[str | None, typer.Option(
        "--model", metavar="joint|paper", show_default="the plan's",
        help="Recompute the prediction with this belief model at the simulated sigma "
             "(also done when --sigma or --noise-scale is given).")] = None,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Check a plan by Monte Carlo simulation of the robot's physics.

    Each stage adds r_k ~ N(0, sigma^2) to the robot's accumulated heading error, turns to
    the planned heading plus that error and drives to the first wall (a heading into its own
    wall leaves it where it is). A trial succeeds when it ends within epsilon of the plan's
    result point. Exit 0 when the observed success is >= 1 - delta (the plan's delta), 3
    when it is not.
    """
    if not (math.isfinite(noise_scale) and noise_scale >= 0):
        raise InputError(f"--noise-scale must be a number >= 0, got {noise_scale:g}")
    if plot is not None:
        suffix = Path(plot).suffix.lower()
        if suffix not in (".png", ".svg"):
            raise InputError(f"--plot {plot}: the file name must end in .png or .svg")
        _check_output(Path(plot))
        if not Path(plot).resolve().parent.is_dir():
            raise InputError(f"--plot {plot}: no such directory")
    chosen = None if model is None else check_model(model)
    run = load_plan(plan_file, map_file)
    base = float(run.doc["model"]["sigma"]) if sigma is None else sigma
    check_sigma(base)
    noise = base * noise_scale
    if not noise <= 10:
        raise InputError(f"sigma x --noise-scale must be at most 10 radians, got {noise:g}")
    point = None if start is None else tuple(parse_floats(start, "--start", 2))
    target = (float(run.doc["result"]["point"][0]), float(run.doc["result"]["point"][1]))
    with progress_bar("simulating", quiet) as update:
        out = run_simulation(run.world.cspace, run.headings, noise, target, run.epsilon,
                             trials=trials, seed=seed,
                             start=None if point is None else (point[0], point[1]),
                             independent=independent, progress=update)
    # The plan's own claim, unless asked to predict for other conditions.
    recompute = chosen is not None or sigma is not None or noise_scale != 1.0
    predictor = chosen or plan_model(run)
    predicted = float(run.doc["result"]["probability"])
    belief = None
    if recompute or plot is not None:
        profiles, _ = profiles_for(run.world, cache_dir, no_cache, quiet=True)
        at = noise if recompute else float(run.doc["model"]["sigma"])
        belief = replay(run, profiles, at, predictor)[-1]
        if recompute:
            predicted = float(belief[nearest_cell(run.world.cells, target)[0]])
    delta = float(run.doc["planner"]["delta"])
    passed = out.success >= 1 - delta
    q = np.quantile(out.distance, [0.5, 0.9, 0.99])
    report = {
        "trials": out.trials, "seed": seed, "stages": len(run.headings),
        "success": out.success, "ci95": out.half_width,
        "ci95_interval": [round(v, 12) for v in out.ci95],
        "predicted": predicted, "difference": out.success - predicted,
        "stuck": [round(float(v), 6) for v in out.stuck],
        "sigma": noise, "noise_scale": noise_scale, "independent_errors": independent,
        "start": None if point is None else list(point), "radius": run.epsilon,
        "delta": delta, "passed": passed,
        "prediction": {"model": predictor, "recomputed": recompute},
        "distance": {"p50": float(q[0]), "p90": float(q[1]), "p99": float(q[2]),
                     "max": float(out.distance.max()), "mean": float(out.distance.mean())},
    }
    if plot is not None and belief is not None:
        from blindloc.render import distance_plot

        cells_d = np.hypot(*(run.world.cells.mid - np.asarray(target)).T)
        fmt: Literal["png", "svg"] = "svg" if plot.lower().endswith(".svg") else "png"
        # The legend counts successes as the report does, the corner at epsilon included.
        image = distance_plot(cells_d, belief, out.distance, run.epsilon + SUCCESS_SLACK,
                              fmt=fmt, title=f"{run.world.map.name}: final distance")
        write_bytes(plot, image)
    if as_json:
        emit(json.dumps(report))
    else:
        table = Table(title=f"{run.world.map.name}: {trials} simulated runs of "
                            f"{len(run.headings)} stages (sigma {noise:g} rad, "
                            f"{'independent' if independent else 'accumulated'} errors)")
        table.add_column("quantity")
        table.add_column("value", justify="right")
        lo, hi = out.ci95
        table.add_row("success (within epsilon of the target)",
                      f"{out.success:.4f}  (95%: {lo:.4f} .. {hi:.4f})")
        table.add_row("predicted by the plan" if not recompute else
                      f"predicted ({predictor} model, sigma {noise:g})", f"{predicted:.4f}")
        table.add_row("difference", f"{out.success - predicted:+.4f}")
        table.add_row("final distance p50 / p90 / p99 / max (m)",
                      " / ".join(f"{v:.3f}" for v in (*q, out.distance.max())))
        worst = int(np.argmax(out.stuck)) if len(out.stuck) else 0
        if len(out.stuck):
            table.add_row("drives that failed to leave the wall",
                          f"mean {out.stuck.mean():.3f}, most {out.stuck[worst]:.3f} "
                          f"(stage {worst + 1})")
            table.add_row("  per stage", " ".join(f"{v:.2f}" for v in out.stuck))
        table.add_row("result", "PASS" if passed else f"FAIL (below 1 - delta = {1 - delta:g})")
        emit(table)
    if plot is not None and not quiet:
        err.print(f"wrote {plot}")
    if not passed:
        raise typer.Exit(ExitCode.NOT_REACHED)


#: Most panels in one figure (an animation shows every stage).
MAX_PANELS = 48


def _stage_list(text: str, stages: int) -> list[int]:
    out = _stages(text, stages)
    if len(out) > MAX_PANELS:
        raise InputError(f"--stages: {len(out)} panels are too many for one figure (at most "
                         f"{MAX_PANELS}); pick stages, or write a .gif to see every stage")
    return out


def _stages(text: str, stages: int) -> list[int]:
    if text == "all":
        return list(range(stages + 1))
    if text == "auto":
        if stages <= 7:
            return list(range(stages + 1))
        return sorted({round(i * stages / 5) for i in range(6)})
    out = []
    for part in text.split(","):
        try:
            k = int(part)
        except ValueError:
            raise InputError(f"--stages: {part.strip()!r} is not a stage number "
                             "(use all, auto or a list like 0,5,10)") from None
        if not 0 <= k <= stages:
            raise InputError(f"--stages: stage {k} is outside 0..{stages}")
        out.append(k)
    return sorted(set(out))


#: Most simulated paths one figure draws.
MAX_PATHS = 1000


@app.command(epilog="Example: blindloc render maps/lab.yaml --plan lab-plan.json -o lab.png")
def render(
    map_file: MapArg,
    output: Annotated[str, typer.Option(
        "--output", "-o", metavar="FILE", show_default=False,
        help="Image to write: .png, .svg, or .gif (animated, one frame per stage); - for "
             "PNG on stdout.")],
    plan_file: Annotated[str | None, typer.Option(
        "--plan", "-p", metavar="PLAN",
        help="A plan for this map: draw the predicted belief at its stages.")] = None,
    stages: Annotated[str, typer.Option(
        metavar="all|auto|K1,K2,...",
        help="Which stages to draw as small multiples (0: the prior). auto: all of a short "
             "plan, else six spread over it.")] = "auto",
    animate: Annotated[bool, typer.Option(
        "--animate", help="Write an animated GIF of every stage (implied by a .gif name).")
    ] = False,
    trajectories: Annotated[int, typer.Option(
        metavar="N", help="Also draw N simulated robot paths (accumulated errors).")] = 0,
    seed: Annotated[int, typer.Option(metavar="S", help="Seed for the paths.")] = 1,
    epsilon: Annotated[float | None, typer.Option(
        "--epsilon", "-e", metavar="M", show_default="0.05, or the plan's",
        help="Cell half-length in metres (a plan brings its own).")] = None,
    robot_radius: RadiusOpt = None,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Draw a map, its configuration space and a plan's belief along the boundary.

    The mass of each boundary cell is a coloured band (as in the paper's figures), with the
    commanded heading of each stage as an arrow. Rendering needs no display.
    """
    from blindloc.render import Frame
    from blindloc.render import animate as make_gif
    from blindloc.render import render as make_figure

    suffix = ".png" if output == "-" else Path(output).suffix.lower()
    if suffix not in (".png", ".svg", ".gif"):
        raise InputError(f"-o {output}: the file name must end in .png, .svg or .gif")
    gif = animate or suffix == ".gif"
    if gif and suffix != ".gif":
        raise InputError(f"--animate writes a GIF: name the output *.gif, not {output}")
    if not 0 <= trajectories <= MAX_PATHS:
        raise InputError(f"--trajectories must lie in 0..{MAX_PATHS}, got {trajectories}")
    if plan_file is not None and (epsilon is not None or robot_radius is not None):
        raise InputError("--epsilon and --robot-radius come from the plan when --plan is "
                         "given")
    if plan_file is not None:
        run = load_plan(plan_file, map_file)
        w, headings = run.world, run.headings
        sigma = float(run.doc["model"]["sigma"])
        title = f"{w.map.name}: plan of {len(headings)} stages"
    else:
        if trajectories:
            raise InputError("--trajectories needs --plan")
        w, headings, sigma = build(map_file, 0.05 if epsilon is None else epsilon,
                                   robot_radius), [], 0.0
        title = w.map.name
    with progress_bar("rendering", quiet):
        profiles, _ = profiles_for(w, cache_dir, no_cache, quiet=True)
        beliefs = replay(run, profiles, sigma, plan_model(run)) if plan_file is not None else \
            [uniform_prior(w.cells)]
        chosen = list(range(len(headings) + 1)) if gif else _stage_list(stages, len(headings))
        frames = [Frame(stage=k, belief=beliefs[k], heading=headings[k - 1] if k else None)
                  for k in chosen]
        paths = None
        if trajectories and plan_file is not None:
            target = (float(run.doc["result"]["point"][0]),
                      float(run.doc["result"]["point"][1]))
            paths = run_simulation(w.cspace, headings, sigma, target, run.epsilon,
                                   trials=trajectories, seed=seed, keep=trajectories).paths
        under = _underlay(map_file)
        if gif:
            data = make_gif(w.map, w.cspace, w.cells, frames, trajectories=paths, title=title,
                            underlay=under)
        else:
            fmt: Literal["png", "svg"] = "svg" if suffix == ".svg" else "png"
            data = make_figure(w.map, w.cspace, w.cells, frames, trajectories=paths, fmt=fmt,
                               title=title, underlay=under)
    write_bytes(output, data)
    if not quiet and output != "-":
        err.print(f"wrote {output} ({len(frames)} {'frames' if gif else 'panels'})")


def _check_output(path: Path) -> None:
    if path.name in ("", ".", "..") or path.is_dir():
        raise InputError(f"{path}: is a directory, not a file to write to")


def put_text(output: str, text: str) -> None:
    """Write text output: to stdout for ``-``, else atomically to the file."""
    if output == "-":
        emit(text.rstrip("\n"))
    else:
        target = Path(output)
        write_output(target, lambda: _write_text(target, text))


def _write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    _check_output(path)
    atomic_write(path, text.encode())


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; return the exit code (the console script's entry point)."""
    args = sys.argv[1:] if argv is None else argv
    try:
        # Standalone mode: Typer reports its own usage errors (exit 2) and exits.
        try:
            app(args=args, prog_name="blindloc")
        finally:
            sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
    except SystemExit as exc:
        sys.stdout.flush()
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BlindlocError as exc:
        if "--traceback" in args:
            raise
        err.print(Text.assemble(("error:", "red"), " ", str(exc)))
        return ExitCode.BAD_INPUT
    except KeyboardInterrupt:
        err.print(Text("interrupted", style="red"))
        return ExitCode.INTERRUPTED
    except (BrokenPipeError, _PipeClosed):
        # The reader closed the pipe (``| head``): stop quietly, as a killed Unix tool would.
        with suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return ExitCode.BROKEN_PIPE
    return ExitCode.OK


@app.command(epilog="Example: blindloc convert maps/turtlebot3-world/map.yaml -o arena.yaml")
def convert(
    ros_map: Annotated[str, typer.Argument(
        metavar="ROS_MAP_YAML", show_default=False,
        help="A ROS map_server map.yaml (its image path is relative to it).")],
    output: Annotated[str, typer.Option(
        "--output", "-o", metavar="FILE", help="Where to write the polygon map (YAML); - for "
                                               "stdout.")] = "-",
    simplify: Annotated[float | None, typer.Option(
        metavar="M", show_default="one pixel",
        help="Simplify the outline with this tolerance, metres.")] = None,
    min_hole_area: Annotated[float | None, typer.Option(
        metavar="M2", show_default="4 pixels",
        help="Drop obstacles (holes) smaller than this, square metres: SLAM specks.")] = None,
    region: Annotated[str | None, typer.Option(
        metavar="X,Y", help="Keep the free region containing this point, metres (default: "
                            "the largest).")] = None,
    unknown_free: Annotated[bool, typer.Option(
        "--unknown-free", help="Treat unknown cells as free (default: as obstacles).")
    ] = False,
    robot_radius: RadiusOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Convert a ROS occupancy-grid map into a blindloc polygon map, to inspect and edit."""
    try:
        data = Path(ros_map).read_bytes()
    except OSError as exc:
        raise MapError(ros_map, f"cannot read the map: {exc.strerror or exc}") from None
    if not is_ros_map(data.decode("utf-8", "replace")):
        raise MapError(ros_map, "not a ROS map_server yaml (it needs 'image' and "
                                "'resolution')")
    point = None if region is None else parse_floats(region, "--region", 2)
    world, text = read_ros_map(ros_map, data, robot_radius, simplify, min_hole_area,
                               None if point is None else (point[0], point[1]), unknown_free)
    cspace = configuration_space(world, 0.05)
    put_text(output, text)
    if not quiet:
        err.print(f"{ros_map}: {len(world.outer)} outer vertices, {len(world.holes)} holes, "
                  f"free area {world.polygon().area:.2f} m^2; configuration space for "
                  f"radius {world.robot_radius:g} m: {cspace.polygon().area:.2f} m^2"
                  + ("" if output == "-" else f"; wrote {output}"))


# The robot's commands live with the robot; importing them registers them on ``app``.
from blindloc.robot import commands as _robot_commands  # noqa: E402,F401

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
