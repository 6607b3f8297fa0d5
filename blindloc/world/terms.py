"""What a simulation needs from a plan, and the simulations a world runs of one.

The terms read alike from a Plan or from a plan document; the simulations are a check
(``World.simulate``), a plan's verification and its robustness.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from blindloc.geometry.cspace import CSpace
from blindloc.planning import Plan, Settings, Start, Verified
from blindloc.planning.planio import check_terms
from blindloc.sim.robustness import Robustness, tolerance
from blindloc.sim.simulate import Outcome, Stopping, simulate, turns


@dataclass(frozen=True)
class PlanTerms:
    """What a simulation needs from a plan (a Plan or a plan document)."""

    headings: list[float]
    sigma: float
    target: tuple[float, float]
    start: Start = "boundary"
    initial_sigma: float = 0.0
    turns: list[float] | None = None
    bias_sigma: float = 0.0
    distances: list[float | None] | None = None
    stopping: Stopping | None = None


def plan_terms(plan: Plan | Mapping[str, Any]) -> PlanTerms:
    """Return a plan's headings, sigma, result point, start and initial heading error.

    A plan document's fields that a simulation reads are checked as a plan file's are
    (:func:`~blindloc.planning.planio.check_terms`): one InputError line for a bad one.
    """
    if isinstance(plan, Plan):
        s = plan.settings
        return PlanTerms([st.heading for st in plan.steps], s.sigma, plan.point, s.start,
                         s.initial_sigma, [st.turn for st in plan.steps], s.bias_sigma,
                         [st.distance for st in plan.steps], s.stopping)
    check_terms(plan)
    point = plan["result"]["point"]
    return PlanTerms([float(st["heading"]) for st in plan["steps"]],
                     float(plan["model"]["sigma"]), (float(point[0]), float(point[1])),
                     plan_start(plan), plan_initial_sigma(plan),
                     [float(st["turn"]) for st in plan["steps"]], plan_bias_sigma(plan),
                     [None if st.get("distance") is None else float(st["distance"])
                      for st in plan["steps"]], plan_stopping(plan))


def settings_terms(s: Settings, headings: list[float], point: tuple[float, float],
                   distances: list[float | None] | None = None) -> PlanTerms:
    """Return the terms of a plan still being made: its headings, to end at ``point``."""
    return PlanTerms(headings, s.sigma, point, s.start, s.initial_sigma,
                     list(turns(headings, s.initial_heading)), s.bias_sigma, distances,
                     s.stopping)


def plan_start(doc: Mapping[str, Any]) -> Start:
    """Return where a plan document's robot starts (older plans: on the boundary)."""
    return "anywhere" if doc.get("start") == "anywhere" else "boundary"


def plan_initial_sigma(doc: Mapping[str, Any]) -> float:
    """Return a plan document's initial heading error, radians (older plans: 0)."""
    value = doc.get("initial_heading_sigma", 0.0)
    return float(value) if isinstance(value, (int, float)) else 0.0


def plan_bias_sigma(doc: Mapping[str, Any]) -> float:
    """Return the spin-rate bias std. dev. a plan document was made for (older plans: 0)."""
    value = doc["model"].get("bias_sigma", 0.0)
    return float(value) if isinstance(value, (int, float)) else 0.0


def plan_stopping(doc: Mapping[str, Any]) -> Stopping:
    """Return the stopped drives' model a plan document was made for (older: the default)."""
    model, default = doc["model"], Stopping()
    return Stopping(float(model.get("speed_sigma", default.speed_sigma)),
                    float(model.get("stop_spread", default.spread)))


