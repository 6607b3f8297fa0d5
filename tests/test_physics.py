"""The simulator's geometry is the disk robot's, not the model's: fine arcs, spin-rate bias."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

import blindloc as bl
from blindloc.errors import InputError, MapError
from blindloc.geometry.cspace import CSpace, configuration_space
from blindloc.geometry.maps import Map, parse_map
from blindloc.geometry.physics import PHYSICS_ARC, boundary_gap, physics_space
from blindloc.robot import oi
from blindloc.robot.emulator import Emulator, Pose
from blindloc.sim.robustness import summarize, sweep, tolerance
from blindloc.sim.simulate import Outcome, Simulator, simulate, turns
from blindloc.world.terms import plan_terms, simulate_terms, verify_terms
from tests.reference import disk_contact
from tests.strategies import grid_rooms, map_text, star_rooms

CREATE2 = oi.MODELS["create2"]
MAPS = Path(__file__).resolve().parent.parent / "maps"
PILLAR = ("robot_radius: 0.17\nouter: [[0, 0], [6, 0], [6, 4], [0, 4]]\n"
          "holes: [[[2.5, 1.5], [2.5, 2.5], [3.5, 2.5], [3.5, 1.5]]]\n")


def walls(world: Map) -> np.ndarray:
    """W's boundary as segments, shape (S, 2, 2)."""
    rings = [world.outer, *world.holes]
    return np.concatenate([np.stack([r, np.roll(r, -1, axis=0)], axis=1) for r in rings])


def check_drives(world: Map, space: CSpace, starts: np.ndarray, headings: np.ndarray,
                 gap: float) -> np.ndarray:
    """Drive from interior starts; return how far each stop is outside the exact bracket."""
    r = world.robot_radius
    segs = walls(world)
    q = starts.copy()
    Simulator(space).drive(q, np.full(len(q), -1, dtype=np.int64), headings)
    went = np.hypot(*(q - starts).T)
    out = np.empty(len(q))
    for i, (p, h) in enumerate(zip(starts, headings, strict=True)):
        # The drive of a disk a little larger and a little smaller than the robot: C's
        # boundary lies within ``gap`` of the exact one, so the stop lies between them.
        near, far = disk_contact(p, float(h), segs, r + gap), disk_contact(p, float(h), segs,
                                                                           r - gap)
        out[i] = max(near - went[i], went[i] - far, 0.0)
    return out


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.filter_too_much])
@given(room=st.one_of(star_rooms(), grid_rooms()), radius=st.sampled_from([0.05, 0.12, 0.17]),
       seed=st.integers(0, 2**16))
def test_drives_stop_where_the_exact_disk_meets_a_wall(room: Polygon, radius: float,
                                                        seed: int) -> None:
    try:
        world = parse_map(map_text(room, radius), "random.yaml")
        space = physics_space(world)
    except MapError:
        assume(False)
        raise
    poly = world.polygon()
    # Starts well inside the robot's free space, so every drive is a real one.
    inner = poly.buffer(-(radius + 1e-3))
    assume(not inner.is_empty and inner.area > 0.05)
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = inner.bounds
    pts = np.column_stack([rng.uniform(x0, x1, 400), rng.uniform(y0, y1, 400)])
    pts = pts[shapely.contains_xy(inner, pts[:, 0], pts[:, 1])][:40]
    covered = shapely.intersection(shapely.Polygon(space.rings[0], space.rings[1:]), inner)
    assume(len(pts) and covered.area > 0.9 * inner.area)
    headings = rng.uniform(-math.pi, math.pi, len(pts))
    miss = check_drives(world, space, pts, headings, boundary_gap(PHYSICS_ARC, radius))
    assert miss.max() <= 1e-7


def test_the_models_chords_miss_the_arc_and_the_physics_does_not() -> None:
    # Drives aimed at the rounded corners of a square pillar: the model's chords (up to
    # epsilon = 0.05 long) stop robots millimetres from where a disk touches the corner.
    world = parse_map(PILLAR, "pillar.yaml")
    rng = np.random.default_rng(3)
    n = 200
    corner = np.array([3.5, 2.5])
    starts = np.column_stack([rng.uniform(4.5, 5.5, n), rng.uniform(3.0, 3.7, n)])
    aim = corner + rng.uniform(0.02, 0.17, (n, 1)) * np.array([1.0, 1.0]) / math.sqrt(2)
    headings = np.arctan2(*(aim - starts).T[::-1])
    gap = boundary_gap(PHYSICS_ARC, 0.17)
    fine = check_drives(world, physics_space(world), starts, headings, gap)
    coarse = check_drives(world, configuration_space(world, 0.05), starts, headings, gap)
    assert fine.max() <= 1e-7
    assert coarse.max() > 1e-3


def test_the_physics_does_not_depend_on_epsilon_and_converges() -> None:
    fine = bl.load(MAPS / "two-holes.yaml", epsilon=0.05, cache=False)
    coarse = bl.load(MAPS / "two-holes.yaml", epsilon=0.1, cache=False)
    assert all(np.array_equal(a, b) for a, b in zip(fine.physics.rings, coarse.physics.rings,
                                                       strict=True))
    made = fine.plan(verify=0)
    assert made.localized
    point = made.point
    headings = [s.heading for s in made.steps]
    finer = physics_space(fine.map, arc=PHYSICS_ARC / 2)
    a = simulate(fine.physics, headings, 0.01, point, 0.05, trials=20_000, seed=3)
    b = simulate(finer, headings, 0.01, point, 0.05, trials=20_000, seed=3)
    # Same seed, same draws: the difference is the geometry's alone.
    assert abs(a.success - b.success) <= 0.001


