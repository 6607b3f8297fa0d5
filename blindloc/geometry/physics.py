"""The C-space simulated robots move in: the disk robot's own, not the model's.

The model's C (:func:`~blindloc.geometry.cspace.configuration_space`)
cuts every arc round a corner of
W into chords up to epsilon long; a disk robot among the real obstacles meets the arcs
themselves. The simulator, the plan's verification and the emulator use the same erosion
with chords of at most :data:`PHYSICS_ARC`, whatever epsilon.
"""

from __future__ import annotations

import math

from blindloc.geometry.cspace import MERGE_FRACTION, CSpace, configuration_space
from blindloc.geometry.maps import Map

#: Longest chord (metres) of an arc in the physics' C-space, the one simulated robots move
#: in: 64 chords to a quarter circle of a Roomba's 0.17 m, 12 um inside the true arc.
#: Halving it changes a shipped map's simulated success by at most the noise of the few
#: robots whose grazing drives it flips (docs/results.md, "The physics, not the model").
PHYSICS_ARC = 0.004


def physics_space(world: Map, region: tuple[float, float] | None = None,
                  arc: float = PHYSICS_ARC) -> CSpace:
    """Erode a map by its robot radius with fine arcs: the C-space simulated robots move in.

    Parameters
    ----------
    world : Map
        The workspace W.
    region : tuple of float, optional
        A point in the piece of free space to keep, as for :func:`configuration_space`.
    arc : float
        Longest arc chord, metres.

    Returns
    -------
    CSpace
        C with ``epsilon`` set to ``arc``.
    """
    return configuration_space(world, arc, region)


def boundary_gap(epsilon: float, r: float) -> float:
    """Bound how far the boundary of a C built at ``epsilon`` lies from the exact one, metres.

    Its arcs are chords up to epsilon long (each bulging by its sagitta), arcs shorter
    than epsilon / 2 become the mitre of their tangents, and edges shorter than
    ``MERGE_FRACTION * epsilon`` are merged away.
    """
    if r <= 0:
        return MERGE_FRACTION * epsilon + 1e-9
    half = min(epsilon / 2, r)
    sagitta = r - math.sqrt(r * r - half * half)
    mitre = r / math.cos(min(epsilon / (4 * r), math.pi / 4)) - r
    return max(sagitta, mitre) + MERGE_FRACTION * epsilon + 1e-9
