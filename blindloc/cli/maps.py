"""Maps and geometry commands: ``discretize``, ``visibility`` and ``convert``."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from blindloc.cli.app import (
    CacheDirOpt,
    EpsilonOpt,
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
    open_world,
)
from blindloc.cli.output import emit, err, progress_bar, put_text, rounded, write_output
from blindloc.cli.profile import RobotOpt, robot_profile
from blindloc.geometry.cspace import configuration_space
from blindloc.world import convert_ros_map
from blindloc.world.cache import cache_key, save_cells, save_profiles


@app.command("discretize",
             epilog="Example: blindloc discretize maps/lab.yaml --epsilon 0.05 --json > cells.json")
def discretize_cmd(
    map_file: MapArg,
    epsilon: EpsilonOpt = 0.05,
    robot: RobotOpt = None,
    robot_radius: RadiusOpt = None,
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", metavar="FILE", help="Write the cells to this .npz file.")] = None,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print the cells as one JSON object on stdout.")] = False,
    quiet: QuietOpt = False,
) -> None:
    """Build the configuration space and cut its boundary into cells.

    A summary (cells, perimeter, edges, shortest and longest cell) goes to stderr; the cells
    go to the -o file and, with --json, to stdout.
    """
    options = map_options(region, unknown_free, simplify, min_hole_area)
    radius = robot_profile(robot, radius=robot_radius).radius
    w = open_world(map_file, epsilon, radius, options=options, quiet=quiet)
    c = w.cells
    summary = {
        "map": {"name": w.map.name, "sha256": w.map.sha256},
        "epsilon": epsilon, "robot_radius": w.map.robot_radius,
        "cells": len(c), "edges": len(c.edge_first) - 1, "rings": len(w.cspace.rings),
        "perimeter": round(c.perimeter, 9), "shortest": round(float(c.length.min()), 9),
        "longest": round(float(c.length.max()), 9), "pieces_dropped": len(w.dropped),
    }
    if not quiet:
        err.print(f"{w.map.name}: {len(c)} cells on {summary['edges']} edges "
                  f"({summary['rings']} rings), perimeter {c.perimeter:.3f} m, "
                  f"cells {c.length.min():.4f}..{c.length.max():.4f} m"
                  + (f", {len(w.dropped)} unreachable pieces dropped" if w.dropped else ""))
    if output is not None:
        meta = {"map_sha256": w.map.sha256, "epsilon": epsilon,
                "robot_radius": w.map.robot_radius}
        write_output(output, lambda: save_cells(output, c, meta))
        if not quiet:
            err.print(f"wrote {output}")
    if as_json:
        data = {**summary, "cell_data": {
            "start": rounded(c.start), "end": rounded(c.end), "mid": rounded(c.mid),
            "length": rounded(c.length), "edge": c.edge.tolist(), "ring": c.ring.tolist(),
            "normal": rounded(c.normal)}}
        emit(json.dumps(data))


@app.command(epilog="Example: blindloc visibility maps/office.yaml -o office-vis.npz")
def visibility(
    map_file: MapArg,
    epsilon: EpsilonOpt = 0.05,
    robot: RobotOpt = None,
    robot_radius: RadiusOpt = None,
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", metavar="FILE",
        help="Also write the profiles and cells to this .npz file.")] = None,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Compute each cell's visibility profile: which cell a drive reaches at each heading.

    Profiles are cached (see --cache-dir); a summary goes to stderr.
    """
    t0 = time.perf_counter()
    radius = robot_profile(robot, radius=robot_radius).radius
    w = open_world(map_file, epsilon, radius, cache_dir, no_cache,
                   map_options(region, unknown_free, simplify, min_hole_area), quiet)
    with progress_bar("visibility", quiet) as update:
        profiles = w.visibility(progress=update)
    seconds = time.perf_counter() - t0
    if output is not None:
        key = cache_key(w.map.sha256, epsilon, w.map.robot_radius, w.cells)
        write_output(output, lambda: save_profiles(output, profiles, key, cells=w.cells))
    if not quiet:
        per = np.diff(profiles.offsets)
        err.print(f"{w.map.name}: {len(w.cells)} cells, {len(profiles.lo)} intervals "
                  f"({per.mean():.1f} per cell, at most {per.max()}), {seconds:.2f} s "
                  f"({w.profiles_origin})")
        if output is not None:
            err.print(f"wrote {output}")


@app.command(epilog="Example: blindloc convert maps/turtlebot3-world/map.yaml -o arena.yaml")
def convert(
    ros_map: Annotated[str, typer.Argument(
        metavar="ROS_MAP_YAML", show_default=False,
        help="A ROS map_server map.yaml (its image path is relative to it).")],
    output: Annotated[str, typer.Option(
        "--output", "-o", metavar="FILE", help="Where to write the polygon map (YAML); - for "
                                               "stdout.")] = "-",
    region: RegionOpt = None,
    unknown_free: UnknownFreeOpt = False,
    simplify: SimplifyOpt = None,
    min_hole_area: MinHoleOpt = None,
    robot: RobotOpt = None,
    robot_radius: RadiusOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Convert a ROS occupancy-grid map into a blindloc polygon map, to inspect and edit."""
    options = map_options(region, unknown_free, simplify, min_hole_area)
    world, text = convert_ros_map(ros_map, robot_profile(robot, radius=robot_radius).radius,
                                  options)
    cspace = configuration_space(world, 0.05)
    put_text(output, text)
    if not quiet:
        err.print(f"{ros_map}: {len(world.outer)} outer vertices, {len(world.holes)} holes, "
                  f"free area {world.polygon().area:.2f} m^2; configuration space for "
                  f"radius {world.robot_radius:g} m: {cspace.polygon().area:.2f} m^2"
                  + ("" if output == "-" else f"; wrote {output}"))
