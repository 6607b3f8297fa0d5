"""The closed loop out of the box: it learns its spin rate and speed, and knows when it is lost."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from numpy.typing import NDArray

import blindloc as bl
from blindloc.belief.cell import uniform_prior
from blindloc.belief.clock import DriveClock, timed_step, timed_steps
from blindloc.belief.joint import joint_prior
from blindloc.belief.slips import SlipBelief, slip_steps
from blindloc.cli import main
from blindloc.errors import InputError
from blindloc.planning import wrap
from blindloc.planning.online import Policy, RatePrior, RobotErrors, simulate_online
from blindloc.planning.pose import pose_message
from blindloc.planning.rates import Rates
from blindloc.robot import oi
from blindloc.robot.emulator import Emulator, Pose, PtyServer
from blindloc.sim.simulate import Simulator
from tests.test_robot import FakeClock, virtual_link

MAPS = Path(__file__).resolve().parent.parent / "maps"
SIGMA = 0.01


def _drives(w: bl.World, spin: float, headings: list[float], seed: int,
            extra: tuple[int, ...] = ()) -> list[tuple[float, float, float]]:
    """A robot of spin bias ``spin`` driven through ``headings``: (heading, turns, seconds).

    ``extra[k]`` full turns are added to the k-th turn (as a calibrating robot spins).
    """
    rng = np.random.default_rng(seed)
    sim, clock = Simulator(w.physics), DriveClock()
    q, edge = sim.uniform_starts(1, rng)
    facing = theta = turned = 0.0
    out = []
    for k, u in enumerate(headings):
        turn = wrap(u - facing) + 2 * math.pi * (extra[k] if k < len(extra) else 0)
        turned += turn
        theta += (1 + spin) * turn + SIGMA * float(rng.standard_normal())
        facing = u
        before = q.copy()
        sim.drive(q, edge, np.array([theta]))
        t = float(clock.sample(np.array([float(np.hypot(*(q - before)[0]))]), rng)[0])
        out.append((u, turned, t))
    return out


def test_the_rates_mixture_agrees_with_a_dense_grid_of_spin_rates(lab: bl.World) -> None:
    # The reference: 81 robots of spin biases 0.5% apart, each its own joint belief stepped
    # through the same drives, weighted by prior times the likelihood of every duration.
    # The quadrature's 5 nodes, placed anew as the posterior moves, must give its mean and
    # spread, and the same belief over cells.
    clock = DriveClock()
    drives = _drives(lab, 0.07, [1.2, -2.0, 2.6, -0.4, 1.9], seed=3)
    rates = Rates(lab.cells, lab.profiles, SIGMA, clock, 40, RatePrior(spin=0.1, speed=0.0))
    for u, turned, t in drives:
        rates.update(u, turned, t)
    (mean, sd), (speed, speed_sd) = rates.estimate()
    grid = np.linspace(-0.2, 0.2, 81)
    log = np.zeros(len(grid))
    cells = np.zeros((len(grid), len(lab.cells)))
    for i, b in enumerate(grid):
        belief = SlipBelief(joint_prior(uniform_prior(lab.cells), SIGMA, 40), fresh=True)
        for u, turned, t in drives:
            step = slip_steps([belief], lab.profiles, lab.cells, u + b * turned, SIGMA, t,
                              [clock])[0]
            log[i] += math.log(step.likelihood)
            belief = step.belief
        log[i] += -0.5 * (b / 0.1) ** 2
        cells[i] = belief.marginal()
    w = np.exp(log - log.max())
    w /= w.sum()
    ref_mean = float(w @ grid)
    ref_sd = math.sqrt(float(w @ (grid - ref_mean) ** 2))
    assert ref_sd < 0.02 and abs(ref_mean - 0.07) < 3 * ref_sd + 0.005   # the data tell it
    assert abs(mean - ref_mean) <= max(0.25 * ref_sd, 0.002)
    assert 0.6 * ref_sd <= sd <= 1.6 * ref_sd
    assert (speed, speed_sd) == (0.0, 0.0)
    assert 0.5 * np.abs(rates.marginal() - w @ cells).sum() < 0.05


@pytest.mark.parametrize("spill", [True, False])
def test_speed_nodes_stepped_together_are_each_stepped_alone(lab: bl.World, spill: bool) -> None:
    # The reference: timed_step per belief. Three robots of one spin rate and three speeds,
    # driven apart first so that their masses (and heading bins) differ, then stepped at
    # once through drives long, short and into their own wall.
    drives = _drives(lab, 0.03, [1.2, -2.0, 2.6, -0.4, 0.3], seed=8)
    clocks = [DriveClock(speed=0.2 * (1 + s)) for s in (-0.08, 0.0, 0.06)]
    alone = [joint_prior(uniform_prior(lab.cells), SIGMA, 40) for _ in clocks]
    together = list(alone)
    for u, turned, t in drives:
        heading = u + 0.03 * turned
        ref = [timed_step(b, lab.profiles, lab.cells, heading, SIGMA, t, c, spill)
               for b, c in zip(alone, clocks, strict=True)]
        got = timed_steps(together, lab.profiles, lab.cells, heading, SIGMA, t, clocks, spill)
        for (rb, rf), (gb, gf) in zip(ref, got, strict=True):
            assert gf == pytest.approx(rf, rel=1e-9, abs=1e-300)
            assert (gb.first, gb.mass.shape) == (rb.first, rb.mass.shape)
            assert np.allclose(gb.mass, rb.mass, rtol=1e-9, atol=1e-15)
        alone, together = [b for b, _ in ref], [b for b, _ in got]
    assert len({round(float(f), 6) for _, f in ref}) == 3   # the clocks told them apart


def test_robots_put_down_afresh_on_one_grid_are_stepped_as_each_on_its_own(
        lab: bl.World) -> None:
    # The kidnap watch's alternatives: put down before different stages, their initial
    # heading errors differ, and on one grid sized for the widest they drive together.
    # Each must move as it does alone on the grid its own error asks for.
    drives = _drives(lab, 0.0, [1.2, -2.0, 2.6], seed=5)
    initials = [SIGMA * math.sqrt(k) for k in (1, 4, 9)]
    widest = SIGMA * math.sqrt(40)
    alone = [joint_prior(uniform_prior(lab.cells), SIGMA, 40, initial=s) for s in initials]
    together = [joint_prior(uniform_prior(lab.cells), SIGMA, 40, initial=s,
                            grid_initial=widest) for s in initials]
    assert len({b.bins for b in alone}) == 3 and len({b.bins for b in together}) == 1
    for a, t in zip(alone, together, strict=True):
        assert np.array_equal(a.mass, t.mass) and np.allclose(a.errors(), t.errors())
    for u, _, t in drives:
        ref = [timed_step(b, lab.profiles, lab.cells, u, SIGMA, t, DriveClock())
               for b in alone]
        got = timed_steps(together, lab.profiles, lab.cells, u, SIGMA, t,
                          [DriveClock()] * 3)
        for (rb, rf), (gb, gf) in zip(ref, got, strict=True):
            assert gf == pytest.approx(rf, rel=1e-9, abs=1e-300)
            assert np.allclose(gb.marginal(), rb.marginal(), rtol=1e-9, atol=1e-15)
            assert np.allclose(gb.errors(), rb.errors())
        alone, together = [b for b, _ in ref], [b for b, _ in got]


def test_robots_that_share_a_belief_are_stepped_as_each_alone(lab: bl.World) -> None:
    # Rate nodes share one prior until they turn: one object held by several robots, some
    # of them with one clock, stepped at two headings with one cache of diffused masses.
    (u, turned, t), = _drives(lab, 0.0, [0.7], seed=3)
    moved, _ = timed_step(joint_prior(uniform_prior(lab.cells), SIGMA, 40), lab.profiles,
                          lab.cells, u, SIGMA, t, DriveClock())
    shared, other = joint_prior(uniform_prior(lab.cells), SIGMA, 40), moved
    clocks = [DriveClock(speed=0.2 * (1 + s)) for s in (-0.05, 0.0, -0.05, 0.04)]
    beliefs = [shared, shared, shared, other]
    spread: dict[int, tuple[NDArray[np.float64], int]] = {}
    for heading in (-2.4, 1.1):
        got = timed_steps(beliefs, lab.profiles, lab.cells, heading, SIGMA, 4.0, clocks,
                          spread=spread)
        for b, c, (gb, gf) in zip(beliefs, clocks, got, strict=True):
            rb, rf = timed_step(b, lab.profiles, lab.cells, heading, SIGMA, 4.0, c)
            assert gf == pytest.approx(rf, rel=1e-9, abs=1e-300)
            assert (gb.first, gb.mass.shape) == (rb.first, rb.mass.shape)
            assert np.allclose(gb.mass, rb.mass, rtol=1e-9, atol=1e-15)
        assert got[0] is got[2] and got[0][1] != got[1][1]
    assert set(spread) == {id(shared), id(other)}


def _grid_posterior(w: bl.World, drives: list[tuple[float, float, float]],
                    grid: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per spin bias of ``grid``: the log of prior times likelihood after each drive."""
    clock = DriveClock()
    log = np.zeros((len(drives) + 1, len(grid)))
    log[0] = -0.5 * (grid / 0.1) ** 2
    for i, b in enumerate(grid):
        belief = SlipBelief(joint_prior(uniform_prior(w.cells), SIGMA, 40), fresh=True)
        for k, (u, turned, t) in enumerate(drives):
            step = slip_steps([belief], w.profiles, w.cells, u + b * turned, SIGMA, t, [clock])[0]
            log[k + 1, i] = log[k, i] + math.log(step.likelihood)
            belief = step.belief
    return log, grid


