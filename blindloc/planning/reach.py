"""Reaching a goal anywhere: pushes into a corner, then drives the clock stops.

A drive to the bump ends only where drives funnel: corners and short walls. A goal in the
middle of a wall or of the room is reached from a point the robot knows well by drives the
clock stops (``Step.distance``). The only such points are the concave vertices of C: a robot
localized beside one is pushed into it, along each of its two walls toward the vertex, turned
:func:`tilt` away from the wall (a heading error must not point it into its own wall); each
push lands on the other wall ``tan(tilt)`` times as far from the vertex as it left. From the
vertex, ``n`` equal stopped drives go to the goal, or, for a goal on a wall, to a point
:data:`LIFT` off the wall, and a last drive to the bump puts the robot on the wall there. A
drive's speed error is its own, so n drives of D/n spread sqrt(n) times less than one of D;
each stage adds its heading error, so n has an optimum (:func:`best_endgame` tries
:data:`SEGMENTS`).

The prediction is a quadrature on the physics (:mod:`~blindloc.planning.quadrature`): the
endgame simulated from the model's belief, so it holds where the belief does; the pushes
make it hold at corners, where the cells model worst (issue 30): whatever the robots' places
along the corner's cells, the pushes gather them at the vertex.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import shapely
from numpy.typing import NDArray

from blindloc.belief.cell import nearest_cell
from blindloc.belief.joint import JointBelief
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.cspace import CSpace
from blindloc.geometry.maps import Map
from blindloc.geometry.physics import boundary_gap
from blindloc.planning.adjust import wrap
from blindloc.planning.quadrature import Robots, draw, play, score
from blindloc.planning.settings import Plan, Settings, Step, Verified
from blindloc.sim.simulate import Simulator, Stopping

#: Stopped drives per endgame tried (0: the goal is the corner itself).
SEGMENTS = (0, 1, 2, 3, 4, 6, 8, 12, 16)

#: Push pairs into the corner tried.
PUSHES = (1, 2)

#: A goal in the open is also reached by way of a wall square to it: the walls' FEET
#: nearest points within FOOT_REACH metres, WALL_SEGMENTS stopped drives to each, then
#: OUT_SEGMENTS out to the goal.
FEET = 2
FOOT_REACH = 1.5
WALL_SEGMENTS = (4, 6, 8, 12)
OUT_SEGMENTS = (1, 2)

#: A goal on a wall (this close to C's boundary, metres, below epsilon) is reached by a
#: last drive to the bump from LIFT metres off the wall, square to it.
LIFT = 0.2

#: Corners considered: the concave vertices of C, nearest the goal first, this many.
NEAREST = 8

#: A corner's turn must be at least this (radians): a straighter one funnels too little.
MIN_TURN = math.radians(20)


def reachable_goal(world: Map, cspace: CSpace, point: tuple[float, float],
                   warn: Callable[[str], None]) -> tuple[float, float]:
    """Return the goal the robot's centre can reach: ``point``, or the nearest point of C.

    A goal in the free space of W but closer than the robot's radius to a wall moves to
    C, and ``warn`` is told where.

    Raises
    ------
    InputError
        The point is not in the map's free space.
    """
    x, y = point
    if not world.polygon().covers(shapely.Point(x, y)):
        raise InputError(f"--goal {x:g},{y:g} lies inside an obstacle or outside the map "
                         f"{world.name!r}; a goal is a point of the free space")
    c = cspace.polygon()
    if c.covers(shapely.Point(x, y)):
        return point
    nx, ny = shapely.shortest_line(c, shapely.Point(x, y)).coords[0]
    warn(f"--goal {x:g},{y:g} is closer to a wall than the robot's radius: moved to "
         f"({nx:.3f}, {ny:.3f}), the nearest point its centre can reach")
    return float(nx), float(ny)


@dataclass(frozen=True)
class Corner:
    """A concave vertex of C: where pushes gather a robot."""

    point: tuple[float, float]
    #: Unit direction along the wall that arrives at the vertex, and the one that leaves it.
    into: tuple[float, float]
    out: tuple[float, float]
    #: The cells on those two walls that touch the vertex.
    cells: tuple[int, int]


@dataclass(frozen=True)
class Endgame:
    """The stages after localizing: pushes, stopped drives, and perhaps a drive to a wall.

    ``steps`` are (heading, distance or None); ``success`` the predicted share of robots
    within epsilon of the goal, ``reached`` per stage the share within epsilon of the point
    that stage aims at.
    """

    corner: Corner
    steps: tuple[tuple[float, float | None], ...]
    success: float
    reached: tuple[float, ...]


def corners(cspace: CSpace, cells: Cells) -> list[Corner]:
    """Return the concave vertices of C (free space on the left of every ring)."""
    out: list[Corner] = []
    first = 0
    for ring in cspace.rings:
        n = len(ring)
        for i in range(n):
            p, v, q = ring[i - 1], ring[i], ring[(i + 1) % n]
            a, b = v - p, q - v
            la, lb = math.hypot(*a), math.hypot(*b)
            turn = math.atan2(a[0] * b[1] - a[1] * b[0], float(a @ b))
            if turn < MIN_TURN or la == 0 or lb == 0:
                continue
            edge_in, edge_out = first + (i - 1) % n, first + i
            c_in = int(cells.edge_first[edge_in + 1] - 1)
            c_out = int(cells.edge_first[edge_out])
            out.append(Corner((float(v[0]), float(v[1])), (a[0] / la, a[1] / la),
                              (b[0] / lb, b[1] / lb), (c_in, c_out)))
        first += n
    return out


def tilt(error_sd: float) -> float:
    """Return how far a push turns from its wall: three heading errors, 0.1..0.35 rad."""
    return min(max(3 * error_sd, 0.1), 0.35)


def _pushes(c: Corner, turn: float, pairs: int) -> list[tuple[float, float | None]]:
    # Along the arriving wall toward the vertex, turned left (into the free space); along
    # the leaving wall back toward the vertex, turned right (into the free space too).
    first = math.atan2(c.into[1], c.into[0]) + turn
    second = math.atan2(-c.out[1], -c.out[0]) - turn
    return [(first, None), (second, None)] * pairs


def _approach(c: Corner, goal: tuple[float, float], cells: Cells, polygon: shapely.Geometry,
              error_sd: float) -> tuple[tuple[float, float], float | None] | None:
    """Return where the stopped drives aim and the last drive's heading (None: none).

    A goal within epsilon of a wall is reached by a drive to the bump square to the
    wall, from a point off it by at least LIFT and by enough that the drives there leave
    the wall at three heading errors' angle: then the heading error they share moves the
    point where the robot meets the wall only to second order (the drive out and the drive
    back turn together). None when the straight line from the corner to the aim leaves C.
    """
    if math.dist(goal, c.point) < cells.epsilon / 2:
        return c.point, None
    g = np.asarray(goal, dtype=np.float64)
    rel = g - cells.start
    e = cells.end - cells.start
    t = np.clip(np.einsum("ij,ij->i", rel, e) / np.maximum(cells.length, 1e-12) ** 2, 0, 1)
    foot = cells.start + t[:, None] * e
    gap = np.hypot(*(foot - g).T)
    k = int(np.argmin(gap))
    aim, last = goal, None
    if gap[k] < cells.epsilon:
        n = cells.normal[k]
        lift = max(LIFT, math.dist(c.point, goal) * math.tan(tilt(error_sd)))
        aim = (float(foot[k, 0] + lift * n[0]), float(foot[k, 1] + lift * n[1]))
        last = math.atan2(-n[1], -n[0])
        if not polygon.covers(shapely.Point(aim)):
            return None
    line = shapely.LineString([c.point, aim])
    if line.length > 1e-9 and not polygon.buffer(1e-7).covers(line):
        return None
    return aim, last


def _feet(goal: tuple[float, float], cells: Cells, polygon: shapely.Geometry
          ) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Return the walls' points square to the goal, nearest first: (foot, inward normal).

    At most :data:`FEET`, one per edge of C, within :data:`FOOT_REACH` of the goal, the
    line from each to the goal inside C.
    """
    g = np.asarray(goal, dtype=np.float64)
    e = cells.end - cells.start
    t = np.einsum("ij,ij->i", g - cells.start, e) / np.maximum(cells.length, 1e-12) ** 2
    foot = cells.start + t[:, None] * e
    gap = np.hypot(*(foot - g).T)
    out: list[tuple[tuple[float, float], tuple[float, float]]] = []
    seen: set[int] = set()
    for k in np.argsort(gap):
        if gap[k] > FOOT_REACH or len(out) == FEET:
            break
        if not 0 <= t[k] <= 1 or int(cells.edge[k]) in seen:
            continue
        if (g - foot[k]) @ cells.normal[k] <= 0:
            continue   # the goal lies behind this wall
        if not polygon.buffer(1e-7).covers(shapely.LineString([foot[k], g])):
            continue
        seen.add(int(cells.edge[k]))
        out.append(((float(foot[k, 0]), float(foot[k, 1])),
                    (float(cells.normal[k, 0]), float(cells.normal[k, 1]))))
    return out


