"""The clock's outlier as a state: one unexplained drive forgiven, not two in a row."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

import blindloc as bl
from blindloc.belief.cell import nearest_cell, uniform_prior
from blindloc.belief.clock import DriveClock, diffuse, timed_step
from blindloc.belief.joint import JointBelief, joint_prior
from blindloc.belief.rays import pieces
from blindloc.belief.slips import SlipBelief, slip_steps
from blindloc.sim.simulate import Simulator

MAPS = Path(__file__).resolve().parent.parent / "maps"
SIGMA = 0.01


def _moves(part: JointBelief, w: bl.World, heading: float, t: float, clock: DriveClock
           ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """One part's drive over the whole grid: timed (times the density), untimed, evidence."""
    spread, first = diffuse(part, SIGMA)
    dense = np.zeros((len(w.cells), part.bins))
    rows = np.arange(len(w.cells)) if part.rows is None else part.rows
    dense[rows, first:first + spread.shape[1]] = spread
    errors = (np.arange(part.bins) - part.centre) * part.width
    p = pieces(dense, heading + errors, part.width, w.profiles, w.cells)
    f = clock.density(t, p.distance, p.within)
    timed, untimed = np.zeros_like(dense), np.zeros_like(dense)
    np.add.at(timed, (p.target, p.column), p.weight * f)
    np.add.at(untimed, (p.target, p.column), p.weight)
    return timed, untimed, float(np.dot(p.weight, f))


