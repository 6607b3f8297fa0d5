"""The planner's time limit: the searches stop in time and the best plan so far is returned."""

from __future__ import annotations

import functools
import json
import re
import time
from pathlib import Path

import numpy as np
import pytest

from blindloc.belief.cell import peak, uniform_prior
from blindloc.belief.joint import joint_prior, joint_step
from blindloc.cli.app import main
from blindloc.geometry.cells import discretize
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.paths import Geometry, path_graph
from blindloc.geometry.visibility import visibility_profiles
from blindloc.planning import Settings, plan
from blindloc.planning.auto import RESERVE_VERIFICATIONS
from blindloc.planning.settings import Verified
from blindloc.planning.state import _Planner

MAPS = Path(__file__).resolve().parent.parent / "maps"
ANSI = re.compile(r"\x1b\[[0-9;]*m")


@functools.cache  # pure: each worker builds a map's profiles and path graph once
def prepared(name: str):  # type: ignore[no-untyped-def]
    world = parse_map((MAPS / f"{name}.yaml").read_bytes(), f"{name}.yaml")
    cspace = configuration_space(world, 0.05)
    cells = discretize(cspace)
    return cells, visibility_profiles(cspace, cells), Geometry(cspace, path_graph(cspace))


def replayed_peak(cells, profiles, settings, headings):  # type: ignore[no-untyped-def]
    joint = joint_prior(uniform_prior(cells), settings.sigma, settings.max_steps)
    for k, u in enumerate(headings, start=1):
        joint = joint_step(joint, profiles, u, k, settings.sigma)
    return float(peak(joint.marginal())[1])


def test_a_spent_limit_returns_the_best_plan_so_far_marked_out_of_time(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Two-holes at delta 0.001: no search gets there in a few stages, so each is cut short.
    # The limit is spent after the searches have asked a few times, not after a few tenths
    # of a second: on a busy machine those passed before the first stage was made, and on
    # a fast one two seconds localize it.
    cells, profiles, geo = prepared("two-holes")
    s = Settings(delta=0.001)
    asked = iter(range(10**9))
    monkeypatch.setattr(_Planner, "late",
                        lambda self: self.deadline is not None and next(asked) >= 8)
    t0 = time.monotonic()
    made = plan(cells, profiles, geo, s, deadline=t0 + 600)
    assert time.monotonic() - t0 < 5
    assert made.out_of_time and not made.localized
    assert abs(made.belief.sum() - 1) < 1e-9
    # The plan is what its headings do: its last stage's peak is their replay's.
    headings = [st.heading for st in made.steps]
    assert headings and made.steps[-1].peak == pytest.approx(
        replayed_peak(cells, profiles, s, headings), abs=1e-12)


def test_a_plan_that_localizes_in_time_is_the_unlimited_plan() -> None:
    cells, profiles, geo = prepared("lab")
    limited = plan(cells, profiles, geo, Settings(), deadline=time.monotonic() + 600)
    free = plan(cells, profiles, geo, Settings())
    assert limited.localized and not limited.out_of_time
    assert [s.heading for s in limited.steps] == [s.heading for s in free.steps]


def test_the_searches_stop_early_enough_for_the_verification() -> None:
    # Each verification takes 0.5 s and fails: once one is timed, the searches keep
    # RESERVE_VERIFICATIONS of them (5 s) clear of a deadline 4 s away, so they stop at once
    # and the plan is back before the deadline. Without the reserve, they would verify plan
    # after plan until the deadline, the last one running past it.
    cells, profiles, geo = prepared("two-holes")
    calls: list[float] = []

    def slow_fail(headings, point):  # type: ignore[no-untyped-def]
        time.sleep(0.5)
        calls.append(time.monotonic())
        return Verified(trials=100, seed=1, success=0.5, ci95=(0.4, 0.6))

    assert RESERVE_VERIFICATIONS * 0.5 > 4
    deadline = time.monotonic() + 4
    made = plan(cells, profiles, geo, Settings(delta=0.05), verify=slow_fail, deadline=deadline)
    assert len(calls) == 1 and calls[-1] <= deadline
    assert made.out_of_time and not made.localized and made.verified is not None


def test_plan_time_limit_on_the_command_line(capsys: pytest.CaptureFixture[str],
                                            tmp_path: Path) -> None:
    t0 = time.monotonic()
    code = main(["plan", str(MAPS / "office.yaml"), "--delta", "0.001", "--time-limit", "4",
                 "--verify", "2000", "--cache-dir", str(tmp_path)])
    seconds = time.monotonic() - t0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert code == 3 and doc["result"]["out_of_time"] is True
    assert not doc["result"]["localized"] and "verified" in doc
    assert "time limit (4 s) stopped the search" in " ".join(ANSI.sub("", err).split())
    # Map, visibility, search and verification: all within the limit, with a second of
    # slack for a machine that is busy with other tests.
    assert seconds < 5
    assert np.isfinite(doc["result"]["probability"])