def test_a_drive_after_many_full_turns_is_judged_as_a_dense_grid_judges_it(
        lab: bl.World) -> None:
    # A calibrating robot's last turn adds 8 full turns: the spin nodes then head its drive
    # a tenth of a radian apart. The reference, spin biases 0.0007 apart around the
    # posterior the first drives leave, gives the last drive's evidence and the posterior.
    clock = DriveClock()
    drives = _drives(lab, 0.07, [1.2, -2.0, 2.6, -0.4, 1.9, -2.8], seed=3,
                     extra=(0, 0, 0, 0, 0, 8))
    rates = Rates(lab.cells, lab.profiles, SIGMA, clock, 40, RatePrior(spin=0.1, speed=0.0))
    for u, turned, t in drives[:-1]:
        rates.update(u, turned, t)
    (m0, s0), _ = rates.estimate()
    evidence = rates.update(*drives[-1])
    (mean, sd), _ = rates.estimate()
    log, grid = _grid_posterior(lab, drives, np.linspace(m0 - 5 * s0, m0 + 5 * s0, 61))
    top = log.max(axis=1, keepdims=True)
    z = np.log(np.exp(log - top).sum(axis=1)) + top[:, 0]
    ref_evidence = (math.exp(z[-1] - z[-2]) - clock.outlier / clock.horizon) / \
        (1 - clock.outlier)
    wt = np.exp(log[-1] - log[-1].max())
    wt /= wt.sum()
    ref_mean = float(wt @ grid)
    ref_sd = math.sqrt(float(wt @ (grid - ref_mean) ** 2))
    assert ref_sd < 0.5 * s0      # the turns told the rate
    assert abs(mean - ref_mean) <= max(0.5 * ref_sd, 0.001)
    assert 0.5 * ref_sd <= sd <= 2 * ref_sd
    assert ref_evidence / 1.5 <= evidence <= 1.5 * ref_evidence


