"""The example maps that ship with blindloc: ``maps`` lists them, ``demo`` runs one."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from blindloc.cli.app import CacheDirOpt, ExitCode, NoCacheOpt, QuietOpt, app
from blindloc.cli.check import simulate
from blindloc.cli.draw import render
from blindloc.cli.localize import plan
from blindloc.cli.output import emit, err
from blindloc.errors import InputError
from blindloc.world import bundled_maps, resolve_map


@app.command("maps", epilog="Example: blindloc maps; blindloc plan office -o office-plan.json")
def list_maps(
    as_json: Annotated[bool, typer.Option(
        "--json", help="One JSON object per map (JSON lines) instead of a table.")] = False,
    quiet: QuietOpt = False,
) -> None:
    """List the example maps that ship with blindloc, with their sizes.

    Every command that reads a map takes one of these names instead of a path (blindloc plan
    lab); a file of the same name in the current folder wins. Sizes are metres; a ROS map's
    is that of its whole grid. --json also gives each map's path.
    """
    del quiet  # accepted like every command's; the list is data (stdout), no talk
    found = bundled_maps()
    if not found:
        raise InputError("this installation of blindloc has no example maps")
    if as_json:
        for m in found:
            emit(json.dumps({"name": m.name, "kind": m.kind, "width": round(m.width, 6),
                             "height": round(m.height, 6), "detail": m.detail,
                             "bytes": m.nbytes, "path": str(m.path)}))
        return
    table = Table("map", "kind", "size (m)", "detail", "bytes", box=None,
                  header_style="bold")
    for m in found:
        table.add_row(m.name, m.kind, f"{m.width:.1f} x {m.height:.1f}", m.detail,
                      f"{m.nbytes:,}")
    emit(table)


def _reached(command: Callable[[], None]) -> bool:
    """Run a command; False where it ended with exit 3 (goal not reached), so demo goes on."""
    try:
        command()
    except typer.Exit as stop:
        if stop.exit_code != ExitCode.NOT_REACHED:
            raise
        return False
    return True


def _stem(map_file: str) -> str:
    path = Path(resolve_map(map_file))
    return path.parent.name if path.stem == "map" else path.stem


@app.command(epilog="Example: mkdir try && cd try && blindloc demo")
def demo(
    map_file: Annotated[str, typer.Argument(
        metavar="MAP", help="The map: an example map's name (blindloc maps) or a map file.")
    ] = "lab",
    out_dir: Annotated[Path, typer.Option(
        "--out-dir", "-d", metavar="DIR", help="Where to write the plan and the figure.")
    ] = Path("."),
    trials: Annotated[int, typer.Option(
        metavar="N", help="Simulated robots that check the plan.")] = 10_000,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Plan, simulate and draw a room: blindloc's main job in one command (make demo).

    Writes MAP-plan.json (the plan) and MAP-plan.png (the belief along the walls, stage by
    stage, with four simulated robots) into --out-dir, and prints the plan's headings and
    the simulation's table on stdout. Exit 0 when the plan localizes in simulation, 3 when
    it does not (the files are still written).
    """
    if not out_dir.is_dir():
        raise InputError(f"{out_dir}: no such directory (--out-dir)")
    name = _stem(map_file)
    plan_path, figure = out_dir / f"{name}-plan.json", out_dir / f"{name}-plan.png"
    reached = _reached(lambda: plan(map_file, output=str(plan_path), cache_dir=cache_dir,
                                    no_cache=no_cache, quiet=quiet))
    doc = json.loads(plan_path.read_text(encoding="utf-8"))
    result = doc["result"]
    emit(f"plan: {len(doc['steps'])} stages; then the robot is within "
         f"{doc['model']['epsilon']:.2f} m of ({result['point'][0]:.3f}, "
         f"{result['point'][1]:.3f}) with probability {result['probability']:.3f}")
    emit("headings: " + ", ".join(f"{s['heading']:.3f}" for s in doc["steps"]))
    reached &= _reached(lambda: simulate(str(plan_path), map_file, trials=trials,
                                         cache_dir=cache_dir, no_cache=no_cache, quiet=quiet))
    render(map_file, output=str(figure), plan_file=str(plan_path), trajectories=4,
           cache_dir=cache_dir, no_cache=no_cache, quiet=True)
    if not quiet:
        err.print(f"wrote {plan_path} (the plan) and {figure} (the belief along the walls, "
                  "stage by stage)")
    if not reached:
        raise typer.Exit(ExitCode.NOT_REACHED)
