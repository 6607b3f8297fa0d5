"""Active localization planning (paper, Section IV, and searches beyond it), split by search.

:mod:`~blindloc.planning.settings` holds the values (settings, steps, plans),
:mod:`~blindloc.planning.adjust` AdjustAction (Algorithm 2), :mod:`~blindloc.planning.state`
the state a planning run shares, and one module each the searches:
:mod:`~blindloc.planning.greedy` (the paper's Algorithms 3 and 4),
:mod:`~blindloc.planning.beam`, :mod:`~blindloc.planning.rooms`, and
:mod:`~blindloc.planning.auto` (``plan``, which runs one or ``auto``'s portfolio of them).
:mod:`~blindloc.planning.online` is the closed loop, which plans each heading as the robot
goes, and :mod:`~blindloc.planning.planio` writes and reads plans as JSON.
"""

from blindloc.planning.adjust import adjust_action, adjust_action_joint, wrap
from blindloc.planning.auto import auto_searches, plan, plan_map
from blindloc.planning.beam import gathering_cost
from blindloc.planning.greedy import top_pairs
from blindloc.planning.rooms import rooms_search
from blindloc.planning.settings import Model, Plan, Search, Settings, Start, Step, Verified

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
