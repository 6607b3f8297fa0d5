"""``simulate --explain``: where the model's belief and the simulated robots part, shown."""

from __future__ import annotations

import json
from dataclasses import asdict
from typing import Any

from rich.table import Table

from blindloc.cli.output import emit
from blindloc.sim.explain import AT_END, StageGap


def show_gaps(report: dict[str, Any], gaps: list[StageGap], name: str, as_json: bool) -> None:
    """Print the per-stage comparison on stdout: a table, or one JSON object."""
    if as_json:
        emit(json.dumps({**report, "at_end": AT_END,
                         "explain": [asdict(g) for g in gaps]}))
        return
    table = Table(title=f"{name}: the model's belief against {report['trials']} simulated "
                        f"robots, per stage (success {report['success']:.4f}, predicted "
                        f"{report['predicted']:.4f})")
    table.add_column("stage", justify="right")
    table.add_column("parted", justify="right")
    table.add_column("by chance", justify="right")
    table.add_column("in the open", justify="right")
    table.add_column(f"cells where they part most: model / robots (robots within "
                     f"{1000 * AT_END:g} mm of an end; their mean place along, 0..1)")
    for g in gaps:
        where = "; ".join(f"{c.cell} ({c.point[0]:.2f}, {c.point[1]:.2f}): {c.model:.3f} / "
                          f"{c.physics:.3f} ({100 * c.at_ends:.0f}%; {c.along:.2f})"
                          for c in g.cells[:3])
        table.add_row(str(g.stage), f"{g.parted:.3f}", f"{g.chance:.3f}", f"{g.off_walls:.3f}",
                      where)
    emit(table)
