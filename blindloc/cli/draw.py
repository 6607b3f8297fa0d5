"""The ``render`` command: the belief along the boundary, stage by stage, as an image."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from blindloc.belief.cell import uniform_prior
from blindloc.cli.app import (
    CacheDirOpt,
    MapArg,
    MinHoleOpt,
    NoCacheOpt,
    QuietOpt,
    RadiusOpt,
    RegionOpt,
    SimplifyOpt,
    UnknownFreeOpt,
    app,
    map_options,
    open_plan,
    open_world,
)
from blindloc.cli.output import err, progress_bar, write_bytes
from blindloc.cli.profile import RobotOpt, robot_profile
from blindloc.errors import InputError

#: Most panels in one figure (an animation shows every stage).
MAX_PANELS = 48

#: Most simulated paths one figure draws.
MAX_PATHS = 1000


def _stage_list(text: str, stages: int) -> list[int]:
    out = _stages(text, stages)
    if len(out) > MAX_PANELS:
        raise InputError(f"--stages: {len(out)} panels are too many for one figure (at most "
                         f"{MAX_PANELS}); pick stages, or write a .gif to see every stage")
    return out


def _stages(text: str, stages: int) -> list[int]:
    if text == "all":
        return list(range(stages + 1))
    if text == "auto":
        if stages <= 7:
            return list(range(stages + 1))
        return sorted({round(i * stages / 5) for i in range(6)})
    out = []
    for part in text.split(","):
        try:
            k = int(part)
        except ValueError:
            raise InputError(f"--stages: {part.strip()!r} is not a stage number "
                             "(use all, auto or a list like 0,5,10)") from None
        if not 0 <= k <= stages:
            raise InputError(f"--stages: stage {k} is outside 0..{stages}")
        out.append(k)
    return sorted(set(out))


@app.command(epilog="Example: blindloc render maps/lab.yaml --plan lab-plan.json -o lab.png")
def render(
    map_file: MapArg,
    output: Annotated[str, typer.Option(
        "--output", "-o", metavar="FILE", show_default=False,
        help="Image to write: .png, .svg, or .gif (animated, one frame per stage); - for "
             "PNG on stdout.")],
    plan_file: Annotated[str | None, typer.Option(
        "--plan", "-p", metavar="PLAN",
        help="A plan for this map: draw the predicted belief at its stages.")] = None,
    stages: Annotated[str, typer.Option(
        metavar="all|auto|K1,K2,...",
        help="Which stages to draw as small multiples (0: the prior). auto: all of a short "
             "plan, else six spread over it.")] = "auto",
    animate: Annotated[bool, typer.Option(
        "--animate", help="Write an animated GIF of every stage (implied by a .gif name).")
    ] = False,
    trajectories: Annotated[int, typer.Option(
        metavar="N", help="Also draw N simulated robot paths (accumulated errors).")] = 0,
    seed: Annotated[int, typer.Option(metavar="S", help="Seed for the paths.")] = 1,
    dpi: Annotated[int | None, typer.Option(
        metavar="DPI", show_default="100; 80 for a .gif",
        help="Dots per inch: the image's size in pixels (a large map wants 200 or more).")
    ] = None,
    epsilon: Annotated[float | None, typer.Option(
        "--epsilon", "-e", metavar="M", show_default="0.05, or the plan's",
        help="Cell half-length in metres (a plan brings its own).")] = None,
    robot: RobotOpt = None,
    robot_radius: RadiusOpt = None,
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Draw a map, its configuration space and a plan's belief along the boundary.

    The mass of each boundary cell is a coloured band (as in the paper's figures), with the
    commanded heading of each stage as an arrow. Rendering needs no display.
    """
    from blindloc.render import Frame
    from blindloc.render import animate as make_gif
    from blindloc.render import render as make_figure

    suffix = ".png" if output == "-" else Path(output).suffix.lower()
    if suffix not in (".png", ".svg", ".gif"):
        raise InputError(f"-o {output}: the file name must end in .png, .svg or .gif")
    gif = animate or suffix == ".gif"
    if gif and suffix != ".gif":
        raise InputError(f"--animate writes a GIF: name the output *.gif, not {output}")
    if dpi is not None and not 20 <= dpi <= 600:
        raise InputError(f"--dpi must lie in 20..600, got {dpi}")
    if not 0 <= trajectories <= MAX_PATHS:
        raise InputError(f"--trajectories must lie in 0..{MAX_PATHS}, got {trajectories}")
    if plan_file is not None and (epsilon is not None or robot_radius is not None
                                  or robot is not None):
        raise InputError("--epsilon, --robot-radius and --robot come from the plan when "
                         "--plan is given")
    options = map_options(region, unknown_free, simplify, min_hole_area)
    run = None
    if plan_file is not None:
        run = open_plan(plan_file, map_file, cache_dir, no_cache, options, quiet)
        w, headings = run.world, run.headings
        title = f"{w.map.name}: plan of {len(headings)} stages"
    else:
        if trajectories:
            raise InputError("--trajectories needs --plan")
        radius = robot_profile(robot, radius=robot_radius).radius
        w = open_world(map_file, 0.05 if epsilon is None else epsilon, radius, cache_dir,
                       no_cache, options, quiet)
        headings, title = [], w.map.name
    with progress_bar("rendering", quiet):
        beliefs = run.predicted() if run is not None else [uniform_prior(w.cells)]
        chosen = list(range(len(headings) + 1)) if gif else _stage_list(stages, len(headings))
        frames = [Frame(stage=k, belief=beliefs[k], heading=headings[k - 1] if k else None)
                  for k in chosen]
        paths = None
        if trajectories and run is not None:
            paths = w.simulate(run.doc, trajectories, seed, keep=trajectories).paths
        if gif:
            data = make_gif(w.map, w.cspace, w.cells, frames, trajectories=paths, title=title,
                            underlay=w.underlay, dpi=dpi or 80)
        else:
            fmt: Literal["png", "svg"] = "svg" if suffix == ".svg" else "png"
            data = make_figure(w.map, w.cspace, w.cells, frames, trajectories=paths, fmt=fmt,
                               title=title, underlay=w.underlay, dpi=dpi or 100)
    write_bytes(output, data)
    if not quiet and output != "-":
        err.print(f"wrote {output} ({len(frames)} {'frames' if gif else 'panels'})")
