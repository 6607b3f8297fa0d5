"""Plans as JSON, exactly as ``docs/plan-format.md`` (``blindloc.plan/1``) says.

Fields may be added, never renamed or dropped: other tools read these files.
"""

from __future__ import annotations

import json
import math
from typing import Any

from blindloc.belief.interior import MAX_INITIAL_SIGMA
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
    where: dict[str, Any] = {"name": world.name, "sha256": world.sha256}
    if options is not None:
        where["options"] = options
    return {
        "format": FORMAT,
        "map": where,
        "model": {"epsilon": epsilon, "sigma": s.sigma, "robot_radius": world.robot_radius,
                  "entropy": s.entropy, "belief": s.model, "bins_per_sigma": s.bins_per_sigma,
                  "bias_sigma": s.bias_sigma},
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
                   "peak": st.peak, "cell": st.cell} for st in plan.steps],
        "result": {"point": list(plan.point), "segment": [list(p) for p in plan.segment],
                   "probability": plan.probability, "entropy": plan.entropy,
                   "localized": plan.localized, "cell": plan.cell, "stages": len(plan.steps),
                   **({} if plan.goal is None else {"goal": list(plan.goal)})},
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
    for i, st in enumerate(doc.get("steps") or []):
        out += [f"steps[{i}].{k}" for k in REQUIRED["step"] if k not in st]
    return out


def _number(value: Any, where: str, source: str, lo: float = -math.inf, hi: float = math.inf,
            open_lo: bool = False) -> float:
    """Return the finite number at ``where`` in a plan, checked against its range."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    x = math.nan
    if ok:
        try:
            x = float(value)
        except OverflowError:
            ok = False
    if not ok or not math.isfinite(x) or x < lo or x > hi or (open_lo and x == lo):
        bounds = "" if (lo, hi) == (-math.inf, math.inf) else \
            f" in {'(' if open_lo else '['}{lo:g}, {hi:g}]"
        raise InputError(f"{source}: {where} must be a finite number{bounds}, got {value!r}")
    return x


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
        The plan document: every required field present, of the right type and range.
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"{source}:{e.lineno}:{e.colno}: not JSON: {e.msg}") from None
    except RecursionError:
        raise InputError(f"{source}: not a blindloc plan: nested too deeply") from None
    if not isinstance(doc, dict):
        raise InputError(f"{source}: not a blindloc plan: the top level is not an object")
    for part in ("map", "model", "planner", "result"):
        if part in doc and not isinstance(doc[part], dict):
            raise InputError(f"{source}: {part} must be an object, got {doc[part]!r}")
    if "steps" in doc and not (isinstance(doc["steps"], list)
                               and all(isinstance(st, dict) for st in doc["steps"])):
        raise InputError(f"{source}: steps must be a list of objects")
    missing = missing_fields(doc)
    if missing:
        raise InputError(f"{source}: not a blindloc plan; missing or wrong: "
                         + ", ".join(missing[:6]) + (" ..." if len(missing) > 6 else ""))
    model, result = doc["model"], doc["result"]
    _number(model["epsilon"], "model.epsilon", source, 0, 1e3, open_lo=True)
    _number(model["sigma"], "model.sigma", source, 0, 10)
    _number(model["robot_radius"], "model.robot_radius", source, 0, 1e3)
    _number(doc["planner"]["delta"], "planner.delta", source, 0, 1, open_lo=True)
    _number(result["probability"], "result.probability", source, 0, 1)
    for i, st in enumerate(doc["steps"]):
        _number(st["heading"], f"steps[{i}].heading", source, -1e6, 1e6)
    if "initial_heading_sigma" in doc:
        _number(doc["initial_heading_sigma"], "initial_heading_sigma", source, 0,
                MAX_INITIAL_SIGMA)
    if doc.get("start", "boundary") not in ("boundary", "anywhere"):
        raise InputError(f"{source}: start must be \"boundary\" or \"anywhere\", "
                         f"got {doc['start']!r}")
    point = result["point"]
    if not (isinstance(point, list) and len(point) == 2):
        raise InputError(f"{source}: result.point must be [x, y] in metres, got {point!r}")
    for i, v in enumerate(point):
        _number(v, f"result.point[{i}]", source, -1e7, 1e7)
    if not isinstance(doc["map"]["sha256"], str):
        raise InputError(f"{source}: map.sha256 must be a string")
    return dict(doc)
