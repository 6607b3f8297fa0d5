"""The Typer app, its exit codes, the options commands share, and the one error handler."""

from __future__ import annotations

import math
import os
import sys
import typing
from contextlib import suppress
from enum import IntEnum
from pathlib import Path
from typing import Annotated, Literal, cast

import typer
from rich.text import Text

from blindloc import __version__
from blindloc.belief.cell import EntropyKind
from blindloc.belief.interior import MAX_INITIAL_SIGMA
from blindloc.belief.interior import check_initial_sigma as interior_sigma
from blindloc.cli.output import PipeClosed, err, warn
from blindloc.cli.threads import one_blas_thread
from blindloc.errors import BlindlocError, InputError
from blindloc.planning import Model, Search
from blindloc.world import MapOptions, PlanRun, World, load, load_plan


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
    #: A measured drive could not have happened on this map (a moved robot, a wrong map).
    INCONSISTENT = 6
    INTERRUPTED = 130
    #: The reader of stdout went away (128 + SIGPIPE).
    BROKEN_PIPE = 141


EPILOG = ("Exit codes: 0 ok, 1 bad input (one line on stderr says what), 2 bad usage, "
          "3 goal not reached (a plan that does not localize, a simulation below 1 - delta), "
          "4 execute aborted for safety, 5 serial link error, 6 a timed drive that could not "
          "have happened on the map (track --durations, execute --online), 130 interrupted, "
          "141 stdout closed by its reader. Lengths are metres, angles "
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

MapArg = Annotated[str, typer.Argument(
    metavar="MAP", help="Map file (YAML, JSON or GeoJSON; see the map format), or - for stdin.",
    show_default=False)]
EpsilonOpt = Annotated[float, typer.Option(
    "--epsilon", "-e", metavar="M", help="Cell half-length in metres: cells are at most "
    "2*epsilon long, and arcs of C are cut into segments no longer than epsilon.")]
RadiusOpt = Annotated[float | None, typer.Option(
    "--robot-radius", "-r", metavar="M", show_default="the profile's, else the map's own",
    help="Robot radius in metres, overriding the profile's and the map's (GeoJSON "
         "default: 0.17, a Roomba).")]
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
ModelOpt = Annotated[str, typer.Option(
    "--model", metavar="joint|paper",
    help="joint: a belief over (cell, accumulated heading error), as the robot's physics "
         "is; paper: the seed's update (a fresh N(0, k sigma^2) error each stage).")]
RegionOpt = Annotated[str | None, typer.Option(
    "--region", metavar="X,Y", show_default="the largest piece",
    help="A point (metres) in the piece of free space to keep, when the robot's radius "
         "splits the map into pieces it cannot travel between; the others are dropped "
         "with a warning.")]
UnknownFreeOpt = Annotated[bool, typer.Option(
    "--unknown-free", help="ROS maps: treat unknown pixels as free (default: as obstacles).")]
SimplifyOpt = Annotated[float | None, typer.Option(
    "--simplify", metavar="M", show_default="one pixel",
    help="ROS maps: simplify the traced outline with this tolerance, metres.")]
MinHoleOpt = Annotated[float | None, typer.Option(
    "--min-hole-area", metavar="M2", show_default="4 pixels",
    help="ROS maps: drop obstacles (holes) smaller than this, square metres: SLAM specks.")]
InitialSigmaOpt = Annotated[float, typer.Option(
    "--initial-heading-sigma", metavar="RAD",
    help="How well the robot faces the initial heading: the std. dev. of its initial "
         "heading error, radians, 0..0.5 (0.05 is about 3 degrees, a careful placement by "
         "eye). Stage k's error then has variance S^2 + k sigma^2.")]


def check_initial_sigma(value: float) -> float:
    """Reject an initial heading sigma outside [0, MAX_INITIAL_SIGMA] radians (one line)."""
    try:
        return interior_sigma(value)
    except InputError:
        raise InputError(f"--initial-heading-sigma must be a number of radians in "
                         f"[0, {MAX_INITIAL_SIGMA:g}] (0.05 is about 3 degrees), "
                         f"got {value:g}") from None


def parse_start(text: str | None, points: bool = True
                ) -> tuple[float, float] | Literal["boundary", "anywhere"] | None:
    """Parse --start: ``boundary``, ``anywhere``, or (with ``points``) a point X,Y."""
    if text is None:
        return None
    word = text.strip().lower()
    if word in ("boundary", "anywhere"):
        return "anywhere" if word == "anywhere" else "boundary"
    if not points:
        raise InputError(f"--start must be boundary or anywhere, got {text!r}")
    try:
        x, y = parse_floats(text, "--start", 2)
    except InputError:
        raise InputError(f"--start must be boundary, anywhere or a point X,Y in metres, "
                         f"got {text!r}") from None
    return x, y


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


def cache_choice(cache_dir: Path | None, no_cache: bool) -> Path | bool:
    """Return ``load``'s cache argument for --cache-dir and --no-cache."""
    if no_cache:
        return False
    return True if cache_dir is None else cache_dir


def map_options(region: str | None, unknown_free: bool = False, simplify: float | None = None,
                min_hole_area: float | None = None) -> MapOptions:
    """Return the map options of --region, --unknown-free, --simplify and --min-hole-area."""
    point = None if region is None else parse_floats(region, "--region", 2)
    return MapOptions(None if point is None else (point[0], point[1]), unknown_free, simplify,
                      min_hole_area)


#: Most dropped pieces named one per line; the rest are counted on one more line.
SHOWN_PIECES = 10


def say_dropped(w: World, quiet: bool) -> None:
    """Warn on stderr about each piece of free space the robot cannot reach (unless quiet)."""
    pieces = w.dropped
    if quiet or not pieces:
        return
    for p in pieces[:SHOWN_PIECES]:
        warn(f"{w.source}: dropped a piece of free space the robot cannot reach: {p}")
    rest = pieces[SHOWN_PIECES:]
    if rest:
        warn(f"{w.source}: dropped {len(rest)} more such pieces, "
             f"{sum(p.area for p in rest):.3g} m^2 in all")


def open_world(map_file: str, epsilon: float, robot_radius: float | None,
               cache_dir: Path | None = None, no_cache: bool = True,
               options: MapOptions | None = None, quiet: bool = False) -> World:
    """Load a map for a command; dropped pieces and cache problems are warnings on stderr."""
    w = load(map_file, epsilon, robot_radius, cache=cache_choice(cache_dir, no_cache),
             warn=warn, options=options)
    say_dropped(w, quiet)
    return w


def open_plan(plan_file: str, map_file: str, cache_dir: Path | None, no_cache: bool,
              given: MapOptions, quiet: bool) -> PlanRun:
    """Load a plan and its map, rebuilt with the map options the plan records.

    Options given on the command line must agree with the plan's (a plan is only valid on
    the C-space it was made for).
    """
    run = load_plan(plan_file, map_file, cache_choice(cache_dir, no_cache), warn)
    made = run.world.options
    for name, value in vars(given).items():
        # Not given: None, or False for the flag (``is``: a --simplify of 0 is given).
        if value is not None and value is not False and value != getattr(made, name):
            flag = "--" + name.replace("_", "-")
            raise InputError(f"{flag} {value} differs from the plan's ({getattr(made, name)}): "
                             "a plan runs on the C-space it was made for; leave it out")
    say_dropped(run.world, quiet)
    return run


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


def parse_point(text: str, what: str) -> tuple[float, float]:
    """Parse ``X,Y``: two finite numbers (metres)."""
    x, y = parse_floats(text, what, 2)
    return x, y


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; return the exit code (the console script's entry point)."""
    args = sys.argv[1:] if argv is None else argv
    one_blas_thread()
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
    except (BrokenPipeError, PipeClosed):
        # The reader closed the pipe (``| head``): stop quietly, as a killed Unix tool would.
        with suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return ExitCode.BROKEN_PIPE
    return ExitCode.OK
