"""``execute --online``: the closed loop on a real (or emulated) robot."""

from __future__ import annotations

import json
from typing import IO, Literal

import numpy as np
import typer

from blindloc.belief.clock import DriveClock
from blindloc.cli.app import ExitCode
from blindloc.cli.output import err
from blindloc.planning import wrap
from blindloc.planning.online import Localizer, Policy
from blindloc.robot.driver import Roomba
from blindloc.world import PlanRun


def run_online(robot: Roomba, run: PlanRun, clock: DriveClock, rate: float, speed_mm_s: int,
               limit: float, sink: IO[str] | None, seed: int = 1,
               score: Literal["reach", "peak", "entropy"] = "reach") -> None:
    """Localize the robot stage by stage from the durations it measures.

    Each stage: the heading the belief calls for, a spin to it from the last, a drive to
    the bump, the belief updated with the drive's duration. One JSON line per stage to
    ``sink``: stage, heading, turn, seconds spun and driven, bump bits, peak, its cell and
    point. Stops when the peak reaches the plan's 1 - delta (exit 0), after the plan's
    most stages (exit 3), or at a drive that could not have happened (exit 6).
    """
    w = run.world
    w.visibility()
    delta = float(run.doc["planner"]["delta"])
    most = int(run.doc["planner"].get("max_steps", 40))
    policy = Policy(delta=delta, max_stages=min(most, 200), score=score)
    loc = Localizer(w.cells, w.profiles, run.sigma, clock, policy, np.random.default_rng(seed))
    facing = float(run.doc.get("initial_heading", 0.0))
    while not loc.done:
        u = loc.next_heading()
        turn = wrap(u - facing)
        spun = robot.spin(turn, rate, speed_mm_s)
        drove = robot.drive_until_bump(speed_mm_s, limit)
        facing = u
        evidence = loc.update(u, drove.seconds)
        cell, mass = loc.peak
        x, y = (float(v) for v in w.cells.mid[cell])
        if sink is not None:
            sink.write(json.dumps({
                "stage": loc.stage, "heading": u, "turn": turn, "spin_s": round(spun, 4),
                "drive_s": round(drove.seconds, 4), "bumps": drove.bumps,
                "peak": round(mass, 6), "cell": cell, "point": [round(x, 6), round(y, 6)],
                "evidence": float(f"{evidence:.6g}")}) + "\n")
            sink.flush()
        err.print(f"stage {loc.stage}: heading {u:.3f} rad, drove {drove.seconds:.2f} s; "
                  f"peak {mass:.4f} at ({x:.3f}, {y:.3f})", highlight=False)
    cell, mass = loc.peak
    x, y = (float(v) for v in w.cells.mid[cell])
    if not loc.consistent:
        err.print(f"stage {loc.stage}: a drive of {drove.seconds:g} s could not have happened "
                  "on this map: the robot was moved, or the map or the clock options are "
                  "wrong", highlight=False)
        raise typer.Exit(ExitCode.INCONSISTENT)
    if mass < 1 - delta:
        err.print(f"not localized after {loc.stage} stages: peak {mass:.4f} at ({x:.3f}, "
                  f"{y:.3f})", highlight=False)
        raise typer.Exit(ExitCode.NOT_REACHED)
    err.print(f"localized in {loc.stage} stages: within {w.epsilon:g} m of ({x:.3f}, {y:.3f}) "
              f"with probability {mass:.4f}", highlight=False)
