"""How much a plan tolerates: simulated success as the heading noise and the spin rate drift.

A plan is made for one heading error model: N(0, sigma^2) per stage, turns exactly as
commanded. A real robot's noise may be larger, and its spin rate off by a calibration
residual (each turn ``1 + bias`` times the commanded one). :func:`sweep` simulates a plan over
a grid of both; :func:`tolerance` sums it up as the largest noise scale and the largest bias
the plan survives.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from blindloc.errors import InputError
from blindloc.sim.pool import ordered
from blindloc.sim.simulate import Outcome

#: The sweep's multiples of the plan's sigma, and its spin-rate biases.
NOISE_SCALES = (0.5, 1.0, 1.5, 2.0, 3.0)
BIASES = (-0.03, -0.01, 0.0, 0.01, 0.03)

#: ``run(noise_scale, bias)``: the plan simulated under those conditions.
Trial = Callable[[float, float], Outcome]


@dataclass(frozen=True)
class Sweep:
    """Simulated success over a grid of noise scales and spin-rate biases.

    Attributes
    ----------
    noise_scales, biases : tuple of float
        The grid's rows (multiples of the plan's sigma) and columns (fractions).
    success : tuple of tuple of float
        ``success[i][j]`` at ``noise_scales[i]`` and ``biases[j]``.
    half_width : tuple of tuple of float
        Half the width of each success's 95% interval.
    trials, seed : int
        Simulated robots per point, and their seed (the same draws at every point).
    """

    noise_scales: tuple[float, ...]
    biases: tuple[float, ...]
    success: tuple[tuple[float, ...], ...]
    half_width: tuple[tuple[float, ...], ...]
    trials: int
    seed: int


@dataclass(frozen=True)
class Robustness:
    """The largest deviations from its error model a plan survives.

    Attributes
    ----------
    threshold : float
        The success a plan must keep: ``1 - 2 delta``.
    noise_scale : float or None
        The largest noise scale of :data:`NOISE_SCALES` up to which success stays at or
        above the threshold, at no bias (None: not even the smallest).
    bias : float or None
        The largest bias magnitude of :data:`BIASES` up to which success stays at or above
        the threshold at both signs, at the plan's own noise (None: not even at 0).
    noise : tuple of (float, float)
        (noise scale, success) at no bias.
    bias_line : tuple of (float, float)
        (bias, success) at the plan's own noise.
    trials, seed : int
        Simulated robots per point, and their seed.
    """

    threshold: float
    noise_scale: float | None
    bias: float | None
    noise: tuple[tuple[float, float], ...]
    bias_line: tuple[tuple[float, float], ...]
    trials: int
    seed: int


def sweep(run: Trial, trials: int, seed: int, noise_scales: Sequence[float] = NOISE_SCALES,
          biases: Sequence[float] = BIASES,
          progress: Callable[[int, int], None] | None = None, jobs: int = 1) -> Sweep:
    """Simulate a plan at every noise scale and bias of a grid.

    Parameters
    ----------
    run : callable
        ``run(noise_scale, bias)`` simulates the plan (``trials`` robots, ``seed``).
    trials, seed : int
        What ``run`` uses, recorded in the result.
    noise_scales, biases : sequence of float
        The grid.
    progress : callable, optional
        ``progress(points_done, points)`` after each grid point.
    jobs : int
        Worker processes for the grid points (0: the machine's cores); ``run`` must draw
        from its own seed, so the grid is the same whatever ``jobs``.

    Returns
    -------
    Sweep
        The success and its interval at every point.
    """
    if not noise_scales or not biases:
        raise InputError("a sweep needs at least one noise scale and one bias")
    points = [(scale, bias) for scale in noise_scales for bias in biases]

    def point(at: tuple[float, float]) -> tuple[float, float]:
        out = run(*at)
        return out.success, out.half_width

    def done(i: int) -> None:
        if progress is not None:
            progress(i + 1, len(points))

    found = ordered(point, points, jobs, done)
    n = len(biases)
    rows = [tuple(s for s, _ in found[i:i + n]) for i in range(0, len(found), n)]
    widths = [tuple(w for _, w in found[i:i + n]) for i in range(0, len(found), n)]
    return Sweep(tuple(noise_scales), tuple(biases), tuple(rows), tuple(widths), trials, seed)


def tolerance(run: Trial, delta: float, trials: int, seed: int,
              noise_scales: Sequence[float] = NOISE_SCALES,
              biases: Sequence[float] = BIASES) -> Robustness:
    """Find the largest noise scale and spin-rate bias at which a plan keeps ``1 - 2 delta``.

    Only the grid's two lines through the plan's own conditions are simulated: the noise
    scales at no bias and the biases at noise scale 1 (one simulation each, the point the
    lines share once).

    Parameters
    ----------
    run : callable
        ``run(noise_scale, bias)`` simulates the plan.
    delta : float
        The plan's delta.
    trials, seed : int
        What ``run`` uses, recorded in the result.
    noise_scales, biases : sequence of float
        The grid (ascending scales; biases symmetric about 0, 0 included).

    Returns
    -------
    Robustness
        The summary, with the two lines' success.
    """
    memo: dict[tuple[float, float], float] = {}

    def success(scale: float, bias: float) -> float:
        if (scale, bias) not in memo:
            memo[(scale, bias)] = run(scale, bias).success
        return memo[(scale, bias)]

    noise = tuple((s, success(s, 0.0)) for s in sorted(noise_scales))
    line = tuple((b, success(1.0, b)) for b in sorted(biases))
    return _summary(noise, line, delta, trials, seed)


def summarize(grid: Sweep, delta: float) -> Robustness:
    """Sum a sweep up as :func:`tolerance` does (its grid must hold scale 1 and bias 0)."""
    if 1.0 not in grid.noise_scales or 0.0 not in grid.biases:
        raise InputError("a robustness summary needs the noise scale 1 and the bias 0")
    column = grid.biases.index(0.0)
    row = grid.success[grid.noise_scales.index(1.0)]
    noise = tuple(sorted((s, r[column]) for s, r in zip(grid.noise_scales, grid.success,
                                                        strict=True)))
    line = tuple(sorted(zip(grid.biases, row, strict=True)))
    return _summary(noise, line, delta, grid.trials, grid.seed)


def _summary(noise: tuple[tuple[float, float], ...], line: tuple[tuple[float, float], ...],
             delta: float, trials: int, seed: int) -> Robustness:
    threshold = 1 - 2 * delta
    survived = None
    for s, p in noise:
        if p < threshold:
            break
        survived = s
    widest = None
    for size in sorted({abs(b) for b, _ in line}):
        if any(p < threshold for b, p in line if abs(b) <= size):
            break
        widest = size
    return Robustness(threshold, survived, widest, noise, line, trials, seed)
