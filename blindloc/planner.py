"""Compatibility module: re-exports :mod:`blindloc.planning`'s public names.

The planner is now the package :mod:`blindloc.planning`, split by search; this module keeps
``from blindloc.planner import Settings, plan, plan_map, ...`` working.
"""

from blindloc.planning import (
    Model,
    Plan,
    Search,
    Settings,
    Start,
    Step,
    Verified,
    adjust_action,
    adjust_action_joint,
    auto_searches,
    gathering_cost,
    plan,
    plan_map,
    rooms_search,
    top_pairs,
    wrap,
)

__all__ = [
    "Model",
    "Plan",
    "Search",
    "Settings",
    "Start",
    "Step",
    "Verified",
    "adjust_action",
    "adjust_action_joint",
    "auto_searches",
    "gathering_cost",
    "plan",
    "plan_map",
    "rooms_search",
    "top_pairs",
    "wrap",
]
