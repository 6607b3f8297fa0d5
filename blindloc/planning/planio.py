"""Plans as JSON, exactly as ``docs/plan-format.md`` (``blindloc.plan/1``) says.

Fields may be added, never renamed or dropped: other tools read these files.
"""

from __future__ import annotations

import json
import math
from typing import Any

from blindloc.belief.interior import MAX_INITIAL_SIGMA
from blindloc.documents import Field, check, load_json
from blindloc.errors import InputError
from blindloc.geometry.maps import Map
from blindloc.planning import Plan
from blindloc.sim.robustness import Robustness

FORMAT = "blindloc.plan/1"
REQUIRED = {
    "": ("format", "map", "model", "planner", "initial_heading", "steps", "result"),
    "map": ("name", "sha256"),
    "model": ("epsilon", "sigma", "robot_radius"),
    "planner": ("alpha", "candidates", "delta"),
    "step": ("heading", "turn", "entropy", "peak"),
    "result": ("point", "segment", "probability", "entropy", "localized"),
}


def plan_document(plan: Plan, world: Map, epsilon: float,
                  options: dict[str, Any] | None = None,
                  robot: dict[str, Any] | None = None) -> dict[str, Any]:
    """Return the plan as the JSON object of the plan format.

    ``options`` are the map options the C-space was built with (``map.options``: the region
    kept and how a ROS map was traced), so that the plan's users rebuild the same C-space;
    ``robot`` is the robot profile the plan was made for, when one was given.
    """
    s = plan.settings
    stopped = any(st.distance is not None for st in plan.steps)
    where: dict[str, Any] = {"name": world.name, "sha256": world.sha256}
    if options is not None:
        where["options"] = options
    return {
        "format": FORMAT,
        "map": where,
        "model": {"epsilon": epsilon, "sigma": s.sigma, "robot_radius": world.robot_radius,
                  "entropy": s.entropy, "belief": s.model, "bins_per_sigma": s.bins_per_sigma,
                  "bias_sigma": s.bias_sigma,
                  **({} if not stopped else {"speed_sigma": s.stopping.speed_sigma,
                                             "stop_spread": s.stopping.spread})},
        **({} if robot is None else {"robot": robot}),
        "planner": {"alpha": s.alpha, "candidates": s.candidates, "delta": s.delta,
                    "max_steps": s.max_steps, "subplan_steps": s.subplan_steps,
                    "alphas": list(s.alphas), "widen": s.widen, "directions": s.directions,
                    "rate": s.rate, "settle": s.settle, "search": s.search,
                    "beam_width": s.beam_width},
        "initial_heading": s.initial_heading,
        "initial_heading_sigma": s.initial_sigma,
        "start": s.start,
        "steps": [{"heading": st.heading, "turn": st.turn, "entropy": st.entropy,
                   "peak": st.peak, "cell": st.cell,
                   **({} if st.distance is None else {"distance": st.distance})}
                  for st in plan.steps],
        "result": {"point": list(plan.point), "segment": [list(p) for p in plan.segment],
                   "probability": plan.probability, "entropy": plan.entropy,
                   "localized": plan.localized, "cell": plan.cell, "stages": len(plan.steps),
                   **({} if plan.goal is None else {"goal": list(plan.goal)}),
                   **({"out_of_time": True} if plan.out_of_time else {})},
        **({} if plan.verified is None else {"verified": {
            "trials": plan.verified.trials, "seed": plan.verified.seed,
            "success": plan.verified.success, "ci95": list(plan.verified.ci95)}}),
        **({} if plan.robustness is None else {"robustness": _robustness(plan.robustness)}),
    }


def _robustness(r: Robustness) -> dict[str, Any]:
    return {"trials": r.trials, "seed": r.seed, "threshold": r.threshold,
            "noise_scale": r.noise_scale, "bias": r.bias,
            "noise": [list(p) for p in r.noise], "bias_line": [list(p) for p in r.bias_line]}


def dumps(plan: Plan, world: Map, epsilon: float, options: dict[str, Any] | None = None,
          robot: dict[str, Any] | None = None) -> str:
    """Serialize a plan; the same plan always gives the same bytes."""
    return json.dumps(plan_document(plan, world, epsilon, options, robot), indent=1) + "\n"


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
    steps = doc.get("steps")
    for i, st in enumerate(steps if isinstance(steps, list) else []):
        if isinstance(st, dict):
            out += [f"steps[{i}].{k}" for k in REQUIRED["step"] if k not in st]
    return out


