"""The example maps by name: listed with their sizes, found instead of a path, never a file's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import blindloc as bl
from blindloc.cli import main
from blindloc.errors import MapError
from blindloc.world import bundled_maps, maps_dir, resolve_map

ROOT = Path(__file__).resolve().parent.parent


def test_a_checkout_lists_its_maps_folder_with_sizes() -> None:
    assert maps_dir() == ROOT / "maps"
    found = {m.name: m for m in bundled_maps()}
    on_disk = {p.stem for p in (ROOT / "maps").glob("*.yaml")} | \
        {p.parent.name for p in (ROOT / "maps").glob("*/map.yaml")}
    assert set(found) == on_disk
    lab, arena = found["lab"], found["turtlebot3-world"]
    assert (lab.kind, lab.width, lab.height) == ("polygon", pytest.approx(5.0),
                                                 pytest.approx(4.2))
    assert lab.nbytes == (ROOT / "maps" / "lab.yaml").stat().st_size
    # A ROS map's extent is its grid's: 384 pixels of 5 cm.
    assert arena.kind == "ROS grid" and arena.width == pytest.approx(19.2)
    assert arena.nbytes > (ROOT / "maps" / "turtlebot3-world" / "map.pgm").stat().st_size


def test_a_name_is_the_example_map_unless_a_file_has_it(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert resolve_map("lab") == str(ROOT / "maps" / "lab.yaml")
    assert resolve_map("turtlebot3-world") == str(ROOT / "maps" / "turtlebot3-world" / "map.yaml")
    assert resolve_map("-") == "-" and resolve_map("sub/lab") == "sub/lab"
    assert bl.load("lab", cache=False).map.sha256 == \
        bl.load(ROOT / "maps" / "lab.yaml", cache=False).map.sha256
    (tmp_path / "lab").write_text((ROOT / "maps" / "square.yaml").read_text())
    assert resolve_map("lab") == "lab" and bl.load("lab", cache=False).map.name == "square"
    with pytest.raises(MapError, match="no example map has that name"):
        bl.load("lba", cache=False)


def test_maps_prints_a_table_or_json_lines(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["maps"]) == 0
    table = capsys.readouterr()[0]
    assert "office" in table and "12.0 x 8.0" in table and "ROS grid" in table
    assert main(["maps", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr()[0].splitlines()]
    assert [r["name"] for r in rows] == sorted(r["name"] for r in rows)
    assert all(Path(r["path"]).is_file() for r in rows)


def test_demo_refuses_a_missing_folder(capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    assert main(["demo", "--out-dir", str(tmp_path / "no")]) == 1
    err = capsys.readouterr()[1]
    assert "no such directory" in err and "Traceback" not in err
