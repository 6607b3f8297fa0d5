"""What a simulation needs from a plan, read alike from a Plan or from a plan document."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from blindloc.planning import Plan, Start


@dataclass(frozen=True)
class PlanTerms:
    """What a simulation needs from a plan (a Plan or a plan document)."""

    headings: list[float]
    sigma: float
    target: tuple[float, float]
    start: Start = "boundary"
    initial_sigma: float = 0.0


def plan_terms(plan: Plan | Mapping[str, Any]) -> PlanTerms:
    """Return a plan's headings, sigma, result point, start and initial heading error."""
    if isinstance(plan, Plan):
        s = plan.settings
        return PlanTerms([st.heading for st in plan.steps], s.sigma, plan.point, s.start,
                         s.initial_sigma)
    point = plan["result"]["point"]
    return PlanTerms([float(st["heading"]) for st in plan["steps"]],
                     float(plan["model"]["sigma"]), (float(point[0]), float(point[1])),
                     plan_start(plan), plan_initial_sigma(plan))


def plan_start(doc: Mapping[str, Any]) -> Start:
    """Return where a plan document's robot starts (older plans: on the boundary)."""
    return "anywhere" if doc.get("start") == "anywhere" else "boundary"


def plan_initial_sigma(doc: Mapping[str, Any]) -> float:
    """Return a plan document's initial heading error, radians (older plans: 0)."""
    value = doc.get("initial_heading_sigma", 0.0)
    return float(value) if isinstance(value, (int, float)) else 0.0