def endgames(c: Corner, goal: tuple[float, float], cells: Cells, polygon: shapely.Geometry,
             error_sd: float) -> list[tuple[tuple[tuple[float, float | None], ...],
                                         list[tuple[float, float]]]]:
    """Return the endgames from a corner to the goal, each with the point every stage aims at.

    Straight to the goal (by way of a point off its wall, for a goal on a wall); and, for a
    goal in the open, by way of a wall square to it: to that wall's point as to a goal on
    it, then straight out. The last leg turns with the heading error the robot carries
    (across it, its length times that error); from a near wall it is short.
    """
    out = _legs(c, goal, goal, cells, polygon, error_sd, SEGMENTS, PUSHES)
    if nearest_cell(cells, goal)[1] < cells.epsilon:
        return out   # a goal on a wall: the drive to the bump is the way square to it
    for (fx, fy), (nx, ny) in _feet(goal, cells, polygon):
        out_leg = math.hypot(goal[0] - fx, goal[1] - fy)
        for steps, aims in _legs(c, (fx, fy), goal, cells, polygon, error_sd, WALL_SEGMENTS,
                                 PUSHES[-1:]):
            for m in OUT_SEGMENTS:
                out.append((steps + ((math.atan2(ny, nx), out_leg / m),) * m,
                            aims[:-1] + [(fx, fy)] + [
                                (fx + nx * out_leg * (j + 1) / m, fy + ny * out_leg * (j + 1) / m)
                                for j in range(m)]))
    return out


