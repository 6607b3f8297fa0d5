"""The closed loop driving a robot, stage by stage: ``localize`` and ``execute --online``."""

from __future__ import annotations

import json
from typing import IO, Any

import typer

from blindloc.cli.app import ExitCode
from blindloc.cli.output import err
from blindloc.planning import Plan, Settings
from blindloc.planning.online import Localizer
from blindloc.planning.onward import Onward, commands, onward, onward_settings
from blindloc.robot.driver import Roomba
from blindloc.robot.profile import RobotProfile
from blindloc.sim.simulate import Stopping
from blindloc.world import World


def run_online(robot: Roomba, world: World, loc: Localizer, rate: float, speed_mm_s: int,
               limit: float, sink: IO[str] | None,
               assumed: dict[str, Any] | None = None, quiet: bool = False) -> None:
    """Localize the robot stage by stage from the durations it measures.

    Each stage: the heading the belief calls for, a spin to it from the last, a drive to
    the bump, the belief updated with the drive's duration. ``sink`` gets JSON lines: what
    the loop assumed (``"record": "assumed"``), each stage (stage, heading, turn, seconds
    spun and driven, bump bits, peak, its cell and point, the evidence, the spin-rate and
    speed estimates, whether it spun extra turns to learn the rate), and the final belief
    (``"record": "final"``). Exits 3 when the stages run out short of 1 - delta/10, 6 when
    the drives say it is lost (saying why on stderr, ``quiet`` or not); returns when
    localized.
    """
    world.visibility()

    def write(row: dict[str, Any]) -> None:
        if sink is not None:
            sink.write(json.dumps(row) + "\n")
            sink.flush()

    if assumed is not None:
        write({"record": "assumed", **assumed})
    drove_s = 0.0
    while not loc.done:
        u = loc.next_heading()
        turn, calibrating = loc.turn(u), loc.calibrating
        spun = robot.spin(turn, rate, speed_mm_s)
        drove = robot.drive_until_bump(speed_mm_s, limit)
        drove_s = drove.seconds
        evidence = loc.update(u, drove.seconds)
        cell, mass = loc.peak
        x, y = (float(v) for v in world.cells.mid[cell])
        (b, db), (s, ds) = loc.estimates()
        write({"stage": loc.stage, "heading": u, "turn": turn, "spin_s": round(spun, 4),
               "drive_s": round(drove.seconds, 4), "bumps": drove.bumps,
               "peak": round(mass, 6), "cell": cell, "point": [round(x, 6), round(y, 6)],
               "evidence": float(f"{evidence:.6g}"),
               "spin_bias": [round(b, 6), round(db, 6)], "speed_bias": [round(s, 6),
                                                                        round(ds, 6)],
               "restarts": loc.restarts, "calibrating": calibrating})
        if not quiet:
            err.print(f"stage {loc.stage}: heading {u:.3f} rad, drove {drove.seconds:.2f} s; "
                      f"peak {mass:.4f} at ({x:.3f}, {y:.3f}); spin rate x{1 + b:.4f} +- "
                      f"{db:.4f}, speed x{1 + s:.3f} +- {ds:.3f}", highlight=False)
    cell, mass = loc.peak
    x, y = (float(v) for v in world.cells.mid[cell])
    write({"record": "final", "stage": loc.stage, "localized": loc.localized,
           "lost": not loc.consistent, "peak": round(mass, 6), "cell": cell,
           "point": [round(x, 6), round(y, 6)]})
    if not loc.consistent:
        err.print(f"stage {loc.stage}: lost: no hypothesis explains a drive of {drove_s:g} s "
                  "(the robot was moved, something on the map was, or the map or the "
                  "robot's numbers are wrong); motors stopped", highlight=False)
        raise typer.Exit(ExitCode.INCONSISTENT)
    if not loc.localized:
        err.print(f"not localized after {loc.stage} stages: peak {mass:.4f} at ({x:.3f}, "
                  f"{y:.3f})", highlight=False)
        raise typer.Exit(ExitCode.NOT_REACHED)
    if not quiet:
        err.print(f"localized in {loc.stage} stages: within {world.epsilon:g} m of ({x:.3f}, "
                  f"{y:.3f}) with probability {mass:.4f}", highlight=False)


def goal_plan(world: World, loc: Localizer, goal: tuple[float, float], profile: RobotProfile,
              delta: float) -> tuple[Plan, Onward]:
    """Return the goal's plan for a localized loop (and what the loop knows), as made here."""
    o = onward(loc)
    settings = Settings(goal=goal, sigma=profile.sigma, delta=delta,
                        stopping=Stopping(profile.speed_sigma,
                                          profile.latency_sigma * profile.drive_speed))
    return world.plan(onward_settings(o, settings), prior=o.prior, verify=0), o


def drive_on(robot: Roomba, made: Plan, o: Onward, rate: float, speed_mm_s: int,
             clock_speed: float, latency: float, limit: float, sink: IO[str] | None,
             epsilon: float, quiet: bool = False) -> None:
    """Drive a localized robot on to its goal: the goal's plan, commanded as the loop learnt it.

    Each turn and stopped drive as :func:`~blindloc.planning.onward.commands` says, a
    stopped drive timed for its distance at the clock's speed plus the mean latency.
    ``sink`` gets a ``"record": "goal"`` line per stage and a ``"goal-final"`` one.
    """
    told = commands(made, o)
    for k, (turn, distance) in enumerate(told, start=1):
        spun = robot.spin(turn, rate, speed_mm_s)
        stop = None if distance is None else distance / clock_speed + latency
        drove = robot.drive_until_bump(speed_mm_s, limit, stop)
        if sink is not None:
            sink.write(json.dumps({"record": "goal", "stage": k, "turn": turn,
                                   "distance": distance, "spin_s": round(spun, 4),
                                   "drive_s": round(drove.seconds, 4), "bumps": drove.bumps,
                                   **({} if stop is None else {"stop_s": stop})}) + "\n")
            sink.flush()
    assert made.goal is not None
    if sink is not None:
        sink.write(json.dumps({"record": "goal-final", "goal": list(made.goal),
                               "stages": len(told), "predicted": made.probability}) + "\n")
        sink.flush()
    if not quiet:
        x, y = made.goal
        err.print(f"drove on to ({x:.3f}, {y:.3f}) in {len(told)} stages: within "
                  f"{epsilon:g} m of it with predicted probability {made.probability:.4f}",
                  highlight=False)


def learnt(profile: RobotProfile, loc: Localizer, rate: float) -> RobotProfile:
    """Return the profile with the spin rate and drive speed the loop estimated."""
    (b, db), (s, ds) = loc.estimates()
    return profile.override(spin_rate=round(rate * (1 + b), 6),
                            spin_rate_sigma=round(rate * db, 6), bias_sigma=round(db, 6),
                            speed_factor=round(profile.speed_factor * (1 + s), 6))
