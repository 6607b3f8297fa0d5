"""Self-calibration while localizing: the spin rate and drive speed as unknowns.

A robot out of the box turns ``1 + b`` times as far as commanded and drives ``1 + s`` times
as fast as assumed, ``b`` and ``s`` unknown. Given them, the closed loop's joint belief is
exact: the drive of stage k heads ``u_k + b T_k``, ``T_k`` the commanded turns so far, and is
timed by a clock ``1 + s`` times faster. Over them the belief is a mixture, and this module
computes it by adaptive Gauss-Hermite quadrature: nodes ``(b_i, s_j)`` placed on a normal
approximation of their posterior, each with the joint belief of its own robot and the
likelihood of every duration so far; a node's weight is its Gauss-Hermite weight times
prior times likelihood over the normal it was placed on. When the posterior has moved away
from the normal the nodes were placed on, they are placed anew and each new node's belief
is replayed from the prior through every stage, so every weight is exact for its node.
A drive's evidence is the ratio of the quadrature's evidence after it (on the nodes placed
anew) to before.

After a long turn the spin nodes head a drive far apart, and the posterior can be a peak as
narrow as the heading error over the turn, between two nodes, that a spurious match at a
node outweighs: the normal the nodes then close in on is the wrong one, for good. So a
drive that moves the posterior, or that no node explains, while adjacent nodes head it more
than twice the heading error apart, is judged on equally spaced spin nodes that head it
closer than that (up to ``FINE``), and the usual nodes return only where they give the
evidence the fine ones give: a peak over a floor (robots the drive explains, and robots it
does not) stays on the fine nodes until a later drive decides it. The speed nodes of one
spin rate head alike, so each stage traces their drives once for all of them.

The lookahead sees every spin node: the candidate's spread is the nodes' spreads, each
shifted by ``b_i`` times the candidate's turn, added; the speed's spread widens its clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.cell import uniform_prior
from blindloc.belief.clock import DriveClock, diffuse
from blindloc.belief.interior import anywhere_belief
from blindloc.belief.joint import joint_prior
from blindloc.belief.slips import SlipBelief, slip_steps
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.visibility import Profiles
from blindloc.planning.mixture import Mixture
from blindloc.planning.nodes import RatePrior, even, log_ratio, rule

__all__ = ["RatePrior", "Rates"]

#: Nodes whose weight falls below this are dropped until the nodes are placed anew.
PRUNE = 1e-9

#: The most placements per drive (each at most halves or doubles the nodes' spread).
ZOOMS = 6

#: How many times the spin nodes a second opinion (:meth:`Rates.reconsider`) starts from.
DENSE = 3

#: The most spin nodes a drive is judged on where the usual ones lie too far apart.
FINE = 81

#: The usual nodes replace fine ones whose evidence they give to within this factor.
COARSE = 1.25


@dataclass
class _Node:
    spin: float
    speed: float
    belief: SlipBelief | None
    #: log of the likelihood of every duration so far (outliers included).
    loglik: float = 0.0


@dataclass(frozen=True)
class _Stage:
    heading: float
    turned: float
    seconds: float


@dataclass
class Rates:
    """The mixture over the two biases: its nodes, their weights, and the stages so far.

    Parameters
    ----------
    cells, profiles : Cells, Profiles
        The map's cells and visibility profiles.
    sigma : float
        Per-stage heading error std. dev., radians.
    clock : DriveClock
        The drive-time model at the assumed speed.
    stages : int
        The most stages (sizes the heading-error grids).
    prior : RatePrior
        What is known of the biases.
    start : {"boundary", "anywhere"}
        Where the robot was put down.
    initial_sigma : float
        Std. dev. of its initial heading error, radians.
    """

    cells: Cells
    profiles: Profiles
    sigma: float
    clock: DriveClock
    stages: int
    prior: RatePrior = field(default_factory=RatePrior)
    start: Literal["boundary", "anywhere"] = "boundary"
    initial_sigma: float = 0.0
    history: list[_Stage] = field(default_factory=list)
    nodes: list[_Node] = field(default_factory=list)
    #: The normal the nodes were placed on: spin mean and sd, speed mean and sd.
    placed: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        p = self.prior
        #: The log evidence of the drives before the last, on the nodes it found.
        self._before = 0.0
        self._place(p.spin_mean, p.spin, p.speed_mean, p.speed)

    def _clock(self, speed: float) -> DriveClock:
        return self.clock if speed == 0 else replace(self.clock, speed=self.clock.speed
                                                     * (1 + speed))

    def _start(self) -> SlipBelief | None:
        if self.start == "anywhere":
            return None
        return SlipBelief(joint_prior(uniform_prior(self.cells), self.sigma, self.stages,
                                      initial=self.initial_sigma), fresh=True)

    def _place(self, m1: float, s1: float, m2: float, s2: float, dense: int = 1,
               speed_dense: int = 1, fine: int = 0) -> None:
        """Put the nodes on N(m1, s1^2) x N(m2, s2^2) and replay every stage for each.

        ``dense`` (``speed_dense``) times the prior's spin (speed) nodes: where the nodes
        lie too far apart for a drive's duration to fall near any of them.
        """
        self.placed = (m1, s1, m2, s2)
        self._rules = [rule(n if s > 0 else 1) for n, s in
                       ((self.prior.spin_nodes * dense, s1),
                        (self.prior.speed_nodes * speed_dense, s2))]
        self._fine_n = fine if s1 > 0 else 0
        if self._fine_n:
            self._rules[0] = even(fine)
        # One prior for every node: until their headings part (the first turn), nodes of
        # one speed hold one belief, and a stage steps it once (:meth:`_step`).
        start = self._start()
        self.nodes = [_Node(m1 + math.sqrt(2) * s1 * z1, m2 + math.sqrt(2) * s2 * z2, start)
                      for z1 in self._rules[0][0] for z2 in self._rules[1][0]]
        for st in self.history:
            self._step(self.nodes, st)

    def _step(self, nodes: list[_Node], st: _Stage) -> NDArray[np.float64]:
        """Drive the nodes' robots through a stage; return each duration's model density.

        The nodes that head alike (the speed nodes of one spin rate; before the first turn,
        every node) are stepped together (:func:`~blindloc.belief.slips.slip_steps`),
        their drives traced once.
        """
        f = np.zeros(len(nodes))
        groups: dict[float, list[int]] = {}
        landed: dict[float, SlipBelief] = {}
        for k, node in enumerate(nodes):
            if node.loglik == -math.inf:
                continue
            heading = st.heading + node.spin * st.turned
            if node.belief is None:
                if heading not in landed:
                    landed[heading] = SlipBelief(anywhere_belief(
                        self.cells, heading, self.sigma, self.initial_sigma, self.stages),
                        fresh=True)
                node.belief = landed[heading]
                f[k] = math.nan
            else:
                groups.setdefault(heading, []).append(k)
        # The nodes keep their beliefs alive until the stage is done: their ids are keys.
        spread: dict[int, tuple[NDArray[np.float64], int]] = {}
        for heading, ks in groups.items():
            beliefs = [b for b in (nodes[k].belief for k in ks) if b is not None]
            stepped = slip_steps(beliefs, self.profiles, self.cells, heading, self.sigma,
                                 st.seconds, [self._clock(nodes[k].speed) for k in ks],
                                 spread=spread)
            for k, out in zip(ks, stepped, strict=True):
                nodes[k].loglik += math.log(out.likelihood) if out.likelihood > 0 else -math.inf
                nodes[k].belief = out.belief
                f[k] = out.evidence
        return f

    def _log_weights(self) -> NDArray[np.float64]:
        """Each node's log of quadrature weight times prior over placement times likelihood.

        Their sum (exponentiated) is the quadrature's estimate of the evidence of every
        duration so far, so the ratio of two sums is the evidence of the drives between.
        """
        m1, s1, m2, s2 = self.placed
        log = []
        n2 = len(self._rules[1][0])
        for i in range(len(self._rules[0][0])):
            for j in range(n2):
                node = self.nodes[i * n2 + j]
                w = math.log(self._rules[0][1][i]) + math.log(self._rules[1][1][j])
                w += log_ratio(node.spin, self.prior.spin_mean, self.prior.spin, m1, s1)
                w += log_ratio(node.speed, self.prior.speed_mean, self.prior.speed, m2, s2)
                log.append(w + node.loglik)
        return np.asarray(log, dtype=np.float64)

    def _log_evidence(self) -> float:
        a = self._log_weights()
        top = float(a.max())
        return top + math.log(float(np.exp(a - top).sum())) if np.isfinite(top) else -math.inf

    def weights(self) -> NDArray[np.float64]:
        """Each node's posterior weight (they sum to 1)."""
        a = self._log_weights()
        a = np.exp(a - a.max()) if np.isfinite(a.max()) else np.ones_like(a)
        return np.asarray(a / a.sum(), dtype=np.float64)

    def update(self, heading: float, turned: float, seconds: float) -> float:
        """Take a drive (its commanded heading, the commanded turns so far, its duration).

        Returns the duration's density under the mixture, per second, outliers left out
        (NaN for the first drive from anywhere). The nodes are then placed anew where the
        posterior has moved, and the density is the ratio of the evidence over the new
        nodes to that over the old: a duration that only rates between the old nodes
        explain is explained.
        """
        w_before = self.weights()
        for wi, node in zip(w_before, self.nodes, strict=True):
            # A node this far behind the best cannot come back: it is no longer driven.
            if wi < PRUNE:
                node.loglik = -math.inf
        before = self._before = self._log_evidence()
        spin_before, _ = self.estimate()
        st = _Stage(heading, turned, seconds)
        self.history.append(st)
        f = self._step(self.nodes, st)
        if np.isnan(f).any():
            return math.nan
        evidence = float(np.dot(w_before, f))
        c = self.clock
        after = -math.inf
        if self._unresolved(st, evidence * c.horizon < 1):
            # The drive's likelihood over the spin rate may be a peak between the nodes:
            # judged on nodes as fine as the turn asks.
            self._fine(st, spin_before)
        if self._fine_n:
            after = self._log_evidence()
            self._coarsen(after)
        if not self._fine_n and self._replace():
            after = max(after, self._log_evidence())
        if after > -math.inf:
            ratio = math.exp(min(after - before, 700.0))
            evidence = max(evidence, (ratio - c.outlier / c.horizon) / (1 - c.outlier))
        return evidence

    def _unresolved(self, st: _Stage, unexplained: bool) -> bool:
        """Whether the spin nodes lie too far apart to judge the last drive.

        Adjacent nodes head the drive ``spacing * turned`` apart; where that exceeds twice
        the heading error's spread, a posterior peak can fall between them. It matters when
        no node explains the drive, or when the drive moved the posterior.
        """
        m1, s1, _, _ = self.placed
        spins = sorted({n.spin for n in self.nodes})
        if s1 == 0 or len(spins) < 2:
            return False
        spacing = (spins[-1] - spins[0]) / (len(spins) - 1)
        if spacing * abs(st.turned) <= 2 * self._spread():
            return False
        (n1, d1), _ = self.estimate()
        return unexplained or _moved(m1, s1, n1, d1)

    def _spread(self) -> float:
        """Return the heading error's std. dev. after the stages so far, the rates left out."""
        return math.sqrt(self.initial_sigma ** 2 + len(self.history) * self.sigma ** 2)

    def _fine(self, st: _Stage, spin: tuple[float, float]) -> None:
        """Place the spin nodes on a grid fine enough for the last drive's turn.

        Equally spaced over the spin's posterior before the drive (``spin``, a normal,
        +- 4 sd), so that adjacent rates head the drive at most twice the heading error's
        spread apart (at most ``FINE`` of them), every node replayed exactly: a posterior
        peak as narrow as the heading error allows falls on a node, where the usual nodes
        could miss it and close in on a spurious one.
        """
        m0, s0 = spin
        h = 2 * self._spread() / abs(st.turned)
        n = max(int(min(8 * s0 / h, FINE - 1)) // 2 * 2 + 1, 2 * self.prior.spin_nodes + 1)
        _, _, m2, s2 = self.placed
        self._place(m0, s0, m2, s2, fine=n)

    def _coarsen(self, fine: float) -> bool:
        """Go back from fine spin nodes to the usual ones where they give the same evidence.

        The usual nodes lie on a normal fitted to the fine ones; a posterior that is no
        normal (a peak over a floor: the robots a drive explains, and those it does not)
        is kept on the fine nodes, whose log evidence is ``fine``. Returns whether it went.
        """
        kept = (self.nodes, self._rules, self.placed, self._fine_n)
        s1, s2 = self.placed[1], self.placed[3]
        (n1, d1), (n2, d2) = self.estimate()
        self._place(n1, min(max(d1, 1e-4), s1), n2, min(max(d2, s2 / 2, 1e-4), 2 * s2))
        if self._log_evidence() >= fine - math.log(COARSE):
            return True
        self.nodes, self._rules, self.placed, self._fine_n = kept
        return False

    def _replace(self) -> bool:
        """Place the nodes anew while the posterior has moved; return whether they moved."""
        # Zooms: each narrows or widens the nodes at most twofold, so that a posterior
        # narrower than the nodes' spacing is closed in on, never jumped past.
        for zoom in range(ZOOMS):
            m1, s1, m2, s2 = self.placed
            (n1, d1), (n2, d2) = self.estimate()
            moved = any(s > 0 and _moved(mo, s, m, d)
                        for m, mo, s, d in ((n1, m1, s1, d1), (n2, m2, s2, d2)))
            if not moved:
                return zoom > 0
            self._place(n1, min(max(d1, s1 / 2, 1e-4), 2 * s1), n2,
                        min(max(d2, s2 / 2, 1e-4), 2 * s2))
        return True

    def reconsider(self) -> float:
        """Place the nodes on the prior again, ``DENSE`` times as dense, and close in anew.

        A second opinion before a robot says lost: nodes that closed in on one mode of a
        posterior of two (a position traded against a rate) have lost the other for good,
        and the evidence they give is too low. Returns the last drive's log evidence,
        outliers in: that of every drive over that of the drives before it, each on nodes
        placed so, the latter at least as high as the nodes before the drive found.
        """
        if self.prior.spin == 0 and self.prior.speed == 0:
            raise InputError("rates known exactly have nothing to reconsider")
        last = self.history.pop()
        before = max(self._settle(), self._before)
        self.history.append(last)
        return self._settle() - before

    def _settle(self) -> float:
        """Place the nodes on the prior, denser, close in on the posterior; its log evidence."""
        p = self.prior
        self._place(p.spin_mean, p.spin, p.speed_mean, p.speed, dense=DENSE, speed_dense=DENSE)
        (n1, d1), (n2, d2) = self.estimate()
        self._place(n1, min(max(d1, p.spin / DENSE, 1e-4), p.spin), n2,
                    min(max(d2, p.speed / DENSE, 1e-4), p.speed))
        self._replace()
        return self._log_evidence()

    def estimate(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Return the posterior mean and std. dev. of the spin-rate and speed biases."""
        w = self.weights()
        out = []
        for values in ([n.spin for n in self.nodes], [n.speed for n in self.nodes]):
            v = np.asarray(values)
            mean = float(np.dot(w, v))
            out.append((mean, math.sqrt(max(float(np.dot(w, (v - mean) ** 2)), 0.0))))
        return out[0], out[1]

    def marginal(self) -> NDArray[np.float64]:
        """P(cell), the nodes' beliefs weighted; along the walls before the first drive."""
        w = self.weights()
        out = np.zeros(len(self.cells))
        for wi, node in zip(w, self.nodes, strict=True):
            out += wi * (uniform_prior(self.cells) if node.belief is None
                         else node.belief.marginal())
        return out

    def heading_error(self, turned: float) -> tuple[float, float]:
        """Return the mean and variance of the robot's heading error now, radians.

        Over every node: its accumulated error plus its spin bias times ``turned``, the
        commanded turns so far.
        """
        w = self.weights()
        mean = second = 0.0
        for wi, node in zip(w, self.nodes, strict=True):
            if node.belief is None or wi == 0:
                continue
            for share, part in node.belief.parts():
                per_bin = share * part.mass.sum(axis=0)
                e = part.errors() + node.spin * turned
                mean += wi * float(np.dot(per_bin, e))
                second += wi * float(np.dot(per_bin, e * e))
        return mean, max(second - mean * mean, 0.0)

    def spreads(self, sigma: float, floor: float) -> Mixture:
        """Every node's mass after the next heading error, for :meth:`Mixture.at`.

        Masses below ``floor`` times the largest are dropped: they cannot change a score.
        The lookahead plans on the robots the last drive explained (each node's ``held``).
        """
        w = self.weights()
        parts = []
        # Nodes of one speed hold one belief until their first turn: diffused once.
        known: dict[int, tuple[NDArray[np.float64], int]] = {}
        for wi, node in zip(w, self.nodes, strict=True):
            if wi < 1e-9 or node.belief is None:
                continue
            held = node.belief.held
            if id(held) not in known:
                known[id(held)] = diffuse(held, sigma)
            spread, first = known[id(held)]
            parts.append((float(wi), spread * wi, first, node.spin, held.rows))
        if not parts:
            raise InputError("no node of the rates holds a belief yet")
        top = max(float(p[1].max()) for p in parts)
        parts = [(wi, np.where(s >= floor * top, s, 0.0), f, b, r) for wi, s, f, b, r in parts]
        ref = next(n.belief.held for n in self.nodes if n.belief is not None)
        (_, _), (ms, ds) = self.estimate()
        clock = replace(self._clock(ms), speed_sigma=min(math.hypot(self.clock.speed_sigma,
                                                                     ds), 0.5))
        return Mixture(parts, ref.width, ref.centre, len(self.cells), clock)


def _moved(placed: float, spread: float, mean: float, sd: float) -> bool:
    """Whether a posterior (mean, sd) has left the normal its nodes were placed on."""
    return abs(mean - placed) > 0.5 * spread or not 0.5 * spread < sd < 2 * spread