def _legs(c: Corner, to: tuple[float, float], goal: tuple[float, float], cells: Cells,
          polygon: shapely.Geometry, error_sd: float, segments: tuple[int, ...],
          pushes: tuple[int, ...]) -> list[tuple[tuple[tuple[float, float | None], ...],
                                                list[tuple[float, float]]]]:
    """Return the endgames from a corner to ``to``, each stage's aim, the last ``goal``."""
    way = _approach(c, to, cells, polygon, error_sd)
    if way is None:
        return []
    (ax, ay), last = way
    length = math.hypot(ax - c.point[0], ay - c.point[1])
    turn = tilt(error_sd)
    out = []
    for pairs in pushes:
        push = _pushes(c, turn, pairs)
        for n in segments:
            if n == 0 and not (last is None and length < cells.epsilon) or \
                    n > 0 and length < 1e-6:
                continue
            head = math.atan2(ay - c.point[1], ax - c.point[0])
            steps = push + ([(head, length / n)] * n if n else [])
            aims = [c.point] * len(push) + [
                (c.point[0] + (ax - c.point[0]) * (j + 1) / n,
                 c.point[1] + (ay - c.point[1]) * (j + 1) / n) for j in range(n)]
            if last is not None:
                steps.append((last, None))
                aims.append(to)
            aims[-1] = goal
            out.append((tuple(steps), aims))
    return out


def best_endgame(sim: Simulator, robots: Robots, corner: Corner, goal: tuple[float, float],
                 cells: Cells, polygon: shapely.Geometry, sigma: float, error_sd: float,
                 stopping: Stopping, seed: int, spin_sd: float = 0.0,
                 facing: float | None = None) -> Endgame | None:
    """Return the surest endgame from this corner for these robots (ties: fewer stages).

    ``spin_sd`` and ``facing`` as for :func:`play`.
    """
    best: Endgame | None = None
    for steps, aims in endgames(corner, goal, cells, polygon, error_sd):
        places = play(sim, robots, steps, sigma, stopping, seed, spin_sd, facing)
        reached = score(places, aims, cells.epsilon)
        # The last stage aims at the goal itself.
        success = reached[-1]
        if best is None or (success, -len(steps)) > (best.success, -len(best.steps)):
            best = Endgame(corner, steps, success, reached)
    return best


