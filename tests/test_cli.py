"""The command line, run in-process through ``blindloc.cli.main`` (a few runs in a subprocess)."""

from __future__ import annotations

import gc
import hashlib
import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from blindloc.cli import main
from blindloc.errors import MapError
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map

MAPS = Path(__file__).resolve().parent.parent / "maps"
SHIPPED = sorted(MAPS.glob("*.yaml"))
IDS = [p.stem for p in SHIPPED]
LAB = MAPS / "lab.yaml"
HEADINGS = "1.5708,0,-1.5708"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")

BAD_MAPS = {
    # kind: (contents or None for a missing file, what the error line must say)
    "bad-yaml": ("outer:\n  - [0, 0]\n  - [4, 0\n  - [4, 4]\n", ":4: not valid YAML/JSON"),
    "unknown-key": ("outer: [[0, 0], [4, 0], [4, 4]]\ncolour: red\n",
                    ":2: unknown top-level key 'colour'"),
    "self-intersection": ("outer:\n  - [0, 0]\n  - [4, 0]\n  - [1, 3]\n  - [4, 4]\n",
                          ":5: outer intersects itself"),
    "missing": (None, ": cannot read the map"),
    "split": ("robot_radius: 0.17\nouter: [[0, 0], [2, 0], [2, 0.9], [2.5, 0.9], [2.5, 0], "
              "[5.5, 0], [5.5, 2], [2.5, 2], [2.5, 1.1], [2, 1.1], [2, 2], [0, 2]]\n",
              "splits the free space into 2 pieces"),
}


@pytest.fixture(autouse=True)
def environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A wide terminal, and a default cache dir that is not the user's (in case one leaks)."""
    # Help and tables are laid out for $COLUMNS when made: keep them from being cut.
    monkeypatch.setenv("COLUMNS", "200")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg-cache"))


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    """Run the CLI in-process; return (exit code, stdout, stderr) without colour codes."""
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, ANSI.sub("", out), ANSI.sub("", err)


def squash(text: str) -> str:
    """``text`` without any whitespace: immune to rich wrapping lines at 80 columns."""
    return "".join(text.split())


def bad_map(tmp_path: Path, kind: str) -> tuple[Path, str]:
    contents, says = BAD_MAPS[kind]
    path = tmp_path / f"{kind}.yaml"
    if contents is not None:
        path.write_text(contents)
    return path, says


def command(name: str, path: Path, cache: Path) -> list[object]:
    if name == "discretize":
        return ["discretize", path, "-e", "0.1"]
    if name == "visibility":
        return ["visibility", path, "-e", "0.1", "--cache-dir", cache]
    return ["track", path, "--headings", "0", "-e", "0.1", "--cache-dir", cache]


def npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {name: np.array(data[name]) for name in data.files}


def only_file(directory: Path) -> Path:
    files = sorted(directory.iterdir())
    assert len(files) == 1, files
    return files[0]


# ---------------------------------------------------------------------------- errors


@pytest.mark.parametrize("kind", sorted(BAD_MAPS))
@pytest.mark.parametrize("name", ["discretize", "visibility", "track"])
def test_bad_map_gives_one_error_line(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                      name: str, kind: str) -> None:
    path, says = bad_map(tmp_path, kind)
    cache = tmp_path / "cache"
    code, out, err = run(capsys, *command(name, path, cache))
    assert code == 1
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    assert str(path) in lines[0]
    assert says in lines[0]
    assert "Traceback" not in err
    assert not cache.exists()


@pytest.mark.parametrize("kind", ["bad-yaml", "missing", "split"])
def test_traceback_option_reraises(tmp_path: Path, kind: str) -> None:
    path, _ = bad_map(tmp_path, kind)
    with pytest.raises(MapError) as info:
        main(["--traceback", "discretize", str(path), "-e", "0.1"])
    assert info.value.source == str(path)


def test_bad_map_in_a_real_process(tmp_path: Path) -> None:
    path, says = bad_map(tmp_path, "unknown-key")
    proc = subprocess.run([sys.executable, "-m", "blindloc.cli", "discretize", str(path)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 1
    assert proc.stdout == ""
    lines = ANSI.sub("", proc.stderr).splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ")
    assert f"{path}{says}" in lines[0]


def test_error_line_keeps_square_brackets(capsys: pytest.CaptureFixture[str],
                                          tmp_path: Path) -> None:
    path = tmp_path / "pair.yaml"
    path.write_text("outer:\n  - [0, 0]\n  - [1]\n  - [1, 1]\n")
    code, _, err = run(capsys, "discretize", path)
    assert code == 1
    assert "outer vertex 1 must be an [x, y] pair" in err


@pytest.mark.parametrize("args", [
    ["discretize", LAB, "--epsilon", "0"],
    ["discretize", LAB, "--robot-radius", "-1"],
], ids=["epsilon-0", "negative-radius"])
def test_bad_values_exit_1(capsys: pytest.CaptureFixture[str], args: list[object]) -> None:
    code, out, err = run(capsys, *args)
    assert code == 1 and out == "" and err.startswith("error:") and "Traceback" not in err


@pytest.mark.parametrize("args", [
    ["discretize"],
    ["track", LAB],
    ["frobnicate"],
], ids=["no-map", "no-headings", "unknown-command"])
def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str], args: list[object]) -> None:
    code, out, err = run(capsys, *args)
    assert code == 2
    assert out == ""
    assert "Usage" in err
    assert "Traceback" not in err


