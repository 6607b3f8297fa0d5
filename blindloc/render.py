"""Figures: the belief drawn along the boundary of C, stage by stage, and distance histograms.

Everything renders through matplotlib's object API (a :class:`~matplotlib.figure.Figure` on an
Agg canvas, never ``pyplot``), so it needs no display and touches no global state. Every
function returns the encoded image as bytes; the CLI writes them.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from matplotlib import colormaps, rc_context
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import ListedColormap, LogNorm, to_rgba
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from matplotlib.patches import Polygon as PolygonPatch
from matplotlib.transforms import Affine2D
from numpy.typing import NDArray
from PIL import Image

from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.cspace import CSpace
from blindloc.geometry.maps import Map
from blindloc.geometry.rosmap import Underlay

Format = Literal["png", "svg"]

#: Maps up to this size (metres, the larger side) get the full band width of 4 points;
#: larger ones proportionally thinner bands.
BAND_EXTENT = 15.0

#: Panel side and colorbar strip width, inches; the suptitle gets TITLE inches more height.
#: Binary fractions, so ``inches * dpi`` is exact and the pixel size is a plain floor.
PANEL = 3.0
COLORBAR = 1.0
TITLE = 0.5
COLUMNS = 4
#: Densities below FLOOR times the largest are numerical dust: drawn as empty, not coloured.
FLOOR = 1e-4
#: Light for little mass, dark for much, so the peak stands out on a light map; the palest
#: 12% of magma_r is cut so the least mass shown still differs from the empty grey.
CMAP = ListedColormap(colormaps["magma_r"](np.linspace(0.12, 1.0, 256)), name="blindloc")
EMPTY = "#d4d4d4"
OBSTACLE = "#e6e6e6"
WALL = "#444444"
PATH = "#1f77b4"


@dataclass(frozen=True)
class Frame:
    """One panel: the belief after ``stage`` stages (0: the prior) and that stage's heading.

    Attributes
    ----------
    stage : int
        Number of stages the belief has been through, >= 0.
    belief : ndarray of shape (m,)
        Probability mass of each cell.
    heading : float or None
        The stage's commanded absolute heading, radians counter-clockwise from +x; None for
        stage 0.
    """

    stage: int
    belief: NDArray[np.float64]
    heading: float | None


def figure_pixels(panels: int, dpi: int, title: bool) -> tuple[int, int]:
    """Return the ``(width, height)`` in pixels of a :func:`render` image.

    Parameters
    ----------
    panels : int
        Number of frames; they fill a grid of at most ``COLUMNS`` columns.
    dpi : int
        Dots per inch.
    title : bool
        Whether the figure carries a title.
    """
    cols = min(COLUMNS, panels)
    rows = math.ceil(panels / cols)
    width, height = _figsize(cols, rows, title)
    return math.floor(width * dpi), math.floor(height * dpi)


def render(world: Map, cspace: CSpace, cells: Cells, frames: Sequence[Frame],
           trajectories: NDArray[np.float64] | None = None, fmt: Format = "png",
           title: str | None = None, dpi: int = 100, underlay: Underlay | None = None
           ) -> bytes:
    """Draw the belief of each frame as a coloured band along the boundary of C.

    Parameters
    ----------
    world, cspace, cells : Map, CSpace, Cells
        The room, its configuration space and the cells the beliefs are over.
    frames : sequence of Frame
        One panel each, in a grid of at most 4 columns; all share one colour scale.
    trajectories : ndarray of shape (n, stages + 1, 2), optional
        Simulated robot paths; the panel of stage k shows each path up to its point k.
    fmt : {"png", "svg"}
        Image format.
    title : str, optional
        Figure title.
    dpi : int
        Dots per inch; the size in pixels is :func:`figure_pixels`.
    underlay : Underlay, optional
        An occupancy grid to draw under the map.

    Returns
    -------
    bytes
        The encoded image.

    Raises
    ------
    InputError
        On no frames, a belief of the wrong shape, bad trajectories or an unknown format.
    """
    if fmt not in ("png", "svg"):
        raise InputError(f"unknown figure format {fmt!r}: expected png or svg")
    if dpi < 1:
        raise InputError(f"dpi must be >= 1, got {dpi}")
    norm = _check(cells, frames, trajectories)
    cols = min(COLUMNS, len(frames))
    rows = math.ceil(len(frames) / cols)
    fig = Figure(figsize=_figsize(cols, rows, title is not None), dpi=dpi, layout="constrained")
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(len(frames))]
    for ax, frame in zip(axes, frames, strict=True):
        _panel(ax, world, cspace, cells, frame, trajectories, norm, underlay)
    _finish(fig, axes, norm, title)
    return _encode(fig, fmt, dpi)


def animate(world: Map, cspace: CSpace, cells: Cells, frames: Sequence[Frame],
            trajectories: NDArray[np.float64] | None = None, title: str | None = None,
            dpi: int = 80, frame_ms: int = 500, underlay: Underlay | None = None) -> bytes:
    """Draw the frames as an animated GIF, one panel per GIF frame, on one colour scale.

    Parameters
    ----------
    world, cspace, cells, frames, trajectories, title, dpi
        As for :func:`render`.
    frame_ms : int
        Display time of each frame, milliseconds (GIF stores hundredths of a second).

    Returns
    -------
    bytes
        A looping GIF. Pillow merges consecutive identical frames into one (adding their
        times), so only repeated frames make ``n_frames`` smaller than ``len(frames)``.

    Raises
    ------
    InputError
        As :func:`render` does, or on ``frame_ms`` < 10.
    """
    if dpi < 1 or frame_ms < 10:
        raise InputError(f"need dpi >= 1 and frame_ms >= 10, got {dpi} and {frame_ms}")
    norm = _check(cells, frames, trajectories)
    images = []
    for frame in frames:
        fig = Figure(figsize=_figsize(1, 1, title is not None), dpi=dpi, layout="constrained")
        ax = fig.add_subplot()
        _panel(ax, world, cspace, cells, frame, trajectories, norm, underlay)
        _finish(fig, [ax], norm, title)
        with Image.open(io.BytesIO(_encode(fig, "png", dpi))) as png:
            images.append(png.convert("RGB").quantize())
    out = io.BytesIO()
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:],
                   duration=frame_ms, loop=0)
    return out.getvalue()


def distance_plot(predicted_distance: NDArray[np.float64], predicted_mass: NDArray[np.float64],
                  observed_distance: NDArray[np.float64], epsilon: float, fmt: Format = "png",
                  title: str | None = None) -> bytes:
    """Compare the predicted and observed final distance from the plan's target point.

    Bins are logarithmic, from ``epsilon / 20`` to the largest distance; nearer distances
    count in the first bin.

    Parameters
    ----------
    predicted_distance : ndarray of shape (m,)
        Distance of each cell from the target, metres.
    predicted_mass : ndarray of shape (m,)
        The final belief: the mass of each cell.
    observed_distance : ndarray of shape (t,)
        The final distance of each simulated trial, metres; may be empty.
    epsilon : float
        The success radius, metres.
    fmt : {"png", "svg"}
        Image format.
    title : str, optional
        Figure title.

    Returns
    -------
    bytes
        The encoded image.

    Raises
    ------
    InputError
        On mismatched or non-finite arrays, no predicted mass, epsilon <= 0 or an unknown format.
    """
    if fmt not in ("png", "svg"):
        raise InputError(f"unknown figure format {fmt!r}: expected png or svg")
    d = np.asarray(predicted_distance, dtype=np.float64).ravel()
    w = np.asarray(predicted_mass, dtype=np.float64).ravel()
    obs = np.asarray(observed_distance, dtype=np.float64).ravel()
    if d.shape != w.shape or not np.isfinite(np.concatenate([d, w, obs])).all():
        raise InputError(f"need finite distances and masses of one length, got {d.size} and "
                         f"{w.size}")
    if not (np.isfinite(epsilon) and epsilon > 0) or w.sum() <= 0 or (w < 0).any():
        raise InputError("need epsilon > 0 and a non-negative predicted mass with a positive sum")
    lo = epsilon / 20
    hi = max(float(d.max(initial=0.0)), float(obs.max(initial=0.0)), 2 * epsilon) * 1.05
    bins = np.geomspace(lo, hi, 41)
    pred = np.histogram(np.clip(d, lo, hi), bins, weights=w)[0] / w.sum()
    seen = np.histogram(np.clip(obs, lo, hi), bins)[0] / max(obs.size, 1)
    fig = Figure(figsize=(6.0, 3.5), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    ax.stairs(pred, bins, label=f"predicted (P(d <= eps) = {w[d <= epsilon].sum() / w.sum():.3f})",
              color="#d62728", linewidth=1.5)
    ax.stairs(seen, bins, label=f"observed, {obs.size} trials "
              f"(fraction <= eps = {np.mean(obs <= epsilon) if obs.size else 0.0:.3f})",
              color=PATH, fill=True, alpha=0.35)
    ax.axvline(epsilon, color=WALL, linestyle="--", linewidth=1.0, label="success radius")
    ax.set_xscale("log")
    ax.set_xlabel("final distance from the target (m)")
    ax.set_ylabel("fraction per bin")
    ax.legend(fontsize=8)
    if title is not None:
        ax.set_title(title)
    return _encode(fig, fmt, 100)


def _figsize(cols: int, rows: int, title: bool) -> tuple[float, float]:
    return cols * PANEL + COLORBAR, rows * PANEL + (TITLE if title else 0.0)


def _check(cells: Cells, frames: Sequence[Frame],
           trajectories: NDArray[np.float64] | None) -> LogNorm:
    """Validate the frames and return the colour scale of belief density they share."""
    if not frames:
        raise InputError("no frames to draw")
    m = len(cells)
    top = 0.0
    for i, f in enumerate(frames):
        b = np.asarray(f.belief)
        if b.shape != (m,):
            raise InputError(f"frame {i}: belief has shape {b.shape}, the map has {m} cells")
        if not np.isfinite(b).all() or (b < 0).any():
            raise InputError(f"frame {i}: belief must be finite and non-negative")
        if f.stage < 0 or (f.heading is not None and not math.isfinite(f.heading)):
            raise InputError(f"frame {i}: need stage >= 0 and a finite heading")
        top = max(top, float((b / cells.length).max()))
    if trajectories is not None:
        t = np.asarray(trajectories)
        last = max(f.stage for f in frames)
        if t.ndim != 3 or t.shape[2] != 2 or t.shape[1] <= last:
            raise InputError(f"trajectories need shape (n, >= {last + 1}, 2), got {t.shape}")
    # A belief with (next to) no mass anywhere gets a unit scale: nothing on it is coloured.
    top = top if top > 1e-200 else 1.0
    return LogNorm(vmin=top * FLOOR, vmax=top)


def _panel(ax: Axes, world: Map, cspace: CSpace, cells: Cells, frame: Frame,
           trajectories: NDArray[np.float64] | None, norm: LogNorm,
           underlay: Underlay | None = None) -> None:
    # Obstacles are the axes background showing through; free space is painted white over it.
    ax.set_facecolor(OBSTACLE)
    ax.add_patch(PolygonPatch(world.outer, closed=True, facecolor="white", edgecolor=WALL,
                              linewidth=1.2, zorder=1))
    if underlay is not None:
        shade = np.choose(np.asarray(underlay.grid, dtype=np.intp), [1.0, 0.0, 0.6])
        h, w = shade.shape
        ox, oy, yaw = underlay.origin
        place = Affine2D().rotate(yaw).translate(ox, oy) + ax.transData
        ax.imshow(shade, cmap="gray", vmin=0, vmax=1, alpha=0.45, interpolation="nearest",
                  extent=(0, w * underlay.resolution, 0, h * underlay.resolution),
                  transform=place, zorder=1.5)
    for hole in world.holes:
        ax.add_patch(PolygonPatch(hole, closed=True, facecolor=OBSTACLE, edgecolor=WALL,
                                  linewidth=1.2, zorder=1))
    for ring in cspace.rings:
        closed = np.vstack([ring, ring[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color=WALL, linewidth=0.4, zorder=2)
    # Colour is mass per metre, so a uniform prior is one colour whatever the cell lengths.
    density = np.asarray(frame.belief, dtype=np.float64) / cells.length
    floor = norm.vmin or 0.0
    colors = CMAP(norm(np.maximum(density, floor)))
    colors[density < floor] = to_rgba(EMPTY)
    order = np.argsort(density, kind="stable")  # heavy cells last, on top at shared corners
    segments = np.stack([cells.start, cells.end], axis=1)[order]
    lo, hi = world.outer.min(axis=0), world.outer.max(axis=0)
    # A panel is a few inches whatever the map: on a building, 4-point bands would merge.
    width = float(np.clip(4.0 * BAND_EXTENT / max(float((hi - lo).max()), 1e-9), 0.6, 4.0))
    ax.add_collection(LineCollection(list(segments), colors=colors[order], linewidths=width,
                                     capstyle="butt", zorder=3))
    if trajectories is not None:
        for path in np.asarray(trajectories)[:, : frame.stage + 1]:
            ax.plot(path[:, 0], path[:, 1], color=PATH, alpha=0.4, linewidth=0.8, zorder=4)
            ax.plot(path[-1, 0], path[-1, 1], "o", color=PATH, markersize=3, zorder=5)
    pad = 0.04 * float((hi - lo).max())
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7, length=2)
    ax.locator_params(nbins=4)
    top = float(np.max(frame.belief, initial=0.0))
    # Before a first drive from anywhere no mass is on a wall yet.
    ax.set_title(f"stage {frame.stage}, peak {top:.3f}" if top > 0 else
                 f"stage {frame.stage}, anywhere in the room", fontsize=9)
    if frame.heading is not None:
        _compass(ax, frame.heading)


def _compass(ax: Axes, heading: float) -> None:
    # An inset with its own equal aspect keeps the arrow's angle true whatever the panel shape.
    inset = ax.inset_axes((0.8, 0.8, 0.18, 0.18))
    inset.set_xlim(-1.1, 1.1)
    inset.set_ylim(-1.1, 1.1)
    inset.set_aspect("equal")
    inset.axis("off")
    inset.add_patch(Circle((0.0, 0.0), 1.0, facecolor="white", edgecolor=WALL, alpha=0.85,
                           linewidth=0.6))
    c, s = math.cos(heading), math.sin(heading)
    inset.annotate("", xy=(0.85 * c, 0.85 * s), xytext=(-0.7 * c, -0.7 * s),
                   arrowprops={"arrowstyle": "-|>", "color": WALL, "linewidth": 1.2,
                               "shrinkA": 0, "shrinkB": 0})


def _finish(fig: Figure, axes: list[Axes], norm: LogNorm, title: str | None) -> None:
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=CMAP), ax=axes, shrink=0.85)
    bar.set_label("belief per metre of boundary (1/m)", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    if title is not None:
        fig.suptitle(title)


def _encode(fig: Figure, fmt: Format, dpi: int) -> bytes:
    out = io.BytesIO()
    FigureCanvasAgg(fig)  # attaches itself: savefig then never looks for a GUI backend
    # No date, no software version, a fixed id salt: the same inputs give the same bytes.
    meta: dict[str, str | None] = ({"Software": None} if fmt == "png"
                                   else {"Date": None, "Creator": None})
    with rc_context({"svg.hashsalt": "blindloc"}):
        fig.savefig(out, format=fmt, dpi=dpi, metadata=meta)
    return out.getvalue()