def test_an_uncalibrated_robot_localizes_where_it_believes_and_learns_its_rates(
        lab: bl.World) -> None:
    # A spin rate 7% fast and a speed off too, nothing calibrated: the robot stands where it
    # believes, and once localized it learns its spin rate to within 1% (and to within a
    # few of its own std. devs.), as a calibrate would. (About 1 robot in 200 says lost
    # instead, docs/results.md: this one, seed 3's first, localizes in 8 stages.)
    out = simulate_online(lab.physics, lab.cells, lab.profiles, SIGMA, DriveClock(),
                          Policy(delta=0.01), trials=1, seed=3,
                          errors=RobotErrors(bias=(-0.15, 0.15), speed_bias=(-0.1, 0.1)),
                          rates=RatePrior(0.1, 0.1))
    assert out.success.all() and out.spin[0, 0] > 0.065
    truth, mean, sd = out.spin[0]
    assert abs(mean - truth) <= min(4 * sd + 0.002, 0.01) and sd <= 0.003
    # Without self-calibration robots as far off are lost or sure and wrong (seed 5's two,
    # of spin rates 7% and 11% fast, whom the self-calibrating loop localizes).
    blind = simulate_online(lab.physics, lab.cells, lab.profiles, SIGMA, DriveClock(),
                            Policy(delta=0.01), trials=2, seed=5,
                            errors=RobotErrors(bias=(-0.15, 0.15), speed_bias=(-0.1, 0.1)))
    assert not blind.success.any()