def simulate_terms(physics: CSpace, epsilon: float, snap: float, t: PlanTerms, trials: int,
                   seed: int, *, sigma: float | None = None,
                   start: tuple[float, float] | Literal["anywhere", "boundary"] | None = None,
                   independent: bool = False, keep: int = 0,
                   progress: Callable[[int, int], None] | None = None,
                   initial_sigma: float | None = None, bias: float = 0.0,
                   bias_sigma: float | None = None, stopping: Stopping | None = None,
                   jobs: int = 1) -> Outcome:
    """Simulate a plan in ``physics`` (see :meth:`blindloc.world.World.simulate`)."""
    where = t.start if start is None else start
    return simulate(physics, t.headings, t.sigma if sigma is None else sigma, t.target,
                    epsilon, trials=trials, seed=seed,
                    start=None if where == "boundary" else where, independent=independent,
                    keep=keep, progress=progress,
                    initial_sigma=t.initial_sigma if initial_sigma is None else initial_sigma,
                    bias=bias, bias_sigma=t.bias_sigma if bias_sigma is None else bias_sigma,
                    turned=t.turns, snap=snap, distances=t.distances,
                    stopping=stopping or t.stopping, jobs=jobs)


#: A verification whose interval straddles 1 - delta is rerun with 4 times the robots, up to
#: this many times the trials asked for: a plan 0.0006 above 0.99 then passes at 20,000.
MOST_TRIALS_FACTOR = 16


def verify_terms(physics: CSpace, epsilon: float, snap: float, t: PlanTerms, trials: int,
                 seed: int, delta: float) -> Outcome:
    """Simulate a plan until its success's 95% interval is clear of ``1 - delta``.

    ``trials`` robots first; while the success is at least ``1 - delta`` but the interval
    reaches below it, four times as many (the same seed), up to
    :data:`MOST_TRIALS_FACTOR` times ``trials``. A plan that falls short stops at once.
    A plan made for a spin-rate bias of up to F (``t.bias_sigma``) is simulated with every
    robot's bias at -F, 0 and +F, and the worst of the three is its verdict.
    """
    worst: Outcome | None = None
    for bias in ((0.0,) if t.bias_sigma == 0 else (-t.bias_sigma, 0.0, t.bias_sigma)):
        n = trials
        while True:
            out = simulate_terms(physics, epsilon, snap, t, n, seed, bias=bias, bias_sigma=0.0)
            if not out.ci95[0] < 1 - delta <= out.success or \
                    n * 4 > trials * MOST_TRIALS_FACTOR:
                break
            n *= 4
        if worst is None or out.ci95[0] < worst.ci95[0]:
            worst = out
        if out.ci95[0] < 1 - delta:
            break   # it falls short: the other biases cannot save it
    assert worst is not None
    return worst


def verifier(physics: CSpace, epsilon: float, snap: float, s: Settings, trials: int,
             seed: int, phase: Callable[[str], None] | None = None
             ) -> Callable[..., Verified]:
    """Return the planner's check of a plan: :func:`verify_terms` of its headings.

    It is called ``check(headings, point)``, or with the stages' stop distances after them.
    """
    def check(headings: list[float], point: tuple[float, float],
              distances: list[float | None] | None = None) -> Verified:
        if phase is not None:
            phase(f"verifying a plan of {len(headings)} stages ({trials:,} simulated runs)")
        out = verify_terms(physics, epsilon, snap,
                           settings_terms(s, headings, point, distances), trials, seed,
                           s.delta)
        return Verified(trials=out.trials, seed=seed, success=out.success, ci95=out.ci95)
    return check


def robustness(physics: CSpace, epsilon: float, snap: float, plan: Plan, trials: int,
               seed: int) -> Robustness:
    """Simulate a plan along the noise and bias lines of the sweep: its robustness.

    Each point is a robot of that one bias (none drawn at random, whatever the plan was
    made for).
    """
    t = plan_terms(plan)
    return tolerance(lambda scale, bias: simulate_terms(physics, epsilon, snap, t, trials, seed,
                                                        sigma=t.sigma * scale, bias=bias,
                                                        bias_sigma=0.0),
                     plan.settings.delta, trials, seed)
