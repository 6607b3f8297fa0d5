"""Plans as JSON, exactly as ``docs/plan-format.md`` (``blindloc.plan/1``) says.

Fields may be added, never renamed or dropped: other tools read these files.
"""

from __future__ import annotations

import json
import math
from typing import Any

from blindloc.errors import InputError
from blindloc.maps import Map
from blindloc.planner import Plan

FORMAT = "blindloc.plan/1"
REQUIRED = {
    "": ("format", "map", "model", "planner", "initial_heading", "steps", "result"),
    "map": ("name", "sha256"),
    "model": ("epsilon", "sigma", "robot_radius"),
    "planner": ("alpha", "candidates", "delta"),
    "step": ("heading", "turn", "entropy", "peak"),
    "result": ("point", "segment", "probability", "entropy", "localized"),
}


def plan_document(plan: Plan, world: Map, epsilon: float) -> dict[str, Any]:
    """Return the plan as the JSON object of the plan format."""
    s = plan.settings
    return {
        "format": FORMAT,
        "map": {"name": world.name, "sha256": world.sha256},
        "model": {"epsilon": epsilon, "sigma": s.sigma, "robot_radius": world.robot_radius,
                  "entropy": s.entropy, "belief": s.model, "bins_per_sigma": s.bins_per_sigma},
        "planner": {"alpha": s.alpha, "candidates": s.candidates, "delta": s.delta,
                    "max_steps": s.max_steps, "subplan_steps": s.subplan_steps,
                    "alphas": list(s.alphas), "widen": s.widen, "directions": s.directions,
                    "rate": s.rate, "settle": s.settle, "search": s.search,
                    "beam_width": s.beam_width},
        "initial_heading": s.initial_heading,
        "steps": [{"heading": st.heading, "turn": st.turn, "entropy": st.entropy,
                   "peak": st.peak, "cell": st.cell} for st in plan.steps],
        "result": {"point": list(plan.point), "segment": [list(p) for p in plan.segment],
                   "probability": plan.probability, "entropy": plan.entropy,
                   "localized": plan.localized, "cell": plan.cell, "stages": len(plan.steps)},
    }


def dumps(plan: Plan, world: Map, epsilon: float) -> str:
    """Serialize a plan; the same plan always gives the same bytes."""
    return json.dumps(plan_document(plan, world, epsilon), indent=1) + "\n"


def missing_fields(doc: Any) -> list[str]:
    """Return the required fields of the plan format absent from ``doc`` (none: conforms)."""
    if not isinstance(doc, dict):
        return ["<top level is not an object>"]
    out = [k for k in REQUIRED[""] if k not in doc]
    for part in ("map", "model", "planner", "result"):
        if isinstance(doc.get(part), dict):
            out += [f"{part}.{k}" for k in REQUIRED[part] if k not in doc[part]]
    if doc.get("format") != FORMAT:
        out.append("format (must be blindloc.plan/1)")
    for i, st in enumerate(doc.get("steps") or []):
        out += [f"steps[{i}].{k}" for k in REQUIRED["step"] if k not in st]
    return out


def parse_plan(text: str, source: str) -> dict[str, Any]:
    """Parse a plan file's text; a malformed or incomplete plan is one InputError line.

    Parameters
    ----------
    text : str
        The file's contents.
    source : str
        Its name, for messages.

    Returns
    -------
    dict
        The plan document, with every required field present and finite headings.
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"{source}:{e.lineno}:{e.colno}: not JSON: {e.msg}") from None
    missing = missing_fields(doc)
    if missing:
        raise InputError(f"{source}: not a blindloc plan; missing or wrong: "
                         + ", ".join(missing[:6]) + (" ..." if len(missing) > 6 else ""))
    for i, st in enumerate(doc["steps"]):
        h = st["heading"]
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h):
            raise InputError(f"{source}: steps[{i}].heading must be a finite number of radians,"
                             f" got {h!r}")
    point = doc["result"]["point"]
    if not (isinstance(point, list) and len(point) == 2
            and all(isinstance(v, (int, float)) and math.isfinite(v) for v in point)):
        raise InputError(f"{source}: result.point must be [x, y] in metres, got {point!r}")
    return dict(doc)