def test_a_robot_with_no_latency_is_not_lost_under_the_uncalibrated_clock(lab: bl.World) -> None:
    # A robot that starts and stops at once, timed by a model that expects 0.1 s: its drives
    # into the wall it stands against last nothing. At the nominal profile's +- 0.05 s every
    # robot localizes where it believes; at +- 0.02 s the same robots say lost.
    errors = RobotErrors(latency=(0.0, 0.0))
    runs = {ls: simulate_online(lab.physics, lab.cells, lab.profiles, SIGMA,
                                DriveClock(latency_sigma=ls), Policy(delta=0.01), trials=10,
                                seed=3, errors=errors) for ls in (0.02, 0.05)}
    assert runs[0.05].success.all() and not runs[0.05].lost.any()
    assert runs[0.02].lost.sum() >= 2
    with pytest.raises(InputError, match="latency must be a range"):
        RobotErrors(latency=(0.2, 0.1))


def test_a_kidnapped_robot_says_lost_and_is_never_sure_and_wrong(lab: bl.World) -> None:
    policy = Policy(delta=0.01)
    kid = simulate_online(lab.physics, lab.cells, lab.profiles, SIGMA, DriveClock(), policy,
                          trials=6, seed=5, errors=RobotErrors(kidnap=2))
    # Carried 2 m after its second drive: the robots still going then (most) say lost, or
    # their belief still held where they were carried; none is sure and wrong.
    assert kid.kidnapped.sum() >= 5 and kid.wrong == 0 and kid.noticed == 1.0
    assert kid.lost.sum() >= 4
    # Put down again where it stands, it localizes afresh.
    again = simulate_online(lab.physics, lab.cells, lab.profiles, SIGMA, DriveClock(),
                            Policy(delta=0.01, on_lost="restart"), trials=4, seed=5,
                            errors=RobotErrors(kidnap=2))
    assert again.restarts.sum() >= 3 and not again.lost.any()
    assert again.success.mean() >= 0.75
    # That a robot left where it is never says lost: the latency test above, on 10 robots.