def _literal(s: SlipBelief, w: bl.World, heading: float, t: float, clock: DriveClock
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    """The hidden Markov model's step, written out: held and slipped over the whole grid."""
    o, floor, phi = clock.outlier, clock.outlier / clock.horizon, s.share
    th, uh, eh = _moves(s.held, w, heading, t, clock)
    held, slipped, evidence = (1 - o) * (1 - phi) * th, floor * (1 - phi) * uh, (1 - phi) * eh
    if s.slipped is not None and phi > 0:
        ts, _, es = _moves(s.slipped, w, heading, t, clock)
        held, evidence = held + phi * ts, evidence + phi * es
    return held, slipped, evidence, float(held.sum() + slipped.sum())


def _dense(b: JointBelief | None, cells: int) -> NDArray[np.float64]:
    if b is None:
        return np.zeros((cells, 0))
    out = np.zeros((cells, b.bins))
    out[np.arange(cells) if b.rows is None else b.rows, b.first:b.first + b.mass.shape[1]] = b.mass
    return out


def _timed_drives(w: bl.World, headings: list[float], seed: int
                  ) -> tuple[list[tuple[float, float]], int]:
    """A robot of known rates driven through ``headings``: (heading, seconds), its last cell."""
    rng = np.random.default_rng(seed)
    sim, clock = Simulator(w.physics), DriveClock()
    q, edge = sim.uniform_starts(1, rng)
    out = []
    for u in headings:
        before = q.copy()
        sim.drive(q, edge, np.array([u + SIGMA * rng.standard_normal()]))
        out.append((u, float(clock.sample(np.array([float(np.hypot(*(q - before)[0]))]),
                                          rng)[0])))
    return out, nearest_cell(w.cells, (float(q[0, 0]), float(q[0, 1])))[0]


def test_slip_steps_are_the_hidden_markov_model_written_out(lab: bl.World) -> None:
    # Robots of three speeds, two of them holding one belief, through drives long, short
    # and into their own wall; the literal step traces each part alone over the whole grid.
    drives, _ = _timed_drives(lab, [1.2, -2.0, 2.6, -0.4, 0.3, 2.0], seed=8)
    clocks = [DriveClock(speed=0.2 * (1 + s)) for s in (-0.08, 0.0, 0.0, 0.06)]
    start = SlipBelief(joint_prior(uniform_prior(lab.cells), SIGMA, 40))
    beliefs = [start] * 4
    n = len(lab.cells)
    for u, t in drives:
        got = slip_steps(beliefs, lab.profiles, lab.cells, u, SIGMA, t, clocks)
        for s, c, g in zip(beliefs, clocks, got, strict=True):
            held, slipped, evidence, total = _literal(s, lab, u, t, c)
            assert g.evidence == pytest.approx(evidence, rel=1e-9, abs=1e-300)
            assert g.likelihood == pytest.approx(total, rel=1e-9)
            assert g.belief.share == pytest.approx(slipped.sum() / total, rel=1e-9)
            assert np.allclose(_dense(g.belief.held, n), held / held.sum(), rtol=1e-8,
                               atol=1e-15)
            assert np.allclose(_dense(g.belief.slipped, n), slipped / slipped.sum(),
                               rtol=1e-8, atol=1e-15)
            assert g.belief.marginal().sum() == pytest.approx(1.0)
        assert got[1] is got[2]               # one belief and one clock: stepped once
        beliefs = [g.belief for g in got]
    assert 0 < beliefs[1].share < 0.05


def test_a_fresh_belief_keeps_no_slipped_part_from_its_first_drive(lab: bl.World) -> None:
    # The prior's first timed drive: held as the model written out, nothing slipped; the
    # drive after it slips as any other. A duration nothing explains slips even so.
    (u1, t1), (u2, t2) = _timed_drives(lab, [1.2, -2.0], seed=4)[0]
    clock = DriveClock()
    prior = joint_prior(uniform_prior(lab.cells), SIGMA, 40)
    first = slip_steps([SlipBelief(prior, fresh=True)], lab.profiles, lab.cells, u1, SIGMA,
                       t1, [clock])[0]
    held, _, evidence, _ = _literal(SlipBelief(prior), lab, u1, t1, clock)
    assert first.belief.slipped is None and first.belief.share == 0
    assert first.likelihood == pytest.approx(held.sum(), rel=1e-9)
    assert first.evidence == pytest.approx(evidence, rel=1e-9)
    assert np.allclose(_dense(first.belief.held, len(lab.cells)), held / held.sum(),
                       rtol=1e-8, atol=1e-15)
    second = slip_steps([first.belief], lab.profiles, lab.cells, u2, SIGMA, t2, [clock])[0]
    assert 0 < second.belief.share < 0.05
    never = slip_steps([SlipBelief(prior, fresh=True)], lab.profiles, lab.cells, u1, SIGMA,
                       500.0, [clock])[0]
    assert never.evidence == 0 and never.belief.share == 1
    assert never.likelihood == pytest.approx(clock.outlier / clock.horizon)


def _ray(w: bl.World, cell: int, heading: float) -> tuple[int, float]:
    """The midpoint ray of ``cell`` at ``heading``: the cell it reaches and its length."""
    one = np.zeros((len(w.cells), 1))
    one[cell] = 1.0
    p = pieces(one, np.array([heading]), 1e-6, w.profiles, w.cells, spill=False)
    k = int(np.argmax(p.weight))
    return int(p.target[k]), float(p.distance[k])


def _apart(w: bl.World) -> tuple[int, int, float, float, int, int, int, int]:
    """Cells A and B and two headings whose drives from them end far apart, timed apart."""
    n = len(w.cells)
    for u1 in np.linspace(-3, 3, 7):
        for u2 in np.linspace(-2.9, 2.9, 7):
            for a in range(0, n, 7):
                a1, da1 = _ray(w, a, u1)
                a2, da2 = _ray(w, a1, u2)
                for b in range(3, n, 11):
                    b1, db1 = _ray(w, b, u1)
                    b2, db2 = _ray(w, b1, u2)
                    if (min(da1, db1, da2, db2) > 0.3 and abs(da1 - db1) > 0.5
                            and abs(da2 - db2) > 0.5 and min(abs(a2 - b2), n - abs(a2 - b2)) > 5
                            and min(abs(a1 - b1), n - abs(a1 - b1)) > 5):
                        return a, b, float(u1), float(u2), b1, a2, b2, int(round(db1 * 100))
    raise AssertionError("no such cells on the lab")


def test_one_unexplained_drive_is_forgiven_and_two_in_a_row_are_not(lab: bl.World) -> None:
    # Half the mass on cell A, half on B. The first drive lasts as B's does: A lives on
    # as slipped. If the second lasts as A's continuation, A is found again; if it lasts
    # as B's, A is contradicted twice in a row and ends, where the floor under every ray
    # keeps it at (o / H)^2.
    a, b, u1, u2, b1, a2, b2, _ = _apart(lab)
    # A clock sharp enough that half a metre is many of its std. devs.
    clock = DriveClock(speed_sigma=0.005)
    p = np.zeros(len(lab.cells))
    p[[a, b]] = 0.5
    start = SlipBelief(joint_prior(p, 1e-4, 40))

    def seconds(cell: int, u: float) -> float:
        return _ray(lab, cell, u)[1] / clock.speed + clock.latency + clock.resolution / 2

    a1 = _ray(lab, a, u1)[0]
    first = slip_steps([start], lab.profiles, lab.cells, u1, 1e-4, seconds(b, u1), [clock])[0]
    assert 0 < first.belief.share < 1e-2
    assert first.belief.held.marginal()[a1] == 0 and first.belief.slipped is not None
    assert first.belief.slipped.marginal()[a1] > 0.3
    near = slice(a2 - 2, a2 + 3)

    def floored(second: float) -> NDArray[np.float64]:
        floor = joint_prior(p, 1e-4, 40)
        for u, t in ((u1, seconds(b, u1)), (u2, second)):
            floor = timed_step(floor, lab.profiles, lab.cells, u, 1e-4, t, clock)[0]
        return floor.marginal()

    # Found again: A explained once and contradicted once, B the other way round. To first
    # order in o the floor says the same.
    found = slip_steps([first.belief], lab.profiles, lab.cells, u2, 1e-4, seconds(a1, u2),
                       [clock])[0].belief.marginal()[near].sum()
    assert 0.2 < found < 0.8
    assert found == pytest.approx(floored(seconds(a1, u2))[near].sum(), abs=0.02)
    ended = slip_steps([first.belief], lab.profiles, lab.cells, u2, 1e-4, seconds(b1, u2),
                       [clock])[0].belief.marginal()
    assert ended[near].sum() == 0.0 and ended[b2 - 2:b2 + 3].sum() > 0.99
    assert floored(seconds(b1, u2))[near].sum() > 1e-9