# ---------------------------------------------------------------------------- discretize


@pytest.mark.parametrize("path", SHIPPED, ids=IDS)
def test_discretize_json(capsys: pytest.CaptureFixture[str], path: Path) -> None:
    code, out, err = run(capsys, "discretize", path, "--json")
    assert code == 0
    assert out.endswith("\n") and out.count("\n") == 1  # one JSON object, on one line
    data = json.loads(out)
    cells = data["cell_data"]
    n = data["cells"]
    assert n == len(cells["length"]) > 0
    for key in ("start", "end", "mid", "edge", "ring", "normal"):
        assert len(cells[key]) == n, key
    lengths = np.array(cells["length"])
    eps = data["epsilon"]
    assert eps == 0.05  # the shipped default
    assert data["perimeter"] == pytest.approx(lengths.sum(), abs=1e-9 * n)
    assert lengths.max() <= 2 * eps + 1e-12
    assert lengths.min() > 0
    assert data["shortest"] == lengths.min() and data["longest"] == lengths.max()
    start, end, mid = (np.array(cells[k]) for k in ("start", "end", "mid"))
    np.testing.assert_allclose(np.hypot(*(end - start).T), lengths, atol=1e-8)
    np.testing.assert_allclose(mid, (start + end) / 2, atol=1e-8)
    data_bytes = path.read_bytes()
    assert data["map"] == {"name": path.stem, "sha256": hashlib.sha256(data_bytes).hexdigest()}
    m = parse_map(data_bytes, str(path))
    assert data["robot_radius"] == m.robot_radius
    c = configuration_space(m, eps)
    assert data["perimeter"] == pytest.approx(c.polygon().length, rel=1e-9)
    assert data["rings"] == len(c.rings)
    # The summary is talk: it goes to stderr.
    assert squash(f"{path.stem}: {n} cells") in squash(err)
    assert "cell_data" not in err