def test_the_pose_message_is_a_ros_pose_with_its_covariance(lab: bl.World) -> None:
    p = np.zeros(len(lab.cells))
    p[10], p[11] = 0.9, 0.1
    doc = yaml.safe_load(pose_message(p, lab.cells, 1.0, 0.02, 0.0004))
    assert doc["header"]["frame_id"] == "map"
    pos, q = doc["pose"]["pose"]["position"], doc["pose"]["pose"]["orientation"]
    mean = 0.9 * lab.cells.mid[10] + 0.1 * lab.cells.mid[11]
    assert (pos["x"], pos["y"]) == pytest.approx(tuple(mean), abs=1e-6)
    assert math.hypot(q["z"], q["w"]) == pytest.approx(1.0)
    assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(1.02)
    c = np.array(doc["pose"]["covariance"]).reshape(6, 6)
    assert np.allclose(c, c.T) and np.all(np.linalg.eigvalsh(c) >= -1e-12)
    assert c[5, 5] == pytest.approx(0.0004)
    # Along one cell alone: its length^2 / 12 in its direction, nothing across.
    one = np.zeros(len(lab.cells))
    one[10] = 1.0
    c1 = np.array(yaml.safe_load(pose_message(one, lab.cells, 0.0, 0.0, 0.0))["pose"]
                  ["covariance"]).reshape(6, 6)
    assert np.trace(c1[:2, :2]) == pytest.approx(lab.cells.length[10] ** 2 / 12, rel=1e-4)


