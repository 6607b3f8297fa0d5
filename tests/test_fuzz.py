"""Every file a user hands us, mutated: one blindloc error line or accepted, never a traceback.

The mutations are those of ``benchmarks/fuzz_inputs.py`` (which runs 2,000 of each kind);
here hypothesis draws the seeds, fewer of them, and a sample goes through the CLI.
"""

from __future__ import annotations

import io
import json
import math
import random
from collections.abc import Iterator
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import blindloc as bl
from benchmarks.fuzz_inputs import KINDS, Samples, readers, run_cli
from blindloc.cli import main
from blindloc.documents import Field, check, load_json, load_yaml
from blindloc.errors import BlindlocError, InputError
from blindloc.planning.planio import parse_plan

MAPS = Path(__file__).resolve().parent.parent / "maps"


@pytest.fixture(scope="module")
def samples(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Samples]:
    yield Samples(tmp_path_factory.mktemp("fuzz"))


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_a_mutated_file_is_read_or_refused_in_one_line(samples: Samples, kind: str,
                                                       seed: int) -> None:
    path = samples.write(samples.sample(kind, random.Random(seed)))
    try:
        readers(samples)[kind](path)
    except BlindlocError as exc:
        assert "\n" not in str(exc).strip()
        assert str(path) in str(exc) or path.name in str(exc) or "<stdin>" in str(exc)


def test_a_sample_of_mutations_through_the_cli_exits_0_1_or_3() -> None:
    # Per kind: plans through simulate, execute and render; log lines through track
    # --durations -; profiles and calibrations through execute --robot; ROS and GeoJSON
    # maps through discretize. -1 counts a traceback or another exit code.
    codes = run_cli(6, 2)
    assert set(codes) == set(KINDS)
    for kind, c in codes.items():
        assert -1 not in c, (kind, c)
        assert sum(c.values()) == 6 and c.get(1, 0) >= 1


def test_the_plan_reader_names_the_field_and_what_is_wrong(samples: Samples) -> None:
    def refused(change: dict[str, object] | None = None, step: dict[str, object] | None = None
                ) -> str:
        doc = json.loads(json.dumps(samples.plan))
        doc.update(change or {})
        doc["steps"][-1].update(step or {})
        with pytest.raises(InputError) as info:
            parse_plan(json.dumps(doc), "p.json")
        return str(info.value)

    last = len(samples.plan["steps"]) - 1
    assert refused(step={"turn": [1]}).startswith(f"p.json: steps[{last}].turn must be a "
                                                  "finite number in [-6.28319, 6.28319]")
    assert f"steps[{last}].turn" in refused(step={"turn": "x"})
    assert f"steps[{last}].heading must be a finite number" in refused(step={"heading": None})
    assert "start must be one of 'boundary', 'anywhere'" in refused({"start": "middle"})
    assert "planner.max_steps must be an integer" in refused(
        {"planner": {**samples.plan["planner"], "max_steps": 2.5}})
    # Not JSON numbers: a NaN, an infinity; an integer too large for a float.
    text = json.dumps(samples.plan).replace('"sigma": 0.01', '"sigma": NaN', 1)
    with pytest.raises(InputError, match="NaN is not a JSON number"):
        parse_plan(text, "p.json")
    with pytest.raises(InputError, match=r"result\.probability must be a finite number"):
        doc = json.loads(json.dumps(samples.plan))
        doc["result"]["probability"] = 10**400
        parse_plan(json.dumps(doc), "p.json")
    # A field the commands do not read may hold anything: the format grows.
    doc = json.loads(json.dumps(samples.plan))
    doc["steps"][0]["note"], doc["later"] = [1, {"x": None}], "anything"
    assert parse_plan(json.dumps(doc), "p.json")["later"] == "anything"


def test_a_plan_document_from_the_api_is_checked_as_a_file_is(samples: Samples) -> None:
    doc = json.loads(json.dumps(samples.plan))
    doc["steps"][0]["turn"] = "half"
    with pytest.raises(InputError, match=r"steps\[0\]\.turn must be a finite number"):
        samples.lab.simulate(doc, 5, 1)
    ok = json.loads(json.dumps(samples.plan))
    assert 0 <= samples.lab.simulate(ok, 5, 1).success <= 1


def test_check_walks_lists_and_leaves_an_absent_parent_to_its_own_field() -> None:
    fields = [Field("a", "list", optional=True), Field("a[]", "object"),
              Field("a[].x", "number", 0, 1), Field("b", "point", -5, 5, optional=True)]
    check({"a": [{"x": 0.5}, {"x": 1}]}, fields, "f")
    check({}, fields, "f")  # a absent: its items' fields are not asked for
    with pytest.raises(InputError, match=r"^f: a\[1\]\.x must be a finite number in \[0, 1\], "
                                         r"got 2$"):
        check({"a": [{"x": 0.5}, {"x": 2}]}, fields, "f")
    with pytest.raises(InputError, match=r"^f: a\[0\]\.x is missing$"):
        check({"a": [{}]}, fields, "f")
    with pytest.raises(InputError, match=r"^f: b\[1\] must be a finite number in \[-5, 5\]"):
        check({"b": [0, math.inf]}, fields, "f")
    with pytest.raises(InputError, match=r"^f: b must be \[x, y\]"):
        check({"b": [0, 1, 2]}, fields, "f")
    with pytest.raises(InputError, match="the top level must be an object"):
        check([1], fields, "f")


@pytest.mark.parametrize("load", [load_json, load_yaml])
def test_text_nested_deeper_than_a_parser_recurses_is_one_line(load) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InputError, match="^deep: not .*nested too deeply$"):
        load("[" * 100_000 + "]" * 100_000, "deep")


def test_a_ros_map_whose_numbers_overflow_a_float_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "map.pgm").write_bytes(b"P5\n2 2\n255\n" + b"\xfe" * 4)
    (tmp_path / "map.yaml").write_text(f"image: map.pgm\nresolution: {10**400}\n")
    with pytest.raises(BlindlocError, match="'resolution' must be a finite number"):
        bl.load(tmp_path / "map.yaml", cache=False)


def _cli(*args: object) -> tuple[int, str, str]:
    out, talk = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(talk):
        code = main([str(a) for a in args])
    return code, out.getvalue(), talk.getvalue()


def test_execute_and_the_other_robot_commands_take_quiet(samples: Samples, tmp_path: Path
                                                        ) -> None:
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(samples.plan))
    code, out, talk = _cli("execute", plan, "--map", MAPS / "lab.yaml", "--dry-run", "-q")
    assert code == 0 and "stage 1: drive straight" in out and talk == ""
    for command in ("execute", "localize", "calibrate", "emulate", "maps"):
        code, out, _ = _cli(command, "--help")
        assert code == 0 and "--quiet" in out and "-q" in out, command
    # Quiet calibrate: the profile is written, nothing is said.
    code, _, talk = _cli("calibrate", "--turns", 1, "--measured", 350, "-o",
                         tmp_path / "r.yaml", "-q")
    assert code == 0 and talk == "" and (tmp_path / "r.yaml").exists()


def test_calibrating_drives_on_a_port_that_does_not_open_is_a_link_error(tmp_path: Path
                                                                         ) -> None:
    code, _, talk = _cli("calibrate", "--distance", 1, "--port", tmp_path / "no-such-port",
                         "--yes", "-o", tmp_path / "r.yaml")
    assert code == 5 and talk.startswith("link error:") and "Traceback" not in talk
