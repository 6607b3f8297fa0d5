"""The closed loop: headings chosen from the belief the clock has sharpened."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import blindloc as bl
from blindloc._clock_kernels import timed_beliefs
from blindloc.belief.clock import DriveClock
from blindloc.belief.joint import joint_prior
from blindloc.belief.rays import _ring_neighbours, ray_targets
from blindloc.cli import main
from blindloc.errors import InputError
from blindloc.planning.online import (
    OnlineOutcome,
    Policy,
    RatePrior,
    RobotErrors,
    choose,
    lookahead,
    outcomes,
    simulate_online,
)

MAPS = Path(__file__).resolve().parent.parent / "maps"


def test_the_closed_loop_localizes_the_office_in_a_fraction_of_the_open_loop_stages() -> None:
    # The default open-loop plan needs 26 stages here (45 at delta 0.01); timed drives and
    # a heading chosen per stage need a handful, and the robots are where they believe.
    # Three robots (a few seconds of lookahead each) show the stages, not the success rate:
    # 3 of 3 is what a policy that localizes 70% of robots gets a third of the time. The
    # rate is bounded on the lab below, on 20 robots (docs/results.md: 383 of 383, seed 11).
    world = bl.load(MAPS / "office.yaml", cache=False)
    rows: list[tuple[int, dict[str, float | int]]] = []
    out = simulate_online(world.physics, world.cells, world.profiles, 0.01,
                          DriveClock(speed_sigma=0.03), Policy(delta=0.01), trials=3, seed=2,
                          log=lambda r, row: rows.append((r, row)))
    assert out.localized.all() and out.success.all()
    assert np.median(out.stages) <= 8
    # The log: every stage of every robot, its peak rising to 1 - delta at the last.
    assert len(rows) == int(out.stages.sum())
    last = [row for r, row in rows if row["stage"] == out.stages[r]]
    assert all(float(row["peak"]) >= 0.99 for row in last)
    # Its thinking: a lookahead before every drive but the first (the run's shared first
    # heading), and an update after every drive, each CPU seconds of its own.
    np.testing.assert_array_equal(out.decisions, out.stages - 1)
    assert (out.thinking > 0).all()
    assert out.decision_seconds == pytest.approx(out.thinking[:, 0].sum()
                                                 / (out.stages - 1).sum())


#: Robots for a closed loop's success on the lab. The command passes a policy when at least
#: 1 - delta = 95% of them stand where they believe, 19 of 20: a policy that localizes 70%
#: does so with probability 0.008, one that localizes 97% (the peak score's rate over 100
#: robots) with probability 0.88.
LAB_ROBOTS = 20


@pytest.fixture(scope="module")
def lab_plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    plan = tmp_path_factory.mktemp("online") / "lab.json"
    assert main(["plan", str(MAPS / "lab.yaml"), "-o", str(plan), "-q", "--verify", "0"]) == 0
    return plan


def test_simulate_online_reports_stages_beside_the_plans(capsys: pytest.CaptureFixture[str],
                                                         lab_plan: Path) -> None:
    # Robots that know their rates (the self-calibrating loop: tests/test_selfcal.py).
    code = main(["simulate", str(lab_plan), "--map", str(MAPS / "lab.yaml"), "--online",
                 "--trials", str(LAB_ROBOTS), "--json", "--spin-prior", "0",
                 "--speed-prior", "0"])
    report = json.loads(capsys.readouterr()[0])
    assert code == 0 and report["passed"]
    assert report["trials"] == LAB_ROBOTS and report["open_loop_stages"] == 6
    assert report["stages_median"] < report["open_loop_stages"]
    assert report["delta"] == 0.05 and report["success"] >= 0.95
    code = main(["simulate", str(lab_plan), "--map", str(MAPS / "lab.yaml"), "--online",
                 "--sweep"])
    assert code == 1 and "--online chooses its own headings" in capsys.readouterr()[1]


def test_bad_policies_are_refused() -> None:
    with pytest.raises(InputError, match="delta"):
        Policy(delta=0)
    with pytest.raises(InputError, match="peak, entropy or reach"):
        Policy(score="mean")  # type: ignore[arg-type]


def test_the_lookahead_predicts_beliefs_and_the_drive_that_localizes() -> None:
    # A robot known to be on one cell, an exact clock: every sampled duration leaves a
    # belief (each column sums to 1) on the cell the ray from its midpoint reaches, or
    # beside it for robots off the midpoint that land past its ends.
    world = bl.load(MAPS / "lab.yaml", cache=False)
    cells, profiles = world.cells, world.profiles
    mass = np.zeros(len(cells))
    mass[40] = 1.0
    belief = joint_prior(mass, 1e-4, 4)
    spread, errors = lookahead(belief, 1e-4)
    clock = DriveClock(speed_sigma=0.0, latency_sigma=0.0, resolution=0.0, outlier=0.0)
    rng = np.random.default_rng(3)
    prev, nxt = _ring_neighbours(cells)
    # Off the walls' directions: a drive along its own wall splits at any sigma.
    for u in np.linspace(-np.pi, np.pi, 16, endpoint=False) + 0.1:
        post = outcomes(spread, errors, belief.width, float(u), profiles, cells, clock, 8, rng)
        assert post is not None
        np.testing.assert_allclose(post.sum(axis=0), 1.0)
        target, _ = ray_targets(profiles, cells, np.array([40]), np.array([u]))
        where = 40 if target[0] < 0 else int(target[0])
        near = [where, int(prev[where]), int(nxt[where])]
        assert (post[near].sum(axis=0) > 0.99).all()
        assert post[where].sum() > post[near[1:]].sum()
    # A robot on cell 40 or cell 90: the drives that tell the two apart localize often,
    # those into either wall leave the peak at one half. The chosen heading's expected score,
    # estimated afresh on other durations, is the best's within the sampling noise (3 sigma)
    # of choose's 32 durations per heading and of these 256. (From the uniform prior every
    # first drive scores about the same, 0.12 to 0.15 of 2: the first duration says little,
    # so no tolerance there tells a wrong choice from a right one.)
    mass = np.zeros(len(cells))
    mass[[40, 90]] = 0.5
    belief = joint_prior(mass, 0.01, 4)
    policy = Policy(headings=8, samples=32)
    u = choose(belief, profiles, cells, 0.01, DriveClock(), policy, np.random.default_rng(4))
    spread, errors = lookahead(belief, 0.01)
    mean, var = {}, {}
    for c in range(policy.headings):
        v = 2 * np.pi * c / policy.headings - np.pi
        post = outcomes(spread, errors, belief.width, v, profiles, cells, DriveClock(), 256,
                        np.random.default_rng(5))
        assert post is not None
        top = post.max(axis=0)
        score = (top >= policy.localized_at) + top
        mean[v], var[v] = float(score.mean()), float(score.var())
    best = max(mean, key=mean.__getitem__)

    def noise(v: float) -> float:
        return 3 * math.sqrt((var[v] + var[best]) * (1 / policy.samples + 1 / 256))

    assert mean[best] - mean[u] <= noise(u)
    # The tolerance is tight enough to refuse a wrong choice: the worst heading's.
    worst = min(mean, key=mean.__getitem__)
    assert mean[best] - mean[worst] > noise(worst)


def test_simulate_online_takes_the_lookahead_score(capsys: pytest.CaptureFixture[str],
                                                   lab_plan: Path) -> None:
    # The peak score is an option, not the default: 8 robots show that it is the one used
    # and that it localizes; LAB_ROBOTS bound the default's rate above.
    code = main(["simulate", str(lab_plan), "--map", str(MAPS / "lab.yaml"), "--online",
                 "--lookahead", "peak", "--trials", "8", "--json", "-q",
                 "--spin-prior", "0", "--speed-prior", "0"])
    report = json.loads(capsys.readouterr()[0])
    assert code == (0 if report["passed"] else 3) and report["lookahead"] == "peak"
    assert report["trials"] == 8 and report["success"] >= 7 / 8
    for args, message in ((["--online", "--lookahead", "mean"], "--lookahead must be reach"),
                          (["--lookahead", "peak"], "it needs --online")):
        code = main(["simulate", str(lab_plan), "--map", str(MAPS / "lab.yaml"), *args])
        err = capsys.readouterr()[1]
        assert code == 1 and message in err and "Traceback" not in err


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 40), st.integers(1, 12), st.sampled_from([0.0, 0.01, 0.2]),
       st.integers(0, 2**32 - 1))
def test_the_compiled_outcome_beliefs_are_the_dense_formula(groups: int, samples: int,
                                                           outlier: float, seed: int) -> None:
    # The lookahead's kernel against the formula written out: every group's rough duration
    # density at every sampled duration, outliers added, summed per cell and normalized.
    rng = np.random.default_rng(seed)
    clock = DriveClock(speed_sigma=float(rng.uniform(0, 0.1)), outlier=outlier)
    cells = 6
    target = np.sort(rng.integers(0, cells, groups))
    weight = rng.random(groups)
    dist, within = rng.uniform(0, 8, groups), rng.uniform(0, 0.05, groups)
    seconds = clock.sample(rng.uniform(0, 8, samples), rng)
    mean, var = clock.rough(dist, within)
    normal = np.exp(-0.5 * (seconds[None, :] - mean[:, None]) ** 2 / var[:, None]) / \
        np.sqrt(2 * math.pi * var[:, None])
    dense = weight[:, None] * ((1 - outlier) * normal + outlier / clock.horizon)
    want = np.zeros((cells, samples))
    np.add.at(want, target, dense)
    total = want.sum(axis=0)
    want = np.where(total > 0, want / np.where(total > 0, total, 1.0), 0.0)
    got = timed_beliefs(target, weight, mean, var, seconds, outlier, clock.horizon, cells,
                        40.0 if outlier > 0 else math.inf)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


#: A robot's heading error bins (radians) and its spread, 0.03 rad, for the calibrating drives.
BINS = np.arange(-40, 41) * 0.005
SPREAD = np.exp(-0.5 * (BINS / 0.03) ** 2) / np.exp(-0.5 * (BINS / 0.03) ** 2).sum()


def _telling(world: bl.World, k: int) -> float:
    """The calibrating drive of a robot sure of cell ``k``, three spin rates 0.06 rad apart."""
    from blindloc.planning import lookahead as la

    mass = np.zeros((len(world.cells), len(BINS)))
    mass[k] = SPREAD

    def groups(u: float) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
        return [(1 / 3, b, mass, BINS + 20 * b) for b in (-0.003, 0.0, 0.003)]

    return la.choose_telling(groups, 0.005, world.profiles, world.cells, DriveClock(),
                             Policy(), np.random.default_rng(1))


@pytest.mark.parametrize("at", [(2.62, 0.17), (0.17, 3.38)])
def test_a_calibrating_drive_leaves_the_wall_it_stands_on(at: tuple[float, float], lab: bl.World,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    # A robot sure of its cell on a wall, its heading spread 0.03 rad, three spin rates 0.06
    # rad of heading apart: the most telling drive grazes its own wall, half of it ending
    # at once, half running along: whether it leaves at all is what the cells model worst.
    from blindloc.planning import lookahead as la

    cells, profiles = lab.cells, lab.profiles
    k = int(np.argmin(np.hypot(*(cells.mid - np.array(at)).T)))

    def short_share() -> float:
        u = _telling(lab, k)
        d = ray_targets(profiles, cells, np.full(len(BINS), k), u + BINS)[1]
        return float(SPREAD[d < la.SHORT].sum())

    assert short_share() <= la.SHORT_SHARE
    monkeypatch.setattr(la, "SHORT_SHARE", 1.0)
    assert short_share() > 0.3


@pytest.mark.parametrize("at", [(0.41, 0.17), (4.83, 0.51), (4.49, 0.17)])
def test_a_calibrating_drive_keeps_the_robot_sure_of_its_place_where_one_can(
        at: tuple[float, float], lab: bl.World) -> None:
    # Near a corner, the drive that tells the rates apart best lands the robot along a wall,
    # spread over several cells by its heading spread: it must localize again, and can be
    # wrong where it was right (two of 600 robots of issue 27). Among the drives that leave
    # the wall, one into the corner keeps it sure: the physics lands them all together.
    from blindloc.planning import lookahead as la
    from blindloc.sim.simulate import Simulator

    cells = lab.cells
    k = int(np.argmin(np.hypot(*(cells.mid - np.array(at)).T)))
    mass = np.zeros((len(cells), len(BINS)))
    mass[k] = SPREAD

    def keeps(u: float) -> float:
        return la.kept(mass, BINS, u, 0.005, lab.profiles, cells, DriveClock(), Policy(),
                       np.random.default_rng(2), 0.99)

    def groups(u: float) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
        return [(1 / 3, b, mass, BINS + 20 * b) for b in (-0.003, 0.0, 0.003)]

    telling = _telling(lab, k)
    u = la.choose_telling(groups, 0.005, lab.profiles, cells, DriveClock(), Policy(),
                          np.random.default_rng(1), keeps)
    assert keeps(telling) < 0.5 <= keeps(u)
    sim = Simulator(lab.physics)
    q0, edge = sim.locate((float(cells.mid[k][0]), float(cells.mid[k][1])))
    q = np.repeat(q0[None, :], len(BINS), axis=0)
    sim.drive(q, np.full(len(BINS), edge), u + BINS)
    held = SPREAD > 1e-3 * SPREAD.max()
    assert np.ptp(q[held], axis=0).max() <= 2 * cells.epsilon
    assert np.hypot(*(q[held] - q0).T).min() >= la.SHORT


@pytest.mark.parametrize("corner", [(0.17, 0.17), (0.17, 3.43), (3.93, 3.43), (2.27, 4.03),
                                    (1.63, 0.17), (4.83, 2.43)])
def test_a_calibrating_drive_leaves_a_corner_even_from_its_vertex(
        corner: tuple[float, float], lab: bl.World) -> None:
    # A robot pushed into a concave corner stands at its vertex, not at its cell's
    # midpoint: a drive that leaves the corner from the midpoint but meets the other wall
    # within 0.1 m of the vertex ends at once for the robot. The physics, driven from the
    # vertex, judges the calibrating drive chosen for the corner's cell.
    from blindloc.planning import lookahead as la
    from blindloc.sim.simulate import Simulator

    world = lab
    ends = np.concatenate([world.cells.start, world.cells.end])
    j = int(np.argmin(np.hypot(*(ends - np.array(corner)).T)))
    k, vertex = j % len(world.cells), ends[j]
    assert np.hypot(*(vertex - np.array(corner))) < 0.01
    u = _telling(world, k)
    sim = Simulator(world.physics)
    q0, edge = sim.locate((float(vertex[0]), float(vertex[1])))
    q = np.repeat(q0[None, :], len(BINS), axis=0)
    sim.drive(q, np.full(len(BINS), edge), u + BINS)
    assert float(SPREAD[np.hypot(*(q - q0).T) < la.SHORT].sum()) <= la.SHORT_SHARE


def _concave_ends(world: bl.World) -> list[tuple[int, int, np.ndarray]]:
    """Each cell at a concave corner of C, the cell beside it along its wall, and the vertex."""
    cells = world.cells
    prev, nxt = _ring_neighbours(cells)
    out = []
    for k in range(len(cells)):
        j = int(nxt[k])
        a, b = cells.end[k] - cells.start[k], cells.end[j] - cells.start[j]
        # The free space lies left of the cells' direction: a left turn is concave.
        if math.atan2(a[0] * b[1] - a[1] * b[0], float(a @ b)) > 0.2:
            out += [(k, int(prev[k]), cells.end[k]), (j, int(nxt[j]), cells.end[k])]
    return out


def test_a_drive_that_tells_apart_leaves_a_corner_even_from_its_vertex(
        lab: bl.World, monkeypatch: pytest.MonkeyPatch) -> None:
    # A robot almost sure of a corner's cell, the rest on the cell beside it along the
    # wall, its peak stalled: the drive that best tells the two apart, chosen from the
    # cells' midpoints, may leave from there yet meet the other wall at once from the
    # vertex, where robots pushed into the corner stand. The physics, driven from the
    # vertex, judges it: no more than SHORT_SHARE of the robots stay where the model moves
    # their mass away.
    from blindloc.planning import lookahead as la
    from blindloc.sim.simulate import Simulator

    cells, profiles = lab.cells, lab.profiles
    sim = Simulator(lab.physics)

    def stranded(k: int, j: int, vertex: np.ndarray) -> float:
        mass = np.zeros((len(cells), len(BINS)))
        mass[k], mass[j] = 0.92 * SPREAD, 0.08 * SPREAD
        u = la.choose_from(lambda u: (mass, BINS), 0.005, profiles, cells, DriveClock(),
                           Policy(), np.random.default_rng(1), identify=True)
        q0, edge = sim.locate((float(vertex[0]), float(vertex[1])))
        q = np.repeat(q0[None, :], len(BINS), axis=0)
        sim.drive(q, np.full(len(BINS), edge), u + BINS)
        leaves = ray_targets(profiles, cells, np.full(len(BINS), k), u + BINS)[1] >= la.SHORT
        return float(SPREAD[leaves & (np.hypot(*(q - q0).T) < la.SHORT)].sum())

    ends = _concave_ends(lab)
    assert len(ends) >= 12
    assert max(stranded(*e) for e in ends) <= la.SHORT_SHARE
    monkeypatch.setattr(la, "SHORT_SHARE", 1.0)
    assert sum(stranded(*e) > 0.3 for e in ends) >= 3


def test_the_robots_numbers_do_not_depend_on_how_many_processes_run_them(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Each robot draws from streams of its own: two processes, or one, or a Dask cluster
    # of two workers give every robot the same run (errors drawn per robot, its spin rate
    # learned, a start anywhere).
    from distributed import Client, LocalCluster

    w = bl.load(MAPS / "lab.yaml")
    w.visibility()
    errors = RobotErrors(start="anywhere", bias=(-0.05, 0.05), speed_bias=(-0.05, 0.05))

    def run(**how: object) -> OnlineOutcome:
        return simulate_online(w.physics, w.cells, w.profiles, 0.01, DriveClock(),
                               Policy(delta=0.05, max_stages=6), 2, 5, errors=errors,
                               rates=RatePrior(spin=0.05, speed=0.05), **how)  # type: ignore[arg-type]

    one = run(jobs=1)
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        others = [run(jobs=2), run(scheduler=client)]
    for other in others:
        for name in ("stages", "localized", "success", "final", "spin", "speed", "lost"):
            np.testing.assert_array_equal(getattr(one, name), getattr(other, name),
                                          err_msg=name)
    # The robots are not copies of one another.
    assert len({tuple(f) for f in one.final}) == 2
    # A scheduler that does not answer is an error that says where it was looked for.
    import blindloc.planning.cluster as cluster_module

    monkeypatch.setattr(cluster_module, "CONNECT_SECONDS", 1)
    with pytest.raises(InputError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        run(scheduler="tcp://127.0.0.1:9")


def test_a_scheduler_is_for_the_closed_loop(capsys: pytest.CaptureFixture[str],
                                            lab_plan: Path) -> None:
    for args, message in ((["--scheduler", "tcp://h:8786"], "--scheduler only with --online"),
                          (["--online", "--jobs", "-1"], "--jobs must be >= 0")):
        code = main(["simulate", str(lab_plan), "--map", str(MAPS / "lab.yaml"), *args])
        err = capsys.readouterr()[1]
        assert code == 1 and message in err and "Traceback" not in err


def test_the_first_heading_comes_from_the_cache_the_second_time(
        capsys: pytest.CaptureFixture[str], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    import blindloc.world.firsts as firsts

    args = ["simulate", str(MAPS / "lab.yaml"), "--online", "--trials", "2", "--json",
            "--spin-prior", "0.05", "--speed-prior", "0", "--max-stages", "2",
            "--cache-dir", str(tmp_path), "-q"]
    computed: list[float] = []
    choose = firsts.choose_first

    def counted(*a, **k):  # type: ignore[no-untyped-def]
        computed.append(choose(*a, **k))
        return computed[-1]

    monkeypatch.setattr(firsts, "choose_first", counted)
    main(args)
    fresh = capsys.readouterr()[0]
    main(args)
    again = capsys.readouterr()[0]
    assert len(computed) == 1 and fresh == again
    # Another seed is another choice: its own entry.
    main([*args, "--seed", "2"])
    assert len(computed) == 2
