"""What simulated robots of the closed loop did: :class:`OnlineOutcome`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from blindloc.sim.simulate import wilson


@dataclass(frozen=True)
class OnlineOutcome:
    """Simulated robots localized by the closed-loop policy.

    Attributes
    ----------
    stages : ndarray of int
        Stages each robot drove before its belief's peak reached ``1 - delta`` (or it
        stopped: ``max_stages``, or lost).
    localized : ndarray of bool
        Whether it said localized: the peak reached ``1 - delta`` on a belief its drives
        did not contradict.
    success : ndarray of bool
        Whether it then stood within epsilon of its peak cell's midpoint.
    trials, seed : int
        Simulated robots and the seed.
    final : ndarray of shape (trials, 2)
        Where each robot stopped, metres.
    lost : ndarray of bool
        Whether it stopped because its drives said it was lost.
    restarts : ndarray of int
        How often it started again.
    spin, speed : ndarray of shape (trials, 3)
        Its spin-rate and speed biases: the truth, the final estimate and its std. dev.
    kidnapped : ndarray of bool
        Whether it was carried away (``RobotErrors.kidnap``).
    reached : ndarray of bool
        With a goal: whether it then drove on to within epsilon of the goal.
    onward : ndarray of int
        With a goal: the stages of its goal's plan (0: it did not localize).
    thinking : ndarray of shape (trials, 2)
        The CPU seconds its loop spent choosing headings and taking durations (the pauses
        before and after each drive), in the process that ran it.
    decisions : ndarray of int
        How many headings it chose by lookahead: every stage's but the first, which every
        robot of a run shares (:func:`~blindloc.planning.online.first_heading`).
    """

    stages: NDArray[np.int64]
    localized: NDArray[np.bool_]
    success: NDArray[np.bool_]
    trials: int
    seed: int
    final: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((0, 2)))
    lost: NDArray[np.bool_] = field(repr=False, default_factory=lambda: np.zeros(0, bool))
    restarts: NDArray[np.int64] = field(repr=False,
                                        default_factory=lambda: np.zeros(0, np.int64))
    spin: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((0, 3)))
    speed: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((0, 3)))
    kidnapped: NDArray[np.bool_] = field(repr=False, default_factory=lambda: np.zeros(0, bool))
    reached: NDArray[np.bool_] = field(repr=False, default_factory=lambda: np.zeros(0, bool))
    onward: NDArray[np.int64] = field(repr=False, default_factory=lambda: np.zeros(0, np.int64))
    thinking: NDArray[np.float64] = field(repr=False,
                                          default_factory=lambda: np.zeros((0, 2)))
    decisions: NDArray[np.int64] = field(repr=False,
                                         default_factory=lambda: np.zeros(0, np.int64))

    @property
    def noticed(self) -> float:
        """Return the share of the kidnapped robots that were not fooled (NaN: none was).

        Not fooled: it said lost, or it ended where it believed (it relocalized, after a
        restart or because its belief still held the place it was carried to).
        """
        k = self.kidnapped
        if not k.any():
            return math.nan
        return float((self.lost[k] | self.success[k]).mean())

    @property
    def rate(self) -> float:
        """Fraction of robots that localized and stood where their belief said."""
        return float(self.success.mean())

    @property
    def ci95(self) -> tuple[float, float]:
        """Wilson 95% interval of :attr:`rate`."""
        return wilson(int(self.success.sum()), self.trials)

    @property
    def wrong(self) -> int:
        """Robots that said localized and stood elsewhere: sure and wrong."""
        return int((self.localized & ~self.success).sum())

    @property
    def right_ci95(self) -> tuple[float, float]:
        """Wilson 95% interval of the share of localized robots that stood where believed."""
        return wilson(int(self.success.sum()), max(int(self.localized.sum()), 1))

    @property
    def decision_seconds(self) -> float:
        """CPU seconds per heading chosen by lookahead, over every robot (NaN: none was)."""
        made = int(self.decisions.sum())
        return float(self.thinking[:, 0].sum() / made) if made else math.nan
