"""Localization commands: ``track`` (passive), ``plan`` (active) and ``simulate`` (the check)."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Annotated, Any, Literal

import typer
from rich.table import Table
from shapely.geometry import box

from blindloc.belief.cell import (
    entropy,
    nearest_cell,
    peak,
    point_prior,
    region_prior,
    uniform_prior,
)
from blindloc.belief.track import track_timed
from blindloc.cli.app import (
    CacheDirOpt,
    EntropyOpt,
    EpsilonOpt,
    ExitCode,
    InitialSigmaOpt,
    MapArg,
    MinHoleOpt,
    ModelOpt,
    NoCacheOpt,
    QuietOpt,
    RadiusOpt,
    RegionOpt,
    SimplifyOpt,
    UnknownFreeOpt,
    app,
    check_entropy,
    check_initial_sigma,
    check_model,
    check_search,
    check_sigma,
    map_options,
    open_world,
    parse_floats,
    parse_start,
)
from blindloc.cli.output import (
    check_output,
    emit,
    err,
    progress_bar,
    put_text,
    status_line,
)
from blindloc.cli.profile import (
    DriveSpeedOpt,
    LatencyOpt,
    LatencySigmaOpt,
    ResolutionOpt,
    RobotOpt,
    SigmaOpt,
    SpeedSigmaOpt,
    robot_profile,
)
from blindloc.cli.timing import make_clock, read_durations
from blindloc.errors import InputError
from blindloc.planning import Settings
from blindloc.sim.simulate import MAX_TRIALS, Stopping


@app.command(epilog="Example: blindloc track maps/lab.yaml --headings 1.57,0,-1.57 --json")
def track(
    map_file: MapArg,
    headings: Annotated[str, typer.Option(
        "--headings", "-u", show_default=False, metavar="U1,U2,...",
        help="Commanded absolute headings, radians, comma-separated, one per stage; "
             "- reads them from stdin (commas or one per line).")],
    robot: RobotOpt = None,
    sigma: SigmaOpt = None,
    epsilon: EpsilonOpt = 0.05,
    robot_radius: RadiusOpt = None,
    start: Annotated[str | None, typer.Option(
        metavar="boundary|anywhere|X,Y", show_default="boundary",
        help="Where the robot starts. boundary: uniformly along the walls (the paper's "
             "eq. 2). anywhere: uniformly by area anywhere in the free space; the first "
             "drive takes it to a wall. X,Y: a known point against a wall, metres (all mass "
             "on the nearest cell).")] = None,
    start_region: Annotated[str | None, typer.Option(
        metavar="X0,Y0,X1,Y1",
        help="Start region box X0,Y0,X1,Y1 in metres: uniform along the walls inside it, "
             "or with --start anywhere uniformly by area inside it.")] = None,
    initial_sigma: InitialSigmaOpt = 0.0,
    durations: Annotated[str | None, typer.Option(
        metavar="T1,T2,...|-",
        help="The measured duration of each stage's drive, seconds, comma-separated, one per "
             "heading; - reads JSON lines from stdin (numbers, or the objects execute --log "
             "writes, by their drive_s). The belief then weighs where each drive could have "
             "ended by how long it took (from --start anywhere, from the second drive on).")
    ] = None,
    drive_speed: DriveSpeedOpt = None,
    speed_sigma: SpeedSigmaOpt = None,
    latency: LatencyOpt = None,
    latency_sigma: LatencySigmaOpt = None,
    clock_resolution: ResolutionOpt = None,
    entropy_kind: EntropyOpt = "true",
    model: ModelOpt = "joint",
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,
    as_json: Annotated[bool, typer.Option(
        "--json", help="One JSON object per stage on stdout (JSON lines).")] = False,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Passive localization: follow the belief over cells through given headings.

    For an external decision maker: after each stage, print the entropy, the most probable
    cell, its mass (peak) and its midpoint. From --start anywhere the belief after stage 1
    is the exact push-forward of the uniform area density along the first heading. With
    --durations, exit 6 at the first drive that could not have happened on this map.
    """
    if "-" in (map_file, headings, durations) and \
            [map_file, headings, durations].count("-") > 1:
        raise InputError("only one of the map, --headings and --durations can come from stdin")
    if headings == "-":
        headings = sys.stdin.read().replace("\n", ",")
    us = parse_floats(headings, "--headings")
    profile = robot_profile(robot, radius=robot_radius, sigma=sigma, drive_speed=drive_speed,
                            speed_sigma=speed_sigma, latency=latency,
                            latency_sigma=latency_sigma, clock_resolution=clock_resolution)
    sigma = profile.sigma
    clock = make_clock(profile)
    seconds = None if durations is None else read_durations(durations)
    if seconds is not None and len(seconds) != len(us):
        raise InputError(f"--durations: {len(seconds)} durations for {len(us)} headings; "
                         "give one per stage")
    check_sigma(sigma)
    kind = check_entropy(entropy_kind)
    w = open_world(map_file, epsilon, profile.radius, cache_dir, no_cache,
                   map_options(region, unknown_free, simplify, min_hole_area), quiet)
    where = parse_start(start)
    check_initial_sigma(initial_sigma)
    if isinstance(where, tuple) and start_region is not None:
        raise InputError("give --start X,Y or --start-region, not both")
    box_region = None
    if start_region is not None:
        x0, y0, x1, y1 = parse_floats(start_region, "--start-region", 4)
        box_region = box(min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
    prior = uniform_prior(w.cells)
    if isinstance(where, tuple):
        x, y = where
        _, near = nearest_cell(w.cells, (x, y))
        if near > 2 * epsilon + w.map.robot_radius:
            raise InputError(f"--start {x:g},{y:g} is {near:.3g} m from the boundary of the "
                             "configuration space; a robot starts against a wall")
        prior = point_prior(w.cells, (x, y))
    elif box_region is not None and where != "anywhere":
        prior = region_prior(w.cells, box_region)
    with progress_bar("visibility", quiet) as update:
        w.visibility(progress=update)
    begin: Literal["boundary", "anywhere"] = "anywhere" if where == "anywhere" else "boundary"
    timed = None
    if seconds is None:
        beliefs = w.track(us, sigma, check_model(model), prior, start=begin,
                          initial_sigma=initial_sigma, region=box_region)
    else:
        if box_region is not None and where == "anywhere":
            raise InputError("--durations does not take --start-region with --start anywhere")
        timed = track_timed(prior, w.profiles, w.cells, us, seconds, clock, sigma,
                            check_model(model), start=begin, initial_sigma=initial_sigma)
        beliefs = timed.beliefs
    rows: list[dict[str, Any]] = []
    for k, (u, belief) in enumerate(zip(us, beliefs[1:], strict=False), start=1):
        cell, mass = peak(belief)
        row = {"stage": k, "heading": u,
               "entropy": round(entropy(belief, w.cells, kind), 9),
               "peak": round(mass, 12), "cell": cell,
               "point": [round(float(v), 9) for v in w.cells.mid[cell]]}
        if timed is not None and seconds is not None:
            row["duration"] = seconds[k - 1]
            row["evidence"] = None if timed.evidence[k - 1] != timed.evidence[k - 1] else \
                float(f"{timed.evidence[k - 1]:.6g}")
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
    if timed is not None and timed.inconsistent is not None and seconds is not None:
        k = timed.inconsistent
        err.print(f"stage {k}: a drive of {seconds[k - 1]:g} s at heading {us[k - 1]:g} could "
                  f"not have happened (its density under the belief is "
                  f"{timed.evidence[k - 1]:.3g} per second): the robot was moved, or the map "
                  "or the clock options are wrong; the belief stops at stage "
                  f"{k - 1}", highlight=False)
        raise typer.Exit(ExitCode.INCONSISTENT)


@app.command(epilog="Example: blindloc plan maps/lab.yaml -o lab-plan.json; echo $?  "
                    "(0 localized, 3 stopped short)")
def plan(
    map_file: MapArg,
    output: Annotated[str, typer.Option(
        "--output", "-o", metavar="FILE",
        help="Where to write the plan (JSON, the plan format); - for stdout.")] = "-",
    epsilon: EpsilonOpt = 0.05,
    robot: RobotOpt = None,
    robot_radius: RadiusOpt = None,
    sigma: SigmaOpt = None,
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
    initial_sigma: InitialSigmaOpt = 0.0,
    bias_sigma: Annotated[float | None, typer.Option(
        metavar="F", show_default="the profile's; nominal 0",
        help="Plan for a robot whose spin rate is off by a calibration residual "
             "B ~ N(0, F^2), a fraction (0.02: each turn 1 + B times the commanded one, B "
             "typically within 2%), 0..0.1; the plan prefers drives that survive it. The "
             "joint model only; its verification simulates robots whose bias is -F, 0 and +F "
             "and keeps the worst.")] = None,
    start: Annotated[str, typer.Option(
        metavar="boundary|anywhere",
        help="Where the robot is put down. boundary: against any wall (the paper's eq. 2). "
             "anywhere: anywhere in the free space, uniformly by area; the plan's first "
             "stage is a drive from where it stands to a wall.")] = "boundary",
    goal: Annotated[str | None, typer.Option(
        metavar="X,Y",
        help="Where the plan must end, metres (a charging dock, a workbench): any point of "
             "the free space. The plan localizes the robot beside a corner near it, pushes it "
             "into the corner, and drives there, the last drives stopped by the clock (the "
             "profile's speed error and latency spread them). Success: within epsilon of "
             "X,Y. A point closer to a wall than the robot's radius moves to the nearest "
             "point its centre reaches (a warning says where). Default: whichever cell the "
             "search gathers the robot in.")
    ] = None,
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
        "--jobs", "-j", metavar="J", show_default="0",
        help="Worker processes (threads in the rooms search) for the candidates; the plan "
             "does not depend on it. 0: the machine's cores on a map of 2,000 cells or "
             "more, else 1.")] = 0,
    verify: Annotated[int, typer.Option(
        metavar="N", help="Simulate each plan the model says localizes with N robots (the "
                          "physics, as blindloc simulate does); it counts as localized only "
                          "if their success reaches 1 - delta too, else the search goes on. "
                          "Recorded in the plan as \"verified\"; a plan that localizes is "
                          "then simulated 8 more times under more heading noise and spin-rate "
                          "biases (\"robustness\"). 0: do not simulate.")
    ] = 20_000,
    verify_seed: Annotated[int, typer.Option(
        metavar="S", help="Random seed of that simulation.")] = 1,
    time_limit: Annotated[float, typer.Option(
        metavar="S", help="Seconds the whole command may take (map, visibility, search, "
                          "verification): the searches stop in time and the best plan found "
                          "by then is written, verified, with \"out_of_time\" in its result "
                          "and exit 3 if it does not localize. Such a plan depends on the "
                          "machine's speed. 0: no limit.")] = 120.0,
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,

    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Active localization: plan the headings that gather the belief into one cell.

    Algorithms 2-4 of the paper. The plan goes to -o (stdout by default) as JSON; a summary
    and progress go to stderr. Exit 0 when the plan localizes (peak, or with --goal the
    chance of ending within epsilon of it, >= 1 - delta, predicted and, unless --verify 0,
    simulated), 3 when the planner stopped short (the plan is still written, with
    "localized": false).
    """
    profile = robot_profile(robot, radius=robot_radius, sigma=sigma, bias_sigma=bias_sigma)
    sigma, bias_sigma = profile.sigma, profile.bias_sigma
    check_sigma(sigma)
    kind = check_entropy(entropy_kind)
    where = parse_start(start, points=False)
    check_initial_sigma(initial_sigma)
    aim = None if goal is None else tuple(parse_floats(goal, "--goal", 2))
    extra = tuple(parse_floats(alphas, "--alphas")) if alphas else ()
    if jobs < 0:
        raise InputError(f"--jobs must be >= 0 (0: the machine's cores), got {jobs}")
    if not 0 <= verify <= MAX_TRIALS:
        raise InputError(f"--verify must lie in 0..{MAX_TRIALS:,} simulated robots, got {verify}")
    if verify_seed < 0:
        raise InputError(f"--verify-seed must be >= 0, got {verify_seed}")
    if not (math.isfinite(time_limit) and time_limit >= 0):
        raise InputError(f"--time-limit must be >= 0 seconds (0: no limit), got {time_limit}")
    settings = Settings(sigma=sigma, alpha=alpha, candidates=candidates, delta=delta,
                        max_steps=max_steps, initial_heading=initial_heading, entropy=kind,
                        alphas=extra, widen=widen, directions=directions, rate=rate,
                        settle=settle, search=check_search(search),
                        beam_width=beam_width, model=check_model(model),
                        initial_sigma=initial_sigma, bias_sigma=bias_sigma,
                        start="anywhere" if where == "anywhere" else "boundary",
                        goal=None if aim is None else (aim[0], aim[1]),
                        stopping=Stopping(profile.speed_sigma,
                                          profile.latency_sigma * profile.drive_speed))
    if output != "-":
        check_output(Path(output))
    t0 = time.perf_counter()
    w = open_world(map_file, epsilon, profile.radius, cache_dir, no_cache,
                   map_options(region, unknown_free, simplify, min_hole_area), quiet)
    with progress_bar("visibility", quiet) as update:
        w.visibility(progress=update)
    with status_line("planning", quiet) as show:
        now = ["planning"]

        def update_phase(text: str) -> None:
            head = text.split(": sweep")[0]
            if not quiet and not err.is_terminal and head != now[0]:
                # No live line in a log: each phase once, so a long plan shows where it is.
                err.print(f"planning, {head}", highlight=False)
            now[0] = head
            show(f"planning, {text}")

        def update_plan(stages: int, h: float, mass: float) -> None:
            show(f"planning, {now[0]}: stage {stages}, entropy {h:.3f}, peak {mass:.4f}")

        left = None if time_limit == 0 else \
            max(time_limit - (time.perf_counter() - t0), 1e-3)
        result = w.plan(settings, jobs=jobs, progress=update_plan, phase=update_phase,
                        verify=verify, verify_seed=verify_seed, time_limit=left)
    # Only a plan made for a given robot records one: default plans stay as they were.
    put_text(output, w.plan_json(result, None if robot is None else
                                 profile.override(radius=w.map.robot_radius)))
    if not quiet:
        x, y = result.point
        what, place = ("peak", "on the cell at") if result.goal is None else \
            ("goal", "within epsilon of")
        v = result.verified
        checked = "" if v is None else \
            f" (simulated {v.success:.4f}, 95%: {v.ci95[0]:.4f} .. {v.ci95[1]:.4f})"
        stopped = sum(st.distance is not None for st in result.steps)
        err.print(f"{w.map.name}: {len(result.steps)} stages"
                  + (f" ({stopped} stopped by the clock)" if stopped else "")
                  + f", {what} {result.probability:.4f}{checked} {place} ({x:.3f}, {y:.3f}), "
                  f"{'localized' if result.localized else 'NOT localized'}, "
                  f"{time.perf_counter() - t0:.1f} s"
                  + ("" if output == "-" else f"; wrote {output}"))
        if result.out_of_time:
            err.print(f"the time limit ({time_limit:g} s) stopped the search: this is the best "
                      "plan it found (--time-limit 0: no limit)", highlight=False)
        r = result.robustness
        if r is not None:
            noise = "not even half the noise" if r.noise_scale is None else \
                f"noise up to x{r.noise_scale:g}"
            bias = "no spin-rate bias" if r.bias is None else \
                "no spin-rate bias of 1%" if r.bias == 0 else \
                f"a spin-rate bias up to +-{100 * r.bias:g}%"
            err.print(f"robustness: success stays >= {r.threshold:g} with {noise} and {bias} "
                      "(blindloc simulate --sweep for the grid)", highlight=False)
    if not result.localized:
        raise typer.Exit(ExitCode.NOT_REACHED)
