"""Carrying a localized belief on to a goal: the dock, not the corner the search liked best.

With ``Settings.goal`` every search first localizes the robot wherever it gathers best, then
:func:`to_goal` continues the plan into the goal's cell. From a known cell the drives toward
the goal can be chosen for that cell alone, which is surer than gathering a spread belief
at the goal directly (the lab's south-west corner: 0.952 simulated in 26 stages, against
0.934 and not localized).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial

from blindloc.planning.beam import _beam
from blindloc.planning.rooms import CORNER_GAIN, CORNER_PATIENCE, _data, place_score
from blindloc.planning.state import _Belief, _Planner


def to_goal(planner: _Planner, start: Sequence[float], b: _Belief,
            progress: Callable[[int, float, float], None] | None = None
            ) -> tuple[list[float], _Belief]:
    """Carry a belief (gathered by ``start``) on to the goal's cell (``planner.target``).

    A beam search scored by the expected stages to the goal cell, counted through headings
    that keep a robot on it ("stay"), through any heading, and (not on a large map) by the
    shortest-path distance to it, at beam widths w, 2w and 3w until one reaches the goal;
    the plan of the goal cell's highest mass wins (ties: fewer stages). Localizing first
    and then driving to the goal is surer than gathering at the goal directly: from a
    known cell the drives toward it can be chosen for that cell alone.

    Returns
    -------
    headings : list of float
        ``start`` and the stages that follow it.
    belief : _Belief
        The belief after them.
    """
    s, target = planner.s, planner.target
    assert target is not None
    data = _data(planner)
    best: tuple[float, int, list[float], _Belief] = (planner.success(b.p), -len(start),
                                                      list(start), b)
    kinds = ("stay", "any") if planner.large else ("stay", "any", "gather")
    for width in (f * s.beam_width for f in (1, 2, 3)):
        for kind in kinds:
            if best[0] >= 1 - s.delta / 2 or planner.late():
                break
            key = place_score(planner, kind, f"{kind}:goal", "goal",
                              partial(data.goal_stages, kind, target))
            if key is None:
                continue
            planner.say(f"to the goal: {kind}, beam width {width}")
            headings, q = _beam(planner, b, None, progress, key=key, start=tuple(start),
                                width=width, goal=1 - s.delta / 2, patience=CORNER_PATIENCE,
                                gain=CORNER_GAIN)
            mass = planner.success(q.p)
            if (mass, -len(headings)) > (best[0], best[1]):
                best = (mass, -len(headings), list(headings), q)
    return best[2], best[3]
