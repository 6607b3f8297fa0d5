"""``simulate --online``: the closed loop on simulated robots, from a plan or from a map alone."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Literal

import numpy as np
import typer
from numpy.typing import NDArray
from rich.table import Table

from blindloc.cli.app import ExitCode, open_plan, open_world
from blindloc.cli.output import emit, progress_bar, status_line
from blindloc.cli.profile import robot_profile
from blindloc.cli.timing import make_clock, rate_prior
from blindloc.errors import InputError
from blindloc.planning import Plan, Settings
from blindloc.planning.online import Policy, RobotErrors, simulate_online
from blindloc.planning.onward import Onward, onward_settings
from blindloc.robot.profile import RobotProfile, nominal
from blindloc.sim.simulate import Stopping, wilson
from blindloc.world import MapOptions, World
from blindloc.world.firsts import first_heading
from blindloc.world.terms import plan_bias_sigma


@dataclass(frozen=True)
class Closed:
    """What ``simulate --online`` was asked, beyond the robot's own numbers."""

    trials: int
    seed: int
    noise_scale: float
    #: Where the robots start, and how well they face the initial heading (None: the
    #: plan's, without one along the walls and exactly).
    start: Literal["boundary", "anywhere"] | tuple[float, float] | None
    initial_sigma: float | None
    initial_heading: float | None
    bias: tuple[float, float]
    speed_bias: tuple[float, float]
    kidnap: int | None
    delta: float | None
    max_stages: int
    score: Literal["reach", "peak", "entropy"]
    on_lost: Literal["stop", "restart"]
    restarts: int
    spin_prior: float | None
    speed_prior: float | None
    epsilon: float | None
    as_json: bool
    quiet: bool
    calibration: int = 6
    #: Drive on to this point once localized (None: stop there).
    goal: tuple[float, float] | None = None
    #: Processes that run the robots (0: one per core).
    jobs: int = 0
    #: A Dask scheduler's address that runs them instead (None: here).
    scheduler: str | None = None


