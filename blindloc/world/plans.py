"""Plans with the world they were made for: reading a plan file and rebuilding its map."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from blindloc.errors import InputError
from blindloc.planning import Model, Plan, Settings, Start
from blindloc.planning.planio import parse_plan
from blindloc.robot.profile import RobotProfile, profile_from_dict
from blindloc.world.files import MapOptions, read_text
from blindloc.world.terms import plan_initial_sigma, plan_start
from blindloc.world.world import World, load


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
    robot : RobotProfile or None
        The robot profile the plan was made for (None: made without one).
    """

    doc: dict[str, Any]
    world: World
    headings: list[float]
    robot: RobotProfile | None = None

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

    @property
    def start(self) -> Start:
        """Where the plan's robot starts: "boundary" (older plans) or "anywhere"."""
        return plan_start(self.doc)

    @property
    def initial_sigma(self) -> float:
        """The plan's initial heading error, radians (older plans: 0)."""
        return plan_initial_sigma(self.doc)

    @property
    def on_walls(self) -> int:
        """The stages before the plan's first drive the clock stops (all: it has none)."""
        stops = [k for k, st in enumerate(self.doc["steps"]) if st.get("distance") is not None]
        return stops[0] if stops else len(self.headings)

    def predicted(self, sigma: float | None = None, model: Model | None = None, *,
                  start: Start | None = None, initial_sigma: float | None = None
                  ) -> list[NDArray[np.float64]]:
        """Return the predicted belief before the first stage and after every stage.

        Each condition left out is the plan's own (the per-stage sigma, the belief model,
        where the robot starts and how well it knows its initial heading). The belief over
        the walls' cells ends where a drive the clock stops takes the robot off them: from
        there on each stage repeats the belief before it.
        """
        k = self.on_walls
        out = self.world.track(self.headings[:k], self.sigma if sigma is None else sigma,
                               model or self.model, start=start or self.start,
                               initial_sigma=self.initial_sigma if initial_sigma is None
                               else initial_sigma)
        return out + [out[-1]] * (len(self.headings) - k)


def load_plan(plan_file: str, map_file: str, cache: bool | str | Path | None = True,
              warn: Callable[[str], None] | None = None) -> PlanRun:
    """Read a plan and its map; refuse a map other than the one the plan was made for.

    The map is rebuilt with the plan's epsilon, robot radius and map options (the region
    kept and how a ROS map was traced), so it has the cells the plan was made on.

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
    options = MapOptions.from_record(doc["map"].get("options"), source)
    w = load(map_file, float(model["epsilon"]), float(model["robot_radius"]), cache, warn,
             options)
    want = doc["map"]["sha256"]
    if w.map.sha256 != want:
        raise InputError(f"{source} was made for the map {doc['map']['name']!r} "
                         f"(sha256 {str(want)[:12]}...), not for {map_file} "
                         f"(sha256 {w.map.sha256[:12]}...)")
    robot = None if doc.get("robot") is None else profile_from_dict(doc["robot"],
                                                                    f"{source}: robot")
    return PlanRun(doc, w, [float(st["heading"]) for st in doc["steps"]], robot)
