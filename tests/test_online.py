"""The closed loop: headings chosen from the belief the clock has sharpened."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import blindloc as bl
from blindloc.cli import main
from blindloc.clock import DriveClock
from blindloc.errors import InputError
from blindloc.online import Policy, simulate_online

MAPS = Path(__file__).resolve().parent.parent / "maps"


def test_the_closed_loop_localizes_the_office_in_a_fraction_of_the_open_loop_stages() -> None:
    # The default open-loop plan needs 26 stages here (45 at delta 0.01); timed drives and
    # a heading chosen per stage need a handful, and the robots are where they believe.
    world = bl.load(MAPS / "office.yaml", cache=False)
    rows: list[tuple[int, dict[str, float | int]]] = []
    out = simulate_online(world.physics, world.cells, world.profiles, 0.01,
                          DriveClock(speed_sigma=0.03), Policy(delta=0.01), trials=4, seed=2,
                          log=lambda r, row: rows.append((r, row)))
    assert out.localized.all() and out.success.all()
    assert np.median(out.stages) <= 8
    # The log: every stage of every robot, its peak rising to 1 - delta at the last.
    assert len(rows) == int(out.stages.sum())
    last = [row for r, row in rows if row["stage"] == out.stages[r]]
    assert all(float(row["peak"]) >= 0.99 for row in last)


def test_simulate_online_reports_stages_beside_the_plans(capsys: pytest.CaptureFixture[str],
                                                         tmp_path: Path) -> None:
    plan = tmp_path / "lab.json"
    assert main(["plan", str(MAPS / "lab.yaml"), "-o", str(plan), "-q", "--verify", "0"]) == 0
    code = main(["simulate", str(plan), "--map", str(MAPS / "lab.yaml"), "--online",
                 "--trials", "4", "--json"])
    report = json.loads(capsys.readouterr()[0])
    assert code == (0 if report["passed"] else 3)
    assert report["trials"] == 4 and report["open_loop_stages"] == 6
    assert report["stages_median"] < report["open_loop_stages"]
    assert report["success"] == 1.0
    code = main(["simulate", str(plan), "--map", str(MAPS / "lab.yaml"), "--online",
                 "--sweep"])
    assert code == 1 and "--online starts robots along the walls" in capsys.readouterr()[1]


def test_bad_policies_are_refused() -> None:
    with pytest.raises(InputError, match="delta"):
        Policy(delta=0)
    with pytest.raises(InputError, match="peak or entropy"):
        Policy(score="mean")  # type: ignore[arg-type]
