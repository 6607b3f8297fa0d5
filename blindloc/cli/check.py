"""The Monte Carlo check of a plan: ``simulate``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import typer
from numpy.typing import NDArray
from rich.table import Table

from blindloc.belief.cell import within
from blindloc.cli.app import (
    CacheDirOpt,
    ExitCode,
    MinHoleOpt,
    NoCacheOpt,
    QuietOpt,
    RegionOpt,
    SimplifyOpt,
    UnknownFreeOpt,
    app,
    check_initial_sigma,
    check_model,
    check_sigma,
    map_options,
    open_plan,
    parse_point,
    parse_start,
)
from blindloc.cli.explain import show_gaps
from blindloc.cli.online import Closed, simulate_closed
from blindloc.cli.output import check_output, emit, err, progress_bar, write_bytes
from blindloc.cli.profile import (
    DriveSpeedOpt,
    LatencyOpt,
    LatencySigmaOpt,
    PlanRobotOpt,
    ResolutionOpt,
    SpeedSigmaOpt,
    robot_profile,
)
from blindloc.cli.timing import (
    CalibrationOpt,
    LookaheadOpt,
    LoopDeltaOpt,
    LoopJobsOpt,
    MaxStagesOpt,
    OnLostOpt,
    RestartsOpt,
    SchedulerOpt,
    SpeedPriorOpt,
    SpinPriorOpt,
    StartHeadingOpt,
    lookahead_score,
    on_lost_choice,
    parse_range,
)
from blindloc.errors import InputError
from blindloc.robot.profile import nominal
from blindloc.sim.explain import explain as explain_gaps
from blindloc.sim.pool import processes
from blindloc.sim.robustness import summarize
from blindloc.sim.robustness import sweep as robust_sweep
from blindloc.sim.simulate import MAX_TRIALS, Outcome, Stopping
from blindloc.sim.simulate import SLACK as SUCCESS_SLACK
from blindloc.world import PlanRun
from blindloc.world.terms import plan_bias_sigma

#: Robots ``simulate --explain`` may keep the paths of (16 bytes a robot a stage).
MAX_EXPLAIN = 200_000


@app.command(epilog="Example: blindloc simulate lab-plan.json --map maps/lab.yaml --json | "
                    "jq .success")
def simulate(
    plan_file: Annotated[str, typer.Argument(
        metavar="PLAN|MAP", show_default=False,
        help="Plan file (JSON, the plan format), or - for stdin; with --online and no --map, "
             "the map instead: the closed loop needs no plan.")],
    map_file: Annotated[str | None, typer.Option(
        "--map", "-m", metavar="MAP", show_default=False,
        help="The map the plan was made for (its SHA-256 must match the plan's).")] = None,
    trials: Annotated[int | None, typer.Option(
        metavar="N", show_default="10000; 100 with --online",
        help="Simulated robots.")] = None,
    seed: Annotated[int, typer.Option(
        metavar="S", help="Random seed: the same seed gives the same numbers.")] = 1,
    robot: PlanRobotOpt = None,
    sigma: Annotated[float | None, typer.Option(
        "--sigma", metavar="RAD", show_default="the profile's, else the plan's",
        help="Per-stage heading error std. dev., radians.")] = None,
    noise_scale: Annotated[float, typer.Option(
        metavar="X", help="Multiply the heading error's std. dev. by X (robustness).")] = 1.0,
    bias_text: Annotated[str, typer.Option(
        "--bias", metavar="B|LO,HI",
        help="Spin-rate bias, a fraction: every turn is (1 + B) times the commanded one "
             "(0.02: 2% too far), as an uncalibrated robot turns. The prediction does not "
             "model it. With --online also a range LO,HI: each robot's B drawn uniformly "
             "in it.")] = "0",
    speed_bias_text: Annotated[str, typer.Option(
        "--speed-bias", metavar="S|LO,HI",
        help="With --online: every drive's true speed is (1 + S) times the robot's drive "
             "speed (its clock expects the latter); a range LO,HI draws each robot's S "
             "uniformly in it.")] = "0",
    bias_sigma: Annotated[float | None, typer.Option(
        "--bias-sigma", metavar="F", show_default="the profile's, else the plan's",
        help="Std. dev. of a spin-rate bias drawn for each robot, a fraction, added to "
             "--bias (a plan made with --bias-sigma is simulated with its own).")] = None,
    sweep: Annotated[bool, typer.Option(
        "--sweep", help="Simulate the plan at noise scales 0.5, 1, 1.5, 2, 3 times each "
                        "bias -3%, -1%, 0, +1%, +3% (--trials robots each, the same seed) "
                        "and print the grid of success; with --json, as one object.")
    ] = False,
    start: Annotated[str | None, typer.Option(
        metavar="boundary|anywhere|X,Y", show_default="the plan's",
        help="Where the robots start: uniformly along the boundary of the configuration "
             "space, uniformly by area anywhere in it, or all at the point X,Y (metres).")
    ] = None,
    initial_sigma: Annotated[float | None, typer.Option(
        "--initial-heading-sigma", metavar="RAD", show_default="the plan's",
        help="Std. dev. of each robot's initial heading error, radians, 0..0.5.")] = None,
    independent: Annotated[bool, typer.Option(
        "--independent-errors",
        help="Draw each stage's error afresh from N(0, k sigma^2), as the seed's model "
             "assumes, instead of accumulating one error.")] = False,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print one JSON object on stdout instead of a table.")] = False,
    explain: Annotated[bool, typer.Option(
        "--explain", help="Print, per stage, how far the model's belief and the simulated "
                          "robots part (total variation, 0..1) and the cells where they part "
                          "most (model mass, robots' share, share at the cell's ends), instead "
                          "of the success table; with --json, as one object.")] = False,
    plot: Annotated[str | None, typer.Option(
        metavar="FILE", help="Also draw predicted vs observed final distances (PNG or SVG).")
    ] = None,
    model: Annotated[str | None, typer.Option(
        "--model", metavar="joint|paper", show_default="the plan's",
        help="Recompute the prediction with this belief model at the simulated sigma "
             "(also done when --sigma or --noise-scale is given).")] = None,
    online: Annotated[bool, typer.Option(
        "--online",
        help="Instead of the plan's headings, choose each stage's heading from the belief "
             "that the measured drive durations have sharpened (one-step lookahead over 32 "
             "headings), until its peak reaches 1 - delta/10 (the plan's delta): the closed "
             "loop blindloc execute --online runs. Reports the stages it took beside the "
             "plan's.")] = False,
    lookahead: LookaheadOpt = "reach",
    delta: LoopDeltaOpt = None,
    initial_heading: StartHeadingOpt = None,
    max_stages: MaxStagesOpt = 40,
    jobs: LoopJobsOpt = 0,
    scheduler: SchedulerOpt = None,
    on_lost: OnLostOpt = "stop",
    restarts: RestartsOpt = 3,
    calibration_stages: CalibrationOpt = 6,
    spin_prior: SpinPriorOpt = None,
    speed_prior: SpeedPriorOpt = None,
    goal: Annotated[str | None, typer.Option(
        metavar="X,Y", help="With --online: once localized, each robot drives on to X,Y "
        "(metres; any point of the free space) by the goal's plan made from its belief and "
        "what its drives taught it (its heading error, spin rate and speed), as plan --goal "
        "makes one (docs/planners.md, Goals anywhere). Reports the share within epsilon of "
        "X,Y; exit 3 when that is below 1 - delta.")] = None,
    kidnap: Annotated[int | None, typer.Option(
        metavar="K", help="With --online: after stage K carry each robot to a point on the "
                          "walls at least 2 m away (a kidnapping, to see it noticed).")
    ] = None,
    epsilon: Annotated[float | None, typer.Option(
        "--epsilon", "-e", metavar="M", show_default="0.05",
        help="With --online and a map: the cell half-length, metres.")] = None,
    robot_radius: Annotated[float | None, typer.Option(
        "--robot-radius", "-r", metavar="M", show_default="the profile's, else the map's",
        help="With --online and a map: the robot's radius, metres, overriding the "
             "profile's and the map's (a plan runs on its own).")] = None,
    drive_speed: DriveSpeedOpt = None,
    speed_sigma: SpeedSigmaOpt = None,
    latency: LatencyOpt = None,
    latency_sigma: LatencySigmaOpt = None,
    clock_resolution: ResolutionOpt = None,
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,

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
    score = lookahead_score(lookahead, online)
    trials = trials if trials is not None else (100 if online else 10_000)
    if not 1 <= trials <= MAX_TRIALS:
        raise InputError(f"--trials must lie in 1..{MAX_TRIALS:,}, got {trials}")
    bias_range = parse_range(bias_text, "--bias")
    processes(jobs)  # refuses a negative --jobs
    if online:
        if sweep or plot is not None or independent or model is not None or explain:
            raise InputError("--online chooses its own headings: drop --sweep, --plot, "
                             "--independent-errors, --model and --explain")
        if initial_sigma is not None:
            check_initial_sigma(initial_sigma)
        closed = Closed(trials, seed, noise_scale, parse_start(start), initial_sigma,
                        initial_heading, bias_range, parse_range(speed_bias_text,
                                                                 "--speed-bias"),
                        kidnap, delta, max_stages, score, on_lost_choice(on_lost, restarts),
                        restarts, spin_prior, speed_prior, epsilon, as_json, quiet,
                        calibration_stages, None if goal is None else
                        parse_point(goal, "--goal"), jobs, scheduler)
        simulate_closed(plan_file, map_file, robot, {
            "sigma": sigma, "bias_sigma": bias_sigma, "drive_speed": drive_speed,
            "speed_sigma": speed_sigma, "latency": latency, "latency_sigma": latency_sigma,
            "clock_resolution": clock_resolution, "radius": robot_radius},
            closed, map_options(region, unknown_free, simplify, min_hole_area),
            (cache_dir, no_cache))
        return
    unused = [name for name, v in (("--speed-bias", speed_bias_text != "0"),
                                   ("--goal", goal is not None),
                                   ("--delta", delta is not None),
                                   ("--initial-heading", initial_heading is not None),
                                   ("--kidnap", kidnap is not None),
                                   ("--epsilon", epsilon is not None),
                                   ("--robot-radius", robot_radius is not None),
                                   ("--scheduler", scheduler is not None)) if v]
    if unused or bias_range[0] != bias_range[1]:
        raise InputError(f"{', '.join(unused) or '--bias LO,HI'} only with --online")
    if map_file is None:
        raise InputError("--map is needed: the map the plan was made for")
    bias = bias_range[0]
    if bias_sigma is not None and not (math.isfinite(bias_sigma) and 0 <= bias_sigma <= 0.5):
        raise InputError(f"--bias-sigma must be a fraction in 0..0.5, got {bias_sigma:g}")
    if sweep and (bias != 0 or noise_scale != 1 or plot is not None or model is not None
                  or explain):
        raise InputError("--sweep sets the noise scale and the bias itself: drop --bias, "
                         "--noise-scale, --plot, --model and --explain")
    if explain:
        if plot is not None:
            raise InputError("--explain prints its own table: drop --plot")
        if start is not None and "," in start:
            raise InputError("--explain sets the model's belief beside the robots: the model "
                             "starts as the plan does, so drop --start X,Y")
        if trials > MAX_EXPLAIN:
            raise InputError(f"--explain keeps every robot's path: --trials must be at most "
                             f"{MAX_EXPLAIN:,}, got {trials:,}")
    if plot is not None:
        if Path(plot).suffix.lower() not in (".png", ".svg"):
            raise InputError(f"--plot {plot}: the file name must end in .png or .svg")
        check_output(Path(plot))
        if not Path(plot).resolve().parent.is_dir():
            raise InputError(f"--plot {plot}: no such directory")
    chosen = None if model is None else check_model(model)
    run = open_plan(plan_file, map_file, cache_dir, no_cache,
                    map_options(region, unknown_free, simplify, min_hole_area), quiet)
    # The robot simulated: the options given, else --robot's, else the plan's own.
    made = run.robot or nominal().override(sigma=run.sigma, bias_sigma=plan_bias_sigma(run.doc))
    profile = robot_profile(robot, made, sigma=sigma, bias_sigma=bias_sigma,
                            drive_speed=drive_speed, speed_sigma=speed_sigma, latency=latency,
                            latency_sigma=latency_sigma, clock_resolution=clock_resolution)
    base = profile.sigma
    check_sigma(base)
    if profile.radius is not None and abs(profile.radius - run.world.map.robot_radius) > 1e-9:
        raise InputError(f"the robot's radius {profile.radius:g} m differs from the plan's "
                         f"({run.world.map.robot_radius:g} m): a plan runs on the C-space it "
                         "was made for")
    noise = base * noise_scale
    if not noise <= 10:
        raise InputError(f"sigma x --noise-scale must be at most 10 radians, got {noise:g}")
    where = parse_start(start)
    if initial_sigma is not None:
        check_initial_sigma(initial_sigma)
    target = run.target
    if sweep:
        _sweep(run, trials, seed, base, where, independent, initial_sigma, as_json, quiet,
               jobs)
        return
    # A drive the clock stops goes as far as the robot simulated does: its speed error and
    # latency, when given, else the plan's.
    stopping = None if robot is None and speed_sigma is None and latency_sigma is None and \
        drive_speed is None else Stopping(profile.speed_sigma,
                                          profile.latency_sigma * profile.drive_speed)
    with progress_bar("simulating", quiet) as update:
        out = run.world.simulate(run.doc, trials, seed, sigma=noise, start=where,
                                 independent=independent, progress=update,
                                 initial_sigma=initial_sigma, bias=bias,
                                 bias_sigma=profile.bias_sigma, stopping=stopping,
                                 keep=trials if explain else 0, jobs=jobs)
    # The plan's own claim, unless asked to predict for other conditions.
    recompute = chosen is not None or sigma is not None or base != run.sigma or \
        noise_scale != 1.0 or \
        (isinstance(where, str) and where != run.start) or \
        (initial_sigma is not None and initial_sigma != run.initial_sigma)
    if recompute and run.on_walls < len(run.headings):
        # The endgame's quadrature belongs to the planner: its number stands as made.
        recompute = False
        if not quiet:
            err.print("the plan's last drives are stopped by the clock: its prediction is "
                      "the plan's own, made for its own conditions")
    predictor = chosen or run.model
    predicted = float(run.doc["result"]["probability"])
    belief = None
    if recompute or plot is not None:
        belief = run.predicted(noise if recompute else run.sigma, predictor,
                               start=where if isinstance(where, str) else None,
                               initial_sigma=initial_sigma)[-1]
        if recompute:
            predicted = within(belief, run.world.cells, target, run.epsilon)
    delta = float(run.doc["planner"]["delta"])
    passed = out.success >= 1 - delta
    q = np.quantile(out.distance, [0.5, 0.9, 0.99])
    report = {
        "trials": out.trials, "seed": seed, "stages": len(run.headings),
        "success": out.success, "ci95": out.half_width,
        "ci95_interval": [round(v, 12) for v in out.ci95],
        "predicted": predicted, "difference": out.success - predicted,
        "stuck": [round(float(v), 6) for v in out.stuck],
        "sigma": noise, "noise_scale": noise_scale, "bias": bias,
        "bias_sigma": profile.bias_sigma,
        "independent_errors": independent,
        "start": list(where) if isinstance(where, tuple) else (where or run.start),
        "initial_heading_sigma": run.initial_sigma if initial_sigma is None else initial_sigma,
        "radius": run.epsilon,
        "delta": delta, "passed": passed,
        "prediction": {"model": predictor, "recomputed": recompute},
        "distance": {"p50": float(q[0]), "p90": float(q[1]), "p99": float(q[2]),
                     "max": float(out.distance.max()), "mean": float(out.distance.mean())},
    }
    if explain:
        # The model's belief ends where a drive the clock stops takes the robot off the walls.
        k = run.on_walls + 1
        if (bias != 0 or profile.bias_sigma > 0 or independent) and not quiet:
            err.print("the model's belief has no spin-rate bias and accumulated errors: what "
                      "--bias, --bias-sigma or --independent-errors change parts the robots "
                      "from it")
        if k < len(run.headings) + 1 and not quiet:
            err.print(f"the plan's last {len(run.headings) - run.on_walls} drives are stopped "
                      f"by the clock: the model's belief ends before them, so --explain "
                      f"compares stages 0..{run.on_walls}")
        beliefs = run.predicted(noise, predictor, start=where if isinstance(where, str) else None,
                                initial_sigma=initial_sigma)[:k]
        show_gaps(report, explain_gaps(run.world.cells, beliefs, out.paths[:, :k]),
                  run.world.map.name, as_json)
        if not passed:
            raise typer.Exit(ExitCode.NOT_REACHED)
        return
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
        emit(_report_table(report, run.world.map.name, out.ci95, out.stuck, recompute))
    if plot is not None and not quiet:
        err.print(f"wrote {plot}")
    if not passed:
        raise typer.Exit(ExitCode.NOT_REACHED)



def _sweep(run: PlanRun, trials: int, seed: int, sigma: float,
           where: tuple[float, float] | Literal["anywhere", "boundary"] | None,
           independent: bool, initial_sigma: float | None, as_json: bool, quiet: bool,
           jobs: int) -> None:
    # A table or one JSON object; exit 3 when short of 1 - delta at the plan's conditions.
    delta = float(run.doc["planner"]["delta"])

    def trial(scale: float, b: float) -> Outcome:
        # Robots of exactly this bias: the grid asks what a given calibration residual does.
        return run.world.simulate(run.doc, trials, seed, sigma=sigma * scale, start=where,
                                  independent=independent, initial_sigma=initial_sigma, bias=b,
                                  bias_sigma=0.0)

    with progress_bar("sweeping", quiet) as update:
        grid = robust_sweep(trial, trials, seed, progress=update, jobs=jobs)
    own = grid.success[grid.noise_scales.index(1.0)][grid.biases.index(0.0)]
    summary = summarize(grid, delta)
    if as_json:
        emit(json.dumps({
            "trials": trials, "seed": seed, "stages": len(run.headings), "sigma": sigma,
            "delta": delta, "threshold": summary.threshold,
            "noise_scales": list(grid.noise_scales), "biases": list(grid.biases),
            "success": [list(r) for r in grid.success],
            "ci95": [list(r) for r in grid.half_width],
            "noise_scale": summary.noise_scale, "bias": summary.bias,
            "passed": own >= 1 - delta}))
    else:
        table = Table(title=f"{run.world.map.name}: simulated success, {trials} runs of "
                            f"{len(run.headings)} stages per point (sigma {sigma:g} rad x "
                            "noise scale; every turn 1 + bias times the commanded one)")
        table.add_column("noise scale", justify="right")
        for b in grid.biases:
            table.add_column(f"bias {100 * b:+g}%", justify="right")
        for scale, row in zip(grid.noise_scales, grid.success, strict=True):
            table.add_row(f"{scale:g}", *[
                f"[bold]{p:.4f}[/bold]" if p >= summary.threshold else f"[dim]{p:.4f}[/dim]"
                for p in row])
        emit(table)
        if not quiet:
            noise = "-" if summary.noise_scale is None else f"x{summary.noise_scale:g}"
            most = "-" if summary.bias is None else f"+-{100 * summary.bias:g}%"
            err.print(f"success stays >= 1 - 2 delta = {summary.threshold:g} up to noise "
                      f"{noise} (no bias) and bias {most} (the plan's noise); 95% intervals "
                      f"+-{max(max(r) for r in grid.half_width):.4f} at most", highlight=False)
    if own < 1 - delta:
        raise typer.Exit(ExitCode.NOT_REACHED)


def _report_table(report: dict[str, Any], name: str, ci95: tuple[float, float],
                  stuck: NDArray[np.float64], recompute: bool) -> Table:
    r = report
    table = Table(title=f"{name}: {r['trials']} simulated runs of {r['stages']} stages "
                        f"(sigma {r['sigma']:g} rad, "
                        f"{'independent' if r['independent_errors'] else 'accumulated'} errors)")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    lo, hi = ci95
    table.add_row("success (within epsilon of the target)",
                  f"{r['success']:.4f}  (95%: {lo:.4f} .. {hi:.4f})")
    table.add_row("predicted by the plan" if not recompute else
                  f"predicted ({r['prediction']['model']} model, sigma {r['sigma']:g})",
                  f"{r['predicted']:.4f}")
    table.add_row("difference", f"{r['difference']:+.4f}")
    d = r["distance"]
    table.add_row("final distance p50 / p90 / p99 / max (m)",
                  " / ".join(f"{v:.3f}" for v in (d["p50"], d["p90"], d["p99"], d["max"])))
    if len(stuck):
        worst = int(np.argmax(stuck))
        table.add_row("drives that failed to leave the wall",
                      f"mean {stuck.mean():.3f}, most {stuck[worst]:.3f} (stage {worst + 1})")
        table.add_row("  per stage", " ".join(f"{v:.2f}" for v in stuck))
    table.add_row("result", "PASS" if r["passed"] else
                  f"FAIL (below 1 - delta = {1 - r['delta']:g})")
    return table