def test_discretize_output_npz(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    target = tmp_path / "cells.npz"
    code, out, err = run(capsys, "discretize", LAB, "-e", "0.1", "-o", target)
    assert code == 0
    assert out == ""
    assert squash(f"wrote {target}") in squash(err)
    arrays = npz(target)
    assert {"start", "end", "mid", "length"} <= set(arrays)
    code, out, _ = run(capsys, "discretize", LAB, "-e", "0.1", "--json", "-q")
    cells = json.loads(out)["cell_data"]
    assert len(arrays["length"]) == len(cells["length"])
    for key in ("start", "end", "mid", "length"):
        np.testing.assert_allclose(arrays[key], cells[key], atol=1e-9, err_msg=key)
    assert arrays["length"].max() <= 0.2 + 1e-12


def test_discretize_quiet(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, err = run(capsys, "discretize", LAB, "-q", "-o", tmp_path / "c.npz")
    assert (code, out, err) == (0, "", "")
    assert (tmp_path / "c.npz").is_file()


def test_discretize_robot_radius_override(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "discretize", LAB, "-e", "0.1", "--robot-radius", "0", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["robot_radius"] == 0.0
    outer = parse_map(LAB.read_bytes(), str(LAB)).outer
    assert data["perimeter"] == pytest.approx(Polygon(outer).length, rel=1e-12)
    code, out, _ = run(capsys, "discretize", LAB, "-e", "0.1", "-r", "0.3", "--json")
    assert json.loads(out)["robot_radius"] == 0.3
    assert json.loads(out)["perimeter"] < data["perimeter"]


# ---------------------------------------------------------------------------- visibility


@pytest.mark.parametrize("path", SHIPPED, ids=IDS)
def test_visibility_uses_the_cache(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                   path: Path) -> None:
    cache = tmp_path / "cache"
    code, out, err = run(capsys, "visibility", path, "-e", "0.1", "--cache-dir", cache)
    assert code == 0
    assert out == ""
    entry = only_file(cache)
    assert entry.name.startswith("visibility-") and entry.suffix == ".npz"
    assert squash(f"(computed, cached in {entry})") in squash(err)
    code, out, err = run(capsys, "visibility", path, "-e", "0.1", "--cache-dir", cache)
    assert code == 0
    assert out == ""
    assert squash(f"(cache {entry})") in squash(err)
    assert "computed" not in err and "warning" not in err
    assert only_file(cache) == entry


def test_visibility_cache_is_keyed_by_epsilon_and_radius(capsys: pytest.CaptureFixture[str],
                                                        tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    for extra in ([], ["-e", "0.2"], ["-r", "0.1"]):
        code, _, err = run(capsys, "visibility", LAB, "-e", "0.1", *extra, "--cache-dir", cache)
        assert code == 0
        assert "computed" in err
    assert len(list(cache.iterdir())) == 3


@pytest.fixture
def fresh(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> dict[str, np.ndarray]:
    """The lab's profiles at epsilon 0.1, computed without any cache."""
    target = tmp_path / "fresh.npz"
    code, _, err = run(capsys, "visibility", LAB, "-e", "0.1", "--no-cache", "-o", target,
                       "--cache-dir", tmp_path / "cache")
    assert code == 0 and "(computed)" in err
    return npz(target)


def corrupt(entry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = bytearray(entry.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 16] = bytes(b ^ 0xFF for b in data[mid:mid + 16])
    entry.write_bytes(bytes(data))


def truncate(entry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])


def empty(entry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    entry.write_bytes(b"")


def other_map(entry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    other = tmp_path / "other-cache"
    code, _, _ = run(capsys, "visibility", MAPS / "square.yaml", "-e", "0.1", "--cache-dir",
                     other)
    assert code == 0
    shutil.copyfile(only_file(other), entry)


def other_epsilon(entry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    other = tmp_path / "other-cache"
    code, _, _ = run(capsys, "visibility", LAB, "-e", "0.2", "--cache-dir", other)
    assert code == 0
    shutil.copyfile(only_file(other), entry)


def old_version(entry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # A sound file (its checksum matches) whose key says another format version.
    arrays = npz(entry)
    meta = json.loads(str(arrays.pop("meta")[()]))
    meta["version"] = 0
    with entry.open("wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)


@pytest.mark.parametrize(("damage", "says"), [
    (corrupt, r"unreadable|checksum"),
    (truncate, r"unreadable"),
    (empty, r"unreadable"),
    (other_map, r"stale \(differs in map_sha256, robot_radius, cells_sha256\)"),
    (other_epsilon, r"stale \(differs in epsilon, cells_sha256\)"),
    (old_version, r"stale \(differs in version\)"),
], ids=["corrupt", "truncated", "empty", "other-map", "other-epsilon", "old-version"])
def test_visibility_recomputes_a_bad_cache_entry(capsys: pytest.CaptureFixture[str],
                                                 tmp_path: Path, fresh: dict[str, np.ndarray],
                                                 damage: object, says: str) -> None:
    cache = tmp_path / "cache"
    code, _, _ = run(capsys, "visibility", LAB, "-e", "0.1", "--cache-dir", cache)
    assert code == 0
    entry = only_file(cache)
    damage(entry, tmp_path, capsys)  # type: ignore[operator]
    target = tmp_path / "out.npz"
    with warnings.catch_warnings():
        # A truncated entry leaks a file handle (see the test after this one): keep its
        # ResourceWarning from failing this test, or a later one when it is collected.
        warnings.simplefilter("ignore", ResourceWarning)
        code, out, err = run(capsys, "visibility", LAB, "-e", "0.1", "--cache-dir", cache,
                             "-o", target)
        gc.collect()
    assert code == 0
    assert out == ""
    warned = [line for line in err.splitlines() if "warning" in line]
    assert len(warned) == 1, err
    assert re.search(says, " ".join(err.split())), err
    assert "recomputing" in err
    assert "Traceback" not in err
    result = npz(target)
    assert set(result) == set(fresh)
    for key in fresh:
        np.testing.assert_array_equal(result[key], fresh[key], err_msg=key)
    # The entry was rewritten: the next run trusts it.
    assert only_file(cache) == entry
    code, _, err = run(capsys, "visibility", LAB, "-e", "0.1", "--cache-dir", cache)
    assert code == 0
    assert "warning" not in err and squash(f"(cache {entry})") in squash(err)


def test_visibility_truncated_cache_closes_the_file(capsys: pytest.CaptureFixture[str],
                                                    tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    assert run(capsys, "visibility", LAB, "-e", "0.1", "--cache-dir", cache)[0] == 0
    truncate(only_file(cache), tmp_path, capsys)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResourceWarning)
        code, _, err = run(capsys, "visibility", LAB, "-e", "0.1", "--cache-dir", cache)
        gc.collect()
    assert code == 0 and "warning" in err
    leaks = [str(w.message) for w in caught if issubclass(w.category, ResourceWarning)]
    assert leaks == []


@pytest.mark.parametrize(("offset", "value"), [(6, 0xFF), (8, 0x01), (10, 0xFF)],
                         ids=["version-needed", "encrypted-flag", "compression-method"])
def test_visibility_recomputes_a_cache_with_a_corrupt_directory(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, offset: int, value: int) -> None:
    cache = tmp_path / "cache"
    assert run(capsys, "visibility", LAB, "-e", "0.1", "--cache-dir", cache)[0] == 0
    entry = only_file(cache)
    data = bytearray(entry.read_bytes())
    header = data.find(b"PK\x01\x02")  # the first central directory header
    data[header + offset] |= value
    entry.write_bytes(bytes(data))
    code, _, err = run(capsys, "visibility", LAB, "-e", "0.1", "--cache-dir", cache)
    assert code == 0
    assert "warning" in err


def test_visibility_no_cache_writes_nothing(capsys: pytest.CaptureFixture[str],
                                            tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    target = tmp_path / "out.npz"
    code, out, err = run(capsys, "visibility", LAB, "-e", "0.1", "--no-cache", "--cache-dir",
                         cache, "-o", target)
    assert code == 0
    assert out == ""
    assert "(computed)" in err
    assert not cache.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.npz"]


def test_visibility_no_cache_ignores_a_valid_entry(capsys: pytest.CaptureFixture[str],
                                                   tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    assert run(capsys, "visibility", LAB, "-e", "0.1", "--cache-dir", cache)[0] == 0
    entry = only_file(cache)
    before = entry.stat().st_mtime_ns, entry.read_bytes()
    code, _, err = run(capsys, "visibility", LAB, "-e", "0.1", "--cache-dir", cache, "--no-cache")
    assert code == 0
    assert "(computed)" in err
    assert (entry.stat().st_mtime_ns, entry.read_bytes()) == before


def test_visibility_output_npz(capsys: pytest.CaptureFixture[str],
                               fresh: dict[str, np.ndarray]) -> None:
    code, out, _ = run(capsys, "discretize", LAB, "-e", "0.1", "--json")
    n = json.loads(out)["cells"]
    assert {"offsets", "lo", "hi", "target", "normal_angle", "cells_length"} <= set(fresh)
    assert len(fresh["offsets"]) == n + 1
    assert len(fresh["cells_length"]) == n
    assert fresh["offsets"][0] == 0 and fresh["offsets"][-1] == len(fresh["lo"])
    assert np.all(fresh["lo"] < fresh["hi"])
    assert np.all((fresh["target"] >= 0) & (fresh["target"] < n))


def test_visibility_unwritable_cache_dir_warns(capsys: pytest.CaptureFixture[str],
                                               tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    code, out, err = run(capsys, "visibility", LAB, "-e", "0.1", "--cache-dir", blocker)
    assert code == 0
    assert out == ""
    assert "warning" in err
    assert "could not write the visibility cache" in " ".join(err.split())
    assert blocker.read_text() == ""


# ---------------------------------------------------------------------------- track


def track(capsys: pytest.CaptureFixture[str], cache: Path, *extra: object,
          map_file: object = LAB) -> tuple[int, str, str]:
    return run(capsys, "track", map_file, "--headings", HEADINGS, "--json", "-e", "0.1",
               "--cache-dir", cache, *extra)


def test_track_json_lines(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, _ = track(capsys, tmp_path / "cache")
    assert code == 0
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == 3
    code, cells_out, _ = run(capsys, "discretize", LAB, "-e", "0.1", "--json")
    mids = json.loads(cells_out)["cell_data"]["mid"]
    for k, (row, heading) in enumerate(zip(rows, [1.5708, 0.0, -1.5708], strict=True), start=1):
        assert set(row) == {"stage", "heading", "entropy", "peak", "cell", "point"}
        assert row["stage"] == k
        assert row["heading"] == heading
        assert 0 < row["peak"] <= 1
        assert isinstance(row["cell"], int) and 0 <= row["cell"] < len(mids)
        assert row["point"] == pytest.approx(mids[row["cell"]], abs=1e-9)
        assert math.isfinite(row["entropy"])
    # Driving shrinks the uniform belief: the entropy falls over the three stages.
    assert rows[-1]["entropy"] < rows[0]["entropy"]


def test_track_table_output(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, _ = run(capsys, "track", LAB, "--headings", HEADINGS, "-e", "0.1",
                       "--cache-dir", tmp_path / "cache")
    assert code == 0
    assert "belief after each stage" in out
    assert "1.5708" in out and "-1.5708" in out
    assert "{" not in out


def test_track_map_from_stdin(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                              monkeypatch: pytest.MonkeyPatch) -> None:
    code, expected, _ = track(capsys, tmp_path / "cache")
    assert code == 0
    stdin = io.TextIOWrapper(io.BytesIO(LAB.read_bytes()), encoding="utf-8")
    monkeypatch.setattr(sys, "stdin", stdin)
    code, out, err = track(capsys, tmp_path / "cache2", map_file="-")
    assert code == 0, err
    assert out == expected and len(out.splitlines()) == 3


def test_track_map_from_real_stdin(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, expected, _ = track(capsys, tmp_path / "cache")
    assert code == 0
    proc = subprocess.run(
        [sys.executable, "-m", "blindloc.cli", "track", "-", "--headings", HEADINGS, "--json",
         "-e", "0.1", "--cache-dir", str(tmp_path / "cache2")],
        input=LAB.read_bytes(), capture_output=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.decode() == expected


def test_track_headings_from_stdin(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                   monkeypatch: pytest.MonkeyPatch) -> None:
    code, expected, _ = track(capsys, tmp_path / "cache")
    assert code == 0
    monkeypatch.setattr(sys, "stdin", io.StringIO("1.5708\n0\n-1.5708\n"))
    code, out, _ = run(capsys, "track", LAB, "--headings", "-", "--json", "-e", "0.1",
                       "--cache-dir", tmp_path / "cache")
    assert code == 0
    assert out == expected


@pytest.mark.parametrize(("args", "says"), [
    (["--headings", "1,x"], "--headings: expected comma-separated numbers"),
    (["--headings", "nan"], "--headings: expected finite numbers"),
    (["--headings", "1,inf"], "--headings: expected finite numbers"),
    (["--headings", ","], "--headings: expected finite numbers"),
    (["--headings", "1", "--start", "2"], "--start must be boundary, anywhere or a point X,Y"),
    (["--headings", "1", "--start-region", "0,0,1"], "--start-region: expected 4 numbers"),
    (["--headings", "1", "--start", "1,1", "--start-region", "0,0,1,1"], "not both"),
    (["--headings", "1", "--start", "2,0.17"], "from the boundary of the configuration space"),
], ids=["not-a-number", "nan", "inf", "empty", "start", "region", "both-starts",
        "start-inside-a-pillar"])
def test_track_bad_values(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                          args: list[str], says: str) -> None:
    code, out, err = run(capsys, "track", LAB, *args, "-e", "0.1", "--cache-dir",
                         tmp_path / "cache")
    assert code == 1
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and says in lines[0]


def test_track_map_and_headings_both_from_stdin(capsys: pytest.CaptureFixture[str],
                                                tmp_path: Path) -> None:
    code, out, err = run(capsys, "track", "-", "--headings", "-", "--cache-dir", tmp_path)
    assert code == 1
    assert out == ""
    assert err.startswith("error: ")
    assert "only one of the map, --headings and --durations can come from stdin" in err


def test_track_known_start(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    _, uniform, _ = track(capsys, cache)
    code, out, _ = track(capsys, cache, "--start", "1.5,0.17", "--sigma", "0")
    assert code == 0
    rows = [json.loads(line) for line in out.splitlines()]
    # All mass starts on the cell nearest (1.5, 0.17), beside the pillar notch (x <= 1.63);
    # with no heading error, driving north puts all of it on the north wall of C (3.6 - 0.17).
    assert rows[0]["peak"] == 1.0
    assert rows[0]["point"][1] == pytest.approx(3.43, abs=1e-9)
    assert 1.4 < rows[0]["point"][0] < 1.63
    assert out != uniform
    code, out, _ = track(capsys, cache, "--start", "1.5,0.17")
    first = json.loads(out.splitlines()[0])
    assert first["peak"] > 0.5 > json.loads(uniform.splitlines()[0])["peak"]


def test_track_start_region(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    _, uniform, _ = track(capsys, cache)
    code, out, _ = track(capsys, cache, "--start-region", "0,0,1.5,0.5")
    assert code == 0
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == 3
    assert rows[0]["peak"] > json.loads(uniform.splitlines()[0])["peak"]


def test_track_is_deterministic(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    first = track(capsys, cache)  # computes and caches
    second = track(capsys, cache)  # reads the cache
    third = track(capsys, cache, "--no-cache")
    assert first[0] == second[0] == third[0] == 0
    assert first[1] == second[1] == third[1]
    assert first[1].count("\n") == 3


# ---------------------------------------------------------------------------- help


@pytest.mark.parametrize(("cmd", "words"), [
    ([], ["metres", "radians", "Exit codes"]),
    (["discretize"], ["metres", "--epsilon", "--robot-radius"]),
    (["visibility"], ["metres", "--cache-dir", "--no-cache"]),
    (["track"], ["metres", "radians", "--headings"]),
], ids=["root", "discretize", "visibility", "track"])
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help(capsys: pytest.CaptureFixture[str], cmd: list[str], words: list[str],
              flag: str) -> None:
    code, out, _ = run(capsys, *cmd, flag)
    assert code == 0
    assert "Usage" in out
    for word in words:
        assert word in out, word


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from blindloc import __version__

    code, out, _ = run(capsys, "--version")
    assert code == 0
    assert out == f"blindloc {__version__}\n"


def test_track_unknown_entropy_is_bad_input(capsys: pytest.CaptureFixture[str],
                                            tmp_path: Path) -> None:
    code, out, err = run(capsys, "track", LAB, "-u", "1", "--entropy", "shannon",
                         "--cache-dir", tmp_path)
    assert code == 1 and out == "" and "shannon" in err


@pytest.mark.parametrize("command", ["discretize", "visibility"])
def test_unwritable_output_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                       command: str) -> None:
    (tmp_path / "afile").write_text("x")
    cache = ["--cache-dir", tmp_path / "c"] if command == "visibility" else []
    code, out, err = run(capsys, command, LAB, "-e", "0.1", *cache,
                         "-o", tmp_path / "afile" / "out.npz")
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert code == 1 and len(lines) == 1 and "cannot write" in lines[0]
    assert "Traceback" not in err


def test_output_files_follow_the_umask(capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        assert run(capsys, "discretize", LAB, "-e", "0.1", "-o", tmp_path / "c.npz")[0] == 0
    finally:
        os.umask(old)
    assert (tmp_path / "c.npz").stat().st_mode & 0o777 == 0o644


def test_closed_pipe_exits_141_quietly(tmp_path: Path) -> None:
    # 1500 stages print 175 kB, more than twice what the pipe and stdout's buffer hold: the
    # command is still writing when the reader goes away.
    with subprocess.Popen(
            [sys.executable, "-m", "blindloc.cli", "track", str(LAB), "-e", "0.1", "--json",
             "--cache-dir", str(tmp_path), "-u", ",".join(["0.5"] * 1500)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        assert proc.stdout is not None and proc.stderr is not None
        proc.stdout.readline()
        proc.stdout.close()
        assert proc.wait(timeout=120) == 141
        assert proc.stderr.read() == b""


def test_sigma_out_of_range_is_bad_input(capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path) -> None:
    code, out, err = run(capsys, "track", LAB, "-u", "0", "--sigma", "inf",
                         "--cache-dir", tmp_path)
    assert code == 1 and out == "" and "--sigma" in err


@pytest.mark.parametrize("path", sorted(MAPS.glob("*.yaml")), ids=lambda p: p.stem)
def test_track_on_every_shipped_map(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                    path: Path) -> None:
    code, out, _ = run(capsys, "track", path, "-u", "0.3,1.9,-1.2,2.8", "--json",
                       "--cache-dir", tmp_path)
    rows = [json.loads(line) for line in out.splitlines()]
    assert code == 0 and [r["stage"] for r in rows] == [1, 2, 3, 4]
    assert all(0 < r["peak"] <= 1 for r in rows)


def test_the_docs_track_output_is_what_track_prints(capsys: pytest.CaptureFixture[str],
                                                    tmp_path: Path) -> None:
    readme = (MAPS.parent / "docs" / "cli.md").read_text()
    shown = next(line for line in readme.splitlines() if line.startswith('{"stage": 7'))
    code, out, _ = run(capsys, "track", LAB, "--headings",
                       "-1.5708,0,0,-1.8326,0.2618,-1.8326,0.2618", "--json",
                       "--cache-dir", tmp_path)
    assert code == 0 and out.splitlines()[-1] == shown


# The office's plan is checked the same way by test_plan_says_each_phase_once_in_a_log, which
# makes it anyway (the longest plan of the suite, made once).
@pytest.mark.parametrize("path", [p for p in sorted(MAPS.glob("*.yaml")) if p.stem != "office"],
                         ids=lambda p: p.stem)
def test_plan_every_shipped_map_writes_a_conforming_plan(capsys: pytest.CaptureFixture[str],
                                                          tmp_path: Path, path: Path) -> None:
    from blindloc.planning.planio import missing_fields

    target = tmp_path / "plan.json"
    code, out, err = run(capsys, "plan", path, "-o", target, "--cache-dir", tmp_path / "c",
                         "--max-steps", "40")
    doc = json.loads(target.read_text())
    assert missing_fields(doc) == []
    assert code == (0 if doc["result"]["localized"] else 3)
    assert out == "" and "stages" in err
    assert len(doc["steps"]) <= 40


def test_plan_to_stdout_is_byte_identical_across_runs(capsys: pytest.CaptureFixture[str],
                                                      tmp_path: Path) -> None:
    args = ("plan", MAPS / "square.yaml", "--cache-dir", tmp_path, "-q")
    first = run(capsys, *args)
    second = run(capsys, *args, "--no-cache")
    assert first[0] == second[0] == 0 and first[1] == second[1]
    assert json.loads(first[1])["format"] == "blindloc.plan/1"


def test_plan_that_stops_short_exits_3(capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    code, out, err = run(capsys, "plan", MAPS / "square.yaml", "--max-steps", "2",
                         "--cache-dir", tmp_path)
    assert code == 3 and json.loads(out)["result"]["localized"] is False
    assert "NOT localized" in err


@pytest.mark.parametrize(("args", "says"), [
    (["--alpha", "0.7"], "alpha must lie in"),
    (["--alpha", "0"], "alpha must lie in"),
    (["--epsilon", "0"], "--epsilon must be a positive"),
    (["--sigma", "-1"], "--sigma must be"),
    (["--entropy", "shannon"], "--entropy must be"),
    (["--alphas", "0.1,x"], "--alphas"),
    (["--jobs", "-1"], "--jobs"),
    (["--search", "astar"], "--search must be"),
    (["--initial-heading-sigma", "-0.1"], "--initial-heading-sigma must be a number"),
    (["--initial-heading-sigma", "nan"], "--initial-heading-sigma must be a number"),
    (["--initial-heading-sigma", "1"], "in [0, 0.5]"),
    (["--start", "middle"], "--start must be boundary or anywhere"),
    (["--goal", "2"], "--goal: expected 2 numbers"),
    (["--goal", "5,5"], "lies inside an obstacle or outside the map"),
    (["--goal", "nan,2"], "--goal: expected finite numbers"),
    (["--time-limit", "-1"], "--time-limit must be >= 0"),
    (["--time-limit", "nan"], "--time-limit must be >= 0"),
], ids=["alpha-high", "alpha-zero", "epsilon", "sigma", "entropy", "alphas", "jobs", "search",
        "initial-sigma-negative", "initial-sigma-nan", "initial-sigma-large", "start",
        "goal-one-number", "goal-outside", "goal-not-a-number", "time-limit-negative",
        "time-limit-nan"])
def test_plan_bad_values_are_one_line_exit_1(capsys: pytest.CaptureFixture[str],
                                             tmp_path: Path, args: list[str],
                                             says: str) -> None:
    code, out, err = run(capsys, "plan", MAPS / "square.yaml", "--cache-dir", tmp_path, *args)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 1 and out == "" and len(lines) == 1 and says in lines[0]


def test_plan_with_the_rooms_search(capsys: pytest.CaptureFixture[str],
                                    tmp_path: Path) -> None:
    code, out, err = run(capsys, "plan", MAPS / "two-holes.yaml", "--search", "rooms",
                         "--cache-dir", tmp_path)
    doc = json.loads(out)
    assert code == 0 and doc["result"]["localized"] and doc["planner"]["search"] == "rooms"
    assert doc["result"]["probability"] >= 0.95 and "stages" in err


def test_plan_from_anywhere_with_a_rough_heading_holds_in_simulation(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    plan = tmp_path / "plan.json"
    code, _, err = run(capsys, "plan", LAB, "--start", "anywhere", "--initial-heading-sigma",
                       "0.05", "-o", plan, "--cache-dir", tmp_path)
    doc = json.loads(plan.read_text())
    assert code == 0, err
    assert doc["start"] == "anywhere" and doc["initial_heading_sigma"] == 0.05
    # simulate starts the robots where the plan says: anywhere, heading off by N(0, 0.05^2).
    code, out, _ = run(capsys, "simulate", plan, "--map", LAB, "--trials", "20000", "--json",
                       "--cache-dir", tmp_path)
    report = json.loads(out)
    assert code == 0 and report["start"] == "anywhere"
    assert report["initial_heading_sigma"] == 0.05 and not report["prediction"]["recomputed"]
    assert report["success"] >= 0.95
    assert abs(report["success"] - doc["result"]["probability"]) <= 0.01
    # The same plan run from the boundary with an exact heading is another prediction.
    code, out, _ = run(capsys, "simulate", plan, "--map", LAB, "--trials", "2000", "--json",
                       "--start", "boundary", "--initial-heading-sigma", "0",
                       "--cache-dir", tmp_path)
    report = json.loads(out)
    assert report["prediction"]["recomputed"] and report["start"] == "boundary"


def test_plan_to_a_goal_ends_on_the_goal_cell(capsys: pytest.CaptureFixture[str],
                                              tmp_path: Path) -> None:
    from blindloc.belief.cell import nearest_cell
    from blindloc.world import load

    plan = tmp_path / "plan.json"
    # The lab's corner at the foot of its L-shaped block, 0.1 m inside the wall: the
    # robot's centre reaches no nearer than 0.17 m, so the goal moves to the corner of C.
    code, _, err = run(capsys, "plan", LAB, "--goal", "4.9,2.5", "-o", plan,
                       "--cache-dir", tmp_path)
    doc = json.loads(plan.read_text())
    assert code == 0, err
    goal = (4.83, 2.43)
    assert "moved to (4.830, 2.430)" in err
    cell, _ = nearest_cell(load(LAB, cache=False).cells, goal)
    assert doc["result"]["goal"] == pytest.approx(goal) and doc["result"]["cell"] == cell
    assert doc["result"]["point"] == pytest.approx(goal) and "goal" in err
    # A corner goal is reached by pushes alone: no drive stopped by the clock.
    assert all("distance" not in st for st in doc["steps"])
    code, out, _ = run(capsys, "simulate", plan, "--map", LAB, "--trials", "20000", "--json",
                       "--cache-dir", tmp_path)
    assert code == 0 and json.loads(out)["success"] >= 0.95
    # A goal in a pillar of the two-holes room is refused in one line.
    code, out, err = run(capsys, "plan", MAPS / "two-holes.yaml", "--goal", "2.4,2.0",
                         "--cache-dir", tmp_path)
    assert code == 1 and out == "" and len(err.strip().splitlines()) == 1
    assert "inside an obstacle" in err


def test_track_from_anywhere_is_the_push_forward(capsys: pytest.CaptureFixture[str],
                                                 tmp_path: Path) -> None:
    from blindloc.belief.cell import peak
    from blindloc.belief.interior import anywhere_belief
    from blindloc.world import load

    code, out, _ = run(capsys, "track", LAB, "--headings", "1.5708,0", "--start", "anywhere",
                       "--json", "--cache-dir", tmp_path)
    rows = [json.loads(line) for line in out.splitlines()]
    assert code == 0 and len(rows) == 2
    cells = load(LAB, cache=False).cells
    cell, mass = peak(anywhere_belief(cells, 1.5708, 0.01, stages=2).marginal())
    assert rows[0]["cell"] == cell and rows[0]["peak"] == pytest.approx(mass, abs=1e-9)
    # Within a box: only the walls the box's robots can reach hold mass.
    code, out, _ = run(capsys, "track", LAB, "--headings", "1.5708", "--start", "anywhere",
                       "--start-region", "1,1,2,2", "--json", "--cache-dir", tmp_path)
    row = json.loads(out)
    assert code == 0 and 1 <= row["point"][0] <= 2 and row["point"][1] > 3


def test_plan_unreadable_map(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, err = run(capsys, "plan", tmp_path / "nope.yaml", "--cache-dir", tmp_path)
    assert code == 1 and "nope.yaml" in err and "Traceback" not in err


def test_readme_python_example_prints_what_it_says(capsys: pytest.CaptureFixture[str],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    readme = (MAPS.parent / "README.md").read_text()
    code = readme.split("## Python API", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(MAPS.parent)
    exec(compile(code, "README.md", "exec"), {})
    printed = capsys.readouterr().out.splitlines()[-1].split()
    said = code.strip().splitlines()[-1].split("# ", 1)[1].split()
    # The comment shows each printed value's leading digits, cut with "...".
    assert len(printed) == len(said)
    for value, shown in zip(printed, said, strict=True):
        head, cut, tail = shown.partition("...")
        assert (value.startswith(head) and value.endswith(tail)) if cut else value == shown, \
            (value, shown)


def test_plan_says_each_phase_once_in_a_log(capsys: pytest.CaptureFixture[str],
                                            tmp_path: Path) -> None:
    from blindloc.planning.planio import missing_fields

    # two-holes goes through the office's phases (the rooms search over 4 rooms, then a
    # corner, verification, robustness) in a fifth of its time.
    def phases() -> tuple[int, list[str]]:
        code, out, err = run(capsys, "plan", MAPS / "two-holes.yaml", "--cache-dir", tmp_path)
        doc = json.loads(out)
        # A conforming plan, as for every other shipped map.
        assert missing_fields(doc) == [] and doc["result"]["localized"] is True
        assert len(doc["steps"]) <= 40 and "stages" in err
        return code, [line for line in err.splitlines() if line.startswith("planning, ")]

    code, first = phases()
    assert code == 0 and first[0] == "planning, rooms search: transitions at 64 headings"
    assert all(a != b for a, b in zip(first, first[1:], strict=False))
    assert not any("sweep" in p for p in first)
    assert "planning, rooms search: into one of 4 rooms (beam width 10)" in first
    assert any(p.startswith("planning, verifying a plan of ") for p in first)
    # The second plan reads the rooms search's transitions, rooms and stages from the cache.
    code, again = phases()
    assert code == 0 and not any("transitions" in p or "expected stages" in p for p in again)
    assert len(again) < len(first)
    # Quiet means silent, from an empty cache too.
    code, _, err = run(capsys, "plan", MAPS / "two-holes.yaml", "--cache-dir", tmp_path / "q",
                       "-q")
    assert code == 0 and err == ""