def error_sd(joint: JointBelief | None, sigma: float, stages: int) -> float:
    """Return the std. dev. of the robot's heading error: the joint belief's, else sqrt(k) sigma."""
    if joint is None:
        return sigma * math.sqrt(max(stages, 1))
    w = joint.mass.sum(axis=0)
    e = (joint.first + np.arange(len(w)) - joint.centre) * joint.width
    mean = float(w @ e) / float(w.sum())
    return math.sqrt(float(w @ (e - mean) ** 2) / float(w.sum()))


def plan_goal(cells: Cells, s: Settings, spaces: tuple[CSpace, CSpace],
              localize: Callable[[Settings], Plan],
              belief: Callable[[list[float]], tuple[NDArray[np.float64], JointBelief | None]],
              verify: Callable[..., Verified] | None = None,
              phase: Callable[[str], None] | None = None) -> Plan:
    """Plan to the goal ``s.goal``: localize beside the best corner, then its endgame.

    The corners nearest the goal are ranked by their endgame's success from a belief
    spread evenly over the corner's two cells with the heading error of a long plan
    (sqrt(max_steps) sigma); the robot is localized on the best one's cell (``localize``,
    the searches aimed at that cell), and the endgame is chosen again from the belief
    they leave (``belief(headings)``: its marginal and joint belief).

    Parameters
    ----------
    cells : Cells
        The model's cells.
    s : Settings
        With ``s.goal`` set.
    spaces : tuple of CSpace
        The model's C (its corners) and the physics' C (the quadrature's robots move in it).
    localize, belief : callable
        Plan with settings aimed at a cell; the belief after headings.
    verify : callable, optional
        ``verify(headings, point, distances)``: the physics' verdict on the whole plan.
    phase : callable, optional
        Told what is being done.

    Returns
    -------
    Plan
        Its ``point`` is the goal, its ``probability`` the endgame's predicted success.
    """
    assert s.goal is not None
    goal = s.goal
    model, physics = spaces
    sim = Simulator(physics, snap=boundary_gap(cells.epsilon, model.robot_radius))
    polygon = model.polygon()
    shapely.prepare(polygon)
    sd = error_sd(None, s.sigma, s.subplan_steps)
    ranked: list[tuple[float, int, int, Corner]] = []
    near = sorted(corners(model, cells), key=lambda c: math.dist(c.point, goal))[:NEAREST]
    if phase is not None:
        phase(f"the goal: endgames from the {len(near)} corners nearest it")
    for i, c in enumerate(near):
        p = np.zeros(len(cells))
        p[list(c.cells)] = 0.5
        e = best_endgame(sim, draw(sim, cells, p, None, sd, 1), c, goal, cells, polygon,
                         s.sigma, sd, s.stopping, 2, s.bias_sigma)
        if e is not None:
            ranked.append((e.success, -len(e.steps), -i, c))
    if not ranked:
        raise InputError(f"the goal {goal[0]:g},{goal[1]:g} is seen from no corner of the "
                         "free space: no drive reaches it")
    corner = max(ranked, key=lambda r: r[:3])[3]
    anchor = (float(cells.mid[corner.cells[1], 0]), float(cells.mid[corner.cells[1], 1]))
    if phase is not None:
        phase(f"the goal: localizing at the corner ({corner.point[0]:.2f}, "
              f"{corner.point[1]:.2f})")
    loc = localize(replace(s, goal=anchor))
    headings = [st.heading for st in loc.steps]
    p, joint = belief(headings)
    sd = error_sd(joint, s.sigma, len(headings))
    prev = s.initial_heading if not headings else headings[-1]
    e = best_endgame(sim, draw(sim, cells, p, joint, sd, 1), corner, goal, cells, polygon,
                     s.sigma, sd, s.stopping, 2, s.bias_sigma, prev)
    assert e is not None
    steps = list(loc.steps)
    for (u, d), peak_j in zip(e.steps, e.reached, strict=True):
        steps.append(Step(heading=u, turn=wrap(u - prev), entropy=loc.entropy, peak=peak_j,
                          cell=loc.cell, distance=d))
        prev = u
    made = Plan(settings=s, steps=tuple(steps), belief=loc.belief,
                cell=nearest_cell(cells, goal)[0], point=goal, segment=(goal, goal),
                probability=e.success, entropy=loc.entropy,
                localized=e.success >= 1 - s.delta, goal=goal)
    if verify is None:
        return made
    checked = verify([st.heading for st in steps], goal, [st.distance for st in steps])
    return replace(made, verified=checked,
                   localized=made.localized and checked.ci95[0] >= 1 - s.delta)