def test_a_point_on_the_models_chord_starts_on_the_physics_wall() -> None:
    w = parse_map(PILLAR, "pillar.yaml")
    model = configuration_space(w, 0.05)
    phys = physics_space(w)
    # The middle of a chord of the model's C round a corner: a hair outside the fine C.
    ring = model.rings[1]
    mids = (ring + np.roll(ring, -1, axis=0)) / 2
    vertex = mids[np.argmin(np.hypot(*(mids - [3.5 + 0.12, 2.5 + 0.12]).T))]
    assert not phys.polygon().covers(shapely.Point(vertex))
    gap = boundary_gap(0.05, 0.17)
    where, edge = Simulator(phys, snap=gap).locate((float(vertex[0]), float(vertex[1])))
    assert edge >= 0 and np.hypot(*(where - vertex)) <= gap
    with pytest.raises(InputError):
        Simulator(phys).locate((float(vertex[0]), float(vertex[1])))


def test_a_spin_rate_bias_turns_every_heading_by_its_share_of_the_turns() -> None:
    # No noise: each robot heads (1 + B) times the way round from heading 0, so a plan
    # of one drive north ends where a ray at (1 + B) pi / 2 meets the wall.
    square = parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\n", "square.yaml")
    space = physics_space(square)
    start = (2.0, 0.0)
    for bias in (-0.03, 0.0, 0.02):
        out = simulate(space, [math.pi / 2], 0.0, (2.0, 4.0), 0.05, trials=3, start=start,
                       bias=bias)
        u = (1 + bias) * math.pi / 2
        expect = np.array([2.0 + 4.0 / math.tan(u), 4.0])
        assert np.allclose(out.final, expect, atol=1e-9)
    # The turns a plan commands are the planner's own turn fields.
    lab = bl.load(MAPS / "lab.yaml", cache=False)
    made = lab.plan(verify=0, initial_heading=1.0)
    assert np.allclose(turns([s.heading for s in made.steps], 1.0),
                       [s.turn for s in made.steps])


def fake(success: float) -> Outcome:
    """An outcome with this success (what the robustness summary reads)."""
    none = np.zeros((0, 2))
    return Outcome(trials=100, seed=1, final=none, distance=np.zeros(0), success=success,
                   ci95=(success, success), stuck=np.zeros(0), paths=np.zeros((0, 1, 2)))


def test_the_robustness_summary_stops_at_the_first_failure_either_way() -> None:
    # Success falls with noise, and with the bias faster one way than the other; a
    # recovery past a failure (scale 3) does not count.
    table = {0.5: 0.99, 1.0: 0.97, 1.5: 0.93, 2.0: 0.85, 3.0: 0.95}
    bias = {-0.03: 0.97, -0.01: 0.96, 0.0: 0.97, 0.01: 0.95, 0.03: 0.7}

    def run(scale: float, b: float) -> Outcome:
        return fake(table[scale] if b == 0 else bias[b] if scale == 1 else 0.0)

    r = tolerance(run, 0.05, 100, 1)
    assert (r.threshold, r.noise_scale, r.bias) == (pytest.approx(0.9), 1.5, 0.01)
    assert dict(r.noise) == table and dict(r.bias_line) == bias
    grid = sweep(run, 100, 1)
    assert len(grid.success) == 5 and all(len(row) == 5 for row in grid.success)
    assert summarize(grid, 0.05) == r
    # Failing at once: no scale, no bias survives.
    none = tolerance(lambda s, b: fake(0.5), 0.05, 100, 1)
    assert none.noise_scale is None and none.bias is None


def test_the_emulator_turns_as_the_simulated_biased_robot_does() -> None:
    # The same robot in two implementations: the emulator spins (1 + B) times the nominal
    # rate for the nominal time; the simulator adds B times the turns so far.
    world = bl.load(MAPS / "lab.yaml", cache=False)
    made = world.plan(verify=0)
    headings, spins = [s.heading for s in made.steps], [s.turn for s in made.steps]
    for b in (0.0, 0.03):
        emu = Emulator(world.physics, Pose(1.0, 0.17, 0.0), CREATE2, rate_error=b,
                       snap=world.snap)
        rate = 2 * 0.2 / CREATE2.wheelbase   # nominal spin rate at 200 mm/s, rad/s
        for turn in spins:
            # Spin for the nominal time of the turn, then drive until the wall.
            emu.velocity, emu.since = 200, 0.0
            emu.radius = oi.SPIN_LEFT if turn > 0 else oi.SPIN_RIGHT
            emu.advance(abs(turn) / rate)
            emu.radius, emu.since = oi.STRAIGHT, 0.0
            emu.advance(60.0)
        out = simulate(world.physics, headings, 0.0, made.point, 0.05, trials=1,
                       start=(1.0, 0.17), bias=b, turned=spins, snap=world.snap)
        assert np.allclose(out.final[0], [emu.pose.x, emu.pose.y], atol=1e-9)


def test_a_verification_close_to_its_threshold_runs_on_until_its_interval_is_clear() -> None:
    world = bl.load(MAPS / "lab.yaml", cache=False)
    made = world.plan(verify=0)
    t = plan_terms(made)
    first = simulate_terms(world.physics, world.epsilon, world.snap, t, 2000, 1)
    # A threshold inside the first interval: more robots are needed to decide.
    close = 1 - (first.ci95[0] + first.success) / 2
    out = verify_terms(world.physics, world.epsilon, world.snap, t, 2000, 1, close)
    assert out.trials > 2000
    assert not out.ci95[0] < 1 - close <= out.success or out.trials == 2000 * 16
    # Clear either way: one run.
    for delta in (0.5, 1e-4):
        assert verify_terms(world.physics, world.epsilon, world.snap, t, 2000, 1,
                            delta).trials == 2000