def test_localize_on_the_emulator_with_a_9_percent_fast_spin_and_no_calibration(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, lab: bl.World,
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The robot out of the box: it spins 9% faster than nominal, its pace is off by 3%,
    # it starts and stops at once (emulate's default, which the nominal profile's assumed
    # 0.1 +- 0.05 s latency must survive: in a corner its drives last nothing;
    # tests/test_profile.py runs execute --online on a robot 0.05 s late),
    # and nobody calibrated it. blindloc localize needs only the map.
    clock = FakeClock()
    monkeypatch.setattr("blindloc.cli.closed.SystemClock", lambda: clock)
    emu = Emulator(lab.physics, Pose(1.0, 0.17, 0.0), oi.MODELS["create2"], sigma=0.01,
                   seed=6, rate_error=0.09, speed_sigma=0.03, latency=0.0,
                   latency_sigma=0.0, snap=lab.snap)
    server = PtyServer(emu, clock.now, 115200).start()
    virtual_link(clock, server, monkeypatch)
    log, pose, learnt = tmp_path / "run.jsonl", tmp_path / "pose.yaml", tmp_path / "robot.yaml"
    try:
        code = main(["localize", str(MAPS / "lab.yaml"), "--port", server.path, "--yes",
                     "--log", str(log), "--pose-out", str(pose), "--update-profile",
                     str(learnt)])
        server.settle()
    finally:
        server.close()
    err = capsys.readouterr()[1]
    assert code == 0, err
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert rows[0]["record"] == "assumed" and rows[-1]["record"] == "final"
    x, y = rows[-1]["point"]
    assert math.hypot(emu.pose.x - x, emu.pose.y - y) <= 2 * 0.05
    stages = [r for r in rows if "stage" in r and "record" not in r]
    b, db = stages[-1]["spin_bias"]
    # It calibrated its spin rate as it went: to within 1%, with full turns it logged.
    assert abs(b - 0.09) <= min(4 * db + 0.002, 0.01) and db < 0.005
    assert any(r["calibrating"] and abs(r["turn"]) > 2 * math.pi for r in stages)
    at = yaml.safe_load(pose.read_text())["pose"]["pose"]["position"]
    assert math.hypot(at["x"] - emu.pose.x, at["y"] - emu.pose.y) <= 2 * 0.05
    profile = yaml.safe_load(learnt.read_text())
    nominal = 2 * 0.2 / oi.MODELS["create2"].wheelbase
    assert profile["spin_rate"] == pytest.approx(nominal * (1 + b), rel=1e-5)
    # Its log feeds track --durations -: the records are skipped.
    assert all("drive_s" in r for r in stages)


def test_simulate_needs_no_plan_for_the_closed_loop(capsys: pytest.CaptureFixture[str],
                                                    tmp_path: Path) -> None:
    code = main(["simulate", str(MAPS / "lab.yaml"), "--online", "--trials", "4", "--json",
                 "--spin-prior", "0", "--speed-prior", "0", "--start", "anywhere",
                 "--initial-heading-sigma", "0.02", "--bias", "0.01", "--no-cache"])
    report = json.loads(capsys.readouterr()[0])
    assert report["open_loop_stages"] is None and report["start"] == "anywhere"
    assert report["bias"] == [0.01, 0.01] and report["trials"] == 4
    assert report["calibration_stages"] == 6
    assert code == (0 if report["passed"] else 3) and report["wrong"] == 0
    for args, message in ((["--bias", "-0.1,0.1"], "only with --online"),
                          (["--online", "--bias", "0.7"], "--bias must lie in -0.5..0.5"),
                          (["--online", "--on-lost", "panic"], "--on-lost must be stop"),
                          (["--online", "--calibration-stages", "31"],
                           "--calibration-stages must lie in 0..30")):
        code = main(["simulate", str(MAPS / "lab.yaml"), *args, "--trials", "2"])
        assert code == 1 and message in capsys.readouterr()[1]


def test_a_belief_is_not_sure_while_a_robot_put_down_afresh_explains_the_drives_better(
        lab: bl.World, monkeypatch: pytest.MonkeyPatch) -> None:
    from blindloc.planning.localizer import Localizer, _Alternative

    loc = Localizer(lab.cells, lab.profiles, 0.01, DriveClock(), Policy(delta=0.01),
                    np.random.default_rng(1))
    monkeypatch.setattr(Localizer, "peak", property(lambda self: (0, 0.999)))
    loc.stage, loc.explained = 3, [True, True, True]
    fresh = joint_prior(uniform_prior(lab.cells), 0.01, 5)
    # Behind, or not yet driven: sure. Ahead, even far short of the odds that say lost: not.
    loc.alternatives = [_Alternative(fresh, -0.5, 2), _Alternative(fresh, 3.0, 0)]
    assert loc.sure and loc.consistent
    loc.alternatives.append(_Alternative(fresh, 0.7, 1))
    assert not loc.sure and loc.consistent and not loc.localized


def test_robots_put_down_afresh_that_the_drives_cannot_rule_out_do_not_hold_the_stop_back(
        lab: bl.World, monkeypatch: pytest.MonkeyPatch) -> None:
    # Drives into a wall leave every robot put down afresh at odds of about a half (one on
    # any wall facing it stays too). Weighed in at their prior (1e-3 a stage) they hold
    # about 1e-3 of the handed-on belief, all of the margin: the stop judges the belief
    # the drives stepped, the alternatives by their odds.
    from blindloc.planning.localizer import Localizer, _Alternative

    loc = Localizer(lab.cells, lab.profiles, 0.01, DriveClock(), Policy(delta=0.01),
                    np.random.default_rng(1))
    own = np.full(len(lab.cells), 0.0005 / (len(lab.cells) - 1))
    own[7] = 0.9995
    monkeypatch.setattr(loc.rates, "marginal", lambda: own)
    loc.stage, loc.explained = 12, [True] * 12
    fresh = joint_prior(uniform_prior(lab.cells), 0.01, 5)
    loc.alternatives = [_Alternative(fresh, -0.7, 2), _Alternative(fresh, -0.7, 1)]
    assert loc.peak == (7, pytest.approx(0.9995))
    assert loc.marginal.max() < loc.policy.localized_at <= loc.peak[1]
    assert loc.sure and loc.localized
    # One of them ahead still holds it back.
    loc.alternatives[0].odds = 0.2
    assert not loc.sure


def test_rates_closed_in_on_the_wrong_mode_are_found_again_on_nodes_placed_anew(
        lab: bl.World) -> None:
    # Nodes that closed in on a spin bias of -0.15 (the robot's is 0.07) explain the drives
    # far worse than the prior does. Placed anew on the prior they find the dense grid's
    # posterior again, and the last drive's evidence the grid gives it.
    drives = _drives(lab, 0.07, [1.2, -2.0, 2.6, -0.4, 1.9], seed=3)
    rates = Rates(lab.cells, lab.profiles, SIGMA, DriveClock(), 40,
                  RatePrior(spin=0.1, speed=0.0))
    for u, turned, t in drives:
        rates.update(u, turned, t)
    rates._place(-0.15, 0.003, 0.0, 0.0)
    assert abs(rates.estimate()[0][0] + 0.15) < 0.01
    last = rates.reconsider()
    grid = np.linspace(-0.25, 0.25, 101)
    log, _ = _grid_posterior(lab, drives, grid)
    top = log.max(axis=1, keepdims=True)
    z = np.log(np.exp(log - top).sum(axis=1)) + top[:, 0]
    wt = np.exp(log[-1] - top[-1])
    wt /= wt.sum()
    ref_mean = float(wt @ grid)
    ref_sd = math.sqrt(float(wt @ (grid - ref_mean) ** 2))
    (mean, sd), _ = rates.estimate()
    assert abs(mean - ref_mean) <= max(0.25 * ref_sd, 0.002)
    assert 0.6 * ref_sd <= sd <= 1.6 * ref_sd
    assert last == pytest.approx(z[-1] - z[-2], abs=0.3)
    with pytest.raises(InputError, match="nothing to reconsider"):
        Rates(lab.cells, lab.profiles, SIGMA, DriveClock(), 40,
              RatePrior(spin=0.0, speed=0.0)).reconsider()


@pytest.mark.parametrize(("odds", "lost_at"), [
    ([0.8, 0.9, 0.7, 0.9], None),     # unexplained four times running, yet hardly
    ([0.3, 0.1, 0.2], 3),             # together a hundredth of random durations
    ([5.0, 0.05, 0.3, 0.5], 4),
    ([0.05, 100.0, 0.05], None),      # a drive the model explains well forgives
    ([0.005], 1)])
def test_a_run_of_drives_says_lost_when_their_odds_multiply_below_a_hundredth(
        lab: bl.World, monkeypatch: pytest.MonkeyPatch, odds: list[float],
        lost_at: int | None) -> None:
    from blindloc.planning.localizer import Localizer

    clock = DriveClock()
    loc = Localizer(lab.cells, lab.profiles, SIGMA, clock, Policy(delta=0.01),
                    np.random.default_rng(1))
    given = iter(odds)
    monkeypatch.setattr(loc.rates, "update", lambda u, t, s: next(given) / clock.horizon)
    monkeypatch.setattr(Localizer, "_drive_alternatives", lambda self, u, s: [])
    for _ in odds:
        loc.update(0.0, 1.0)
    assert loc.lost_at == lost_at
    assert loc.explained[-1] == (odds[-1] >= 1)


@pytest.mark.parametrize(("peaks", "stage", "stalled"), [
    ([0.30, 0.31, 0.3105], 5, True),       # grew by less than STALL in two stages
    ([0.30, 0.31, 0.33], 5, False),        # most of the mass elsewhere: growing is enough
    ([0.889, 0.891, 0.893], 10, True),     # corner pushes, a thousandth a stage
    ([0.90, 0.95, 0.98], 10, False),       # on its way to 0.99
    ([0.95, 0.96, 0.97], 28, True),        # on its way, but not in the 2 stages left
    ([0.95, 0.96, 0.97], 26, False)])
def test_a_peak_that_would_not_reach_the_goal_in_the_stages_left_has_stalled(
        lab: bl.World, peaks: list[float], stage: int, stalled: bool) -> None:
    # A stalled peak makes the next drive tell the hypotheses apart instead of growing
    # the peak: once one cell holds most of the mass, growth at a pace that cannot reach
    # 1 - delta in the stages left is no growth.
    from blindloc.planning.localizer import Localizer

    loc = Localizer(lab.cells, lab.profiles, SIGMA, DriveClock(),
                    Policy(delta=0.01, max_stages=30, margin=1.0), np.random.default_rng(1))
    loc.peaks, loc.stage = peaks, stage
    assert loc._stalled() is stalled
    # The goal is where the loop stops, 1 - margin * delta: 0.999 by default, which
    # 0.97 at 0.01 a stage does not reach in 4 stages.
    if peaks == [0.95, 0.96, 0.97] and stage == 26:
        loc.policy = Policy(delta=0.01, max_stages=30)
        assert loc._stalled()