#: Every field a command reads of a plan, checked when the plan is read (docs/plan-format.md).
FIELDS = [
    Field("format", "string"),
    Field("map", "object"), Field("map.name", "string"), Field("map.sha256", "string"),
    Field("map.options", "object", optional=True, nullable=True),
    Field("map.options.region", "point", -1e7, 1e7, optional=True, nullable=True),
    Field("map.options.unknown_free", "bool", optional=True),
    Field("map.options.simplify", "number", 0, 1e3, optional=True, nullable=True),
    Field("map.options.min_hole_area", "number", 0, 1e6, optional=True, nullable=True),
    Field("model", "object"),
    Field("model.epsilon", "number", 0, 1e3, open_lo=True),
    Field("model.sigma", "number", 0, 10),
    Field("model.robot_radius", "number", 0, 1e3),
    Field("model.belief", "string", optional=True, choices=("joint", "paper")),
    Field("model.bias_sigma", "number", 0, 1, optional=True),
    Field("model.speed_sigma", "number", 0, 0.5, optional=True),
    Field("model.stop_spread", "number", 0, 1, optional=True),
    Field("planner", "object"),
    Field("planner.delta", "number", 0, 1, open_lo=True),
    Field("planner.max_steps", "integer", 1, 100_000, optional=True),
    Field("initial_heading", "number", -1e6, 1e6),
    Field("initial_heading_sigma", "number", 0, MAX_INITIAL_SIGMA, optional=True),
    Field("start", "string", optional=True, choices=("boundary", "anywhere")),
    Field("steps", "list"), Field("steps[]", "object"),
    Field("steps[].heading", "number", -1e6, 1e6),
    # A turn is in (-pi, pi]; twice that still spins a robot a sane amount.
    Field("steps[].turn", "number", -2 * math.pi, 2 * math.pi),
    Field("steps[].entropy", "number"), Field("steps[].peak", "number", 0, 1),
    Field("steps[].cell", "integer", 0, 10**9, optional=True),
    Field("steps[].distance", "number", 0, 1e3, optional=True, nullable=True, open_lo=True),
    Field("result", "object"),
    Field("result.point", "point", -1e7, 1e7),
    Field("result.segment", "list"), Field("result.segment[]", "point", -1e7, 1e7),
    Field("result.probability", "number", 0, 1),
    Field("result.entropy", "number"),
    Field("result.localized", "bool"),
    Field("result.cell", "integer", 0, 10**9, optional=True),
    Field("result.stages", "integer", 0, 10**9, optional=True),
    Field("result.goal", "point", -1e7, 1e7, optional=True),
    Field("verified", "object", optional=True),
    Field("verified.trials", "integer", 0, 10**12, optional=True),
    Field("verified.success", "number", 0, 1, optional=True),
    Field("robot", "object", optional=True, nullable=True),
]


def parse_plan(text: str, source: str) -> dict[str, Any]:
    """Parse a plan file's text; a malformed plan is one InputError line.

    Every field a command reads (:data:`FIELDS`) is checked here, once, for its type and
    range; the message names the file and the field's path (``steps[3].turn``).

    Parameters
    ----------
    text : str
        The file's contents.
    source : str
        Its name, for messages.

    Returns
    -------
    dict
        The plan document: every field a command reads present, of the right type and range.
    """
    doc = load_json(text, source)
    if not isinstance(doc, dict):
        raise InputError(f"{source}: not a blindloc plan: the top level is not an object")
    if doc.get("format") != FORMAT:
        raise InputError(f"{source}: not a blindloc plan: format must be {FORMAT!r}, got "
                         f"{doc.get('format')!r}"[:200])
    check_plan(doc, source)
    return dict(doc)


#: What a simulation reads of a plan document (:func:`check_terms`).
SIMULATED = ("model", "model.sigma", "model.bias_sigma", "model.speed_sigma",
             "model.stop_spread", "initial_heading_sigma", "start", "steps", "steps[]",
             "steps[].heading", "steps[].turn", "steps[].distance", "result", "result.point")


def check_terms(doc: Any, source: str = "plan") -> None:
    """Check the fields of a plan document that a simulation reads (:data:`SIMULATED`).

    For a document the API is handed, perhaps built by hand with those alone; a plan file
    is checked whole (:func:`check_plan`).
    """
    check(doc, [f for f in FIELDS if f.path in SIMULATED], source)


def check_plan(doc: Any, source: str = "plan") -> None:
    """Check a plan document (from a file or the API) as :func:`parse_plan` does.

    The ``robot`` profile in it is checked where it is read (a robot profile's reader).
    """
    missing = missing_fields(doc)
    if missing:
        raise InputError(f"{source}: not a blindloc plan; missing or wrong: "
                         + ", ".join(missing[:6]) + (" ..." if len(missing) > 6 else ""))
    check(doc, FIELDS, source)