def simulate_closed(source: str, map_file: str | None, robot: str | None,
                    given: dict[str, float | None], ask: Closed, options: MapOptions,
                    cache: tuple[object, bool]) -> None:
    """Run the closed loop on simulated robots and report; exit 3 below 1 - delta.

    ``source`` is a plan (with ``map_file``, its map) or, without ``map_file``, the map:
    then the loop needs no plan, and the robot, delta and initial heading come from the
    options. A plan gives its own delta, initial heading, start and robot unless told.
    """
    cache_dir, no_cache = cache
    open_stages: int | None = None
    if map_file is not None:
        if ask.epsilon is not None:
            raise InputError("--epsilon comes from the plan when a plan is given")
        run = open_plan(source, map_file, cache_dir, no_cache, options,  # type: ignore[arg-type]
                        ask.quiet)
        w: World = run.world
        made: RobotProfile = run.robot or nominal().override(
            sigma=run.sigma, bias_sigma=plan_bias_sigma(run.doc))
        delta = float(run.doc["planner"]["delta"]) if ask.delta is None else ask.delta
        open_stages = len(run.headings)
        e = RobotErrors(run.start if ask.start is None else ask.start,
                        float(run.doc.get("initial_heading", 0.0))
                        if ask.initial_heading is None else ask.initial_heading,
                        run.initial_sigma if ask.initial_sigma is None else ask.initial_sigma,
                        ask.bias, ask.speed_bias, ask.kidnap)
        profile = robot_profile(robot, made, **given)
        if profile.radius is not None and abs(profile.radius - w.map.robot_radius) > 1e-9:
            raise InputError(f"the robot's radius {profile.radius:g} m differs from the "
                             f"plan's ({w.map.robot_radius:g} m): a plan runs on the C-space "
                             "it was made for")
    else:
        profile = robot_profile(robot, None, **given)
        w = open_world(source, 0.05 if ask.epsilon is None else ask.epsilon, profile.radius,
                       cache_dir, no_cache, options, ask.quiet)  # type: ignore[arg-type]
        delta = 0.01 if ask.delta is None else ask.delta
        e = RobotErrors(ask.start or "boundary", ask.initial_heading or 0.0,
                        ask.initial_sigma or 0.0, ask.bias, ask.speed_bias, ask.kidnap)
    sigma = profile.sigma * ask.noise_scale
    if not 0 < sigma <= 10:
        raise InputError(f"the closed loop needs a heading error sigma in (0, 10] radians, "
                         f"got {sigma:g}")
    clock = make_clock(profile)
    prior = rate_prior(profile, ask.spin_prior, ask.speed_prior)
    policy = Policy(delta=delta, max_stages=ask.max_stages, score=ask.score,
                    on_lost=ask.on_lost, restarts=ask.restarts, calibration=ask.calibration)
    with progress_bar("visibility", ask.quiet) as update:
        w.visibility(progress=update)
    goal = None
    if ask.goal is not None:
        point = w.check_goal(ask.goal)
        aim = Settings(goal=point, sigma=sigma, delta=delta,
                       stopping=Stopping(profile.speed_sigma,
                                         profile.latency_sigma * profile.drive_speed))

        def onward_plan(o: Onward) -> Plan:
            return w.plan(onward_settings(o, aim), prior=o.prior, verify=0)

        goal = (point, onward_plan)
    first = None
    if not isinstance(e.start, tuple):
        # The same for every robot, and minutes on a building: from the world's cache.
        with status_line("closed loop: the first heading, from the prior", ask.quiet):
            first = first_heading(w, sigma, clock, policy, ask.seed, e.start, e.initial_sigma,
                                  e.initial_heading, prior)
    with progress_bar("closed loop", ask.quiet) as update:
        out = simulate_online(w.physics, w.cells, w.profiles, sigma, clock, policy, ask.trials,
                              ask.seed, progress=update, errors=e, rates=prior, goal=goal,
                              jobs=ask.jobs, scheduler=ask.scheduler, first=first)
    p50, p95 = (float(v) for v in np.percentile(out.stages, [50, 95]))
    lo, hi = out.ci95
    right = out.right_ci95
    report = {"trials": ask.trials, "seed": ask.seed, "sigma": sigma, "delta": delta,
              "speed_sigma": clock.speed_sigma, "lookahead": policy.score,
              "start": list(e.start) if isinstance(e.start, tuple) else e.start,
              "initial_heading_sigma": e.initial_sigma, "bias": list(e.bias),
              "speed_bias": list(e.speed_bias), "kidnap": e.kidnap,
              "on_lost": policy.on_lost, "calibration_stages": policy.calibration,
              "stages_median": p50, "stages_p95": p95,
              "open_loop_stages": open_stages, "localized": float(out.localized.mean()),
              "lost": float(out.lost.mean()), "restarts": int(out.restarts.sum()),
              "wrong": out.wrong, "right_where_believed": right,
              "kidnapped": int(out.kidnapped.sum()),
              "kidnap_noticed": None if e.kidnap is None else out.noticed,
              "spin_prior": prior.spin, "speed_prior": prior.speed,
              "spin_error": _error_summary(out.spin, out.localized),
              "speed_error": _error_summary(out.speed, out.localized),
              "success": out.rate, "ci95_interval": [lo, hi],
              "passed": out.rate >= 1 - delta}
    glo, ghi = wilson(int(out.reached.sum()), ask.trials)
    reached = float(out.reached.mean())
    onward_median = float(np.median(out.onward[out.localized])) if out.localized.any() \
        else None
    if goal is not None:
        report.update({"goal": list(goal[0]), "reached": reached,
                       "reached_ci95_interval": [glo, ghi],
                       "goal_stages_median": onward_median,
                       "passed": reached >= 1 - delta})
    if ask.as_json:
        emit(json.dumps(report))
    else:
        table = Table(title=f"{w.map.name}: closed loop, {ask.trials} simulated robots (speed "
                            f"error {clock.speed_sigma:g}, sigma {sigma:g} rad)")
        table.add_column("quantity")
        table.add_column("value", justify="right")
        table.add_row("stages to localized: median / 95th percentile", f"{p50:g} / {p95:g}")
        if open_stages is not None:
            table.add_row("the plan's open-loop stages", str(open_stages))
        table.add_row(f"localized (peak reached {policy.localized_at:g})",
                      f"{out.localized.mean():.4f}")
        table.add_row("of those, where they believed (95%)",
                      f"{right[0]:.4f} .. {right[1]:.4f}; {out.wrong} wrong")
        table.add_row("said lost (stopped)", f"{out.lost.mean():.4f}")
        if e.kidnap is not None:
            table.add_row("kidnapped robots not fooled (said lost, or ended where believed)",
                          f"{out.noticed:.4f} of {int(out.kidnapped.sum())}")
        if policy.on_lost == "restart":
            table.add_row("restarts", str(int(out.restarts.sum())))
        if prior.spin > 0:
            spin = _error_summary(out.spin, out.localized)
            table.add_row("spin-rate estimate's error: median / 90th percentile",
                          f"{spin['p50']:.4f} / {spin['p90']:.4f}")
        table.add_row("success (within epsilon of the peak cell)",
                      f"{out.rate:.4f}  (95%: {lo:.4f} .. {hi:.4f})")
        if goal is not None:
            table.add_row(f"then within epsilon of the goal ({goal[0][0]:g}, {goal[0][1]:g})",
                          f"{reached:.4f}  (95%: {glo:.4f} .. {ghi:.4f})")
            table.add_row("  the goal's stages after localizing: median", f"{onward_median}")
        emit(table)
    if not report["passed"]:
        raise typer.Exit(ExitCode.NOT_REACHED)


def _error_summary(rows: NDArray[np.float64], localized: NDArray[np.bool_]
                   ) -> dict[str, float]:
    """Return how far the localized robots' final bias estimates are from the truth.

    The median and 90th percentile of the error, and the share within 1%.
    """
    if not localized.any():
        return {"p50": float("nan"), "p90": float("nan"), "within_1pct": float("nan")}
    e = np.abs(rows[localized, 1] - rows[localized, 0])
    return {"p50": float(np.median(e)), "p90": float(np.quantile(e, 0.9)),
            "within_1pct": float((e <= 0.01).mean())}
