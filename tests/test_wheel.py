"""The wheel works on its own: built, installed into a fresh venv outside the checkout, run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def run(*args: str | Path, cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600, check=False)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # python -m build as a user runs it (the sdist, then the wheel from the sdist), with the
    # build backend the lock installed: no index is asked for anything.
    out = tmp_path_factory.mktemp("dist")
    done = run(sys.executable, "-m", "build", "--no-isolation", "--outdir", out, ROOT,
               cwd=ROOT, env=dict(os.environ))
    assert done.returncode == 0, done.stderr
    (found,) = out.glob("blindloc-*.whl")
    return found


def test_the_wheel_carries_the_example_maps_the_checkout_has(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {f"blindloc/maps/{p.relative_to(ROOT / 'maps').as_posix()}"
               for p in (ROOT / "maps").rglob("*") if p.is_file()}
    assert shipped and shipped <= names
    assert {"blindloc/maps/turtlebot3-world/SOURCE.md", "blindloc/maps/willow-garage/map.pgm",
            "blindloc/maps/lab.yaml", "blindloc/robots/create2.yaml",
            "blindloc/robots/roomba500.yaml"} <= names
    assert not any(n.startswith(("tests/", "maps/", "robots/", "benchmarks/")) for n in names)


def test_an_installed_wheel_runs_outside_the_checkout(wheel: Path, tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    assert run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp_path,
               env=dict(os.environ)).returncode == 0
    bin_dir = venv / "bin"
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache"), "PYTHONNOUSERSITE": "1"}
    env.pop("PYTHONPATH", None)
    installed = run(sys.executable, "-m", "pip", "--python", bin_dir / "python", "install",
                    "--no-deps", "--no-index", "--quiet", wheel, cwd=tmp_path, env=env)
    assert installed.returncode == 0, installed.stderr
    # The dependencies are this venv's (a path entry, not an install: .pth files there, such
    # as the editable checkout's, are not read), so blindloc itself is the wheel's alone.
    site = Path(run(bin_dir / "python", "-c", "import sysconfig; print(sysconfig.get_path("
                    "'purelib'))", cwd=tmp_path, env=env).stdout.strip())
    (site / "deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    where = run(bin_dir / "python", "-c", "import blindloc; print(blindloc.__file__)",
                cwd=tmp_path, env=env)
    assert Path(where.stdout.strip()).is_relative_to(venv), where.stderr

    version = run(bin_dir / "blindloc", "--version", cwd=tmp_path, env=env)
    assert version.returncode == 0 and version.stdout.startswith("blindloc ")
    listed = run(bin_dir / "blindloc", "maps", "--json", cwd=tmp_path, env=env)
    maps = {m["name"]: m for m in map(json.loads, listed.stdout.splitlines())}
    assert listed.returncode == 0 and {"lab", "office", "turtlebot3-world",
                                       "willow-garage"} <= set(maps)
    assert all(Path(m["path"]).is_relative_to(venv) for m in maps.values())
    assert maps["lab"]["width"] == pytest.approx(5.0) and maps["lab"]["bytes"] > 0
    # A ROS map by name (its image is found beside its yaml inside the package), and a
    # shipped robot profile by name, its radius overridden.
    small = run(bin_dir / "blindloc", "discretize", "turtlebot3-world", "--json", "--robot",
                "roomba500", "-r", "0.3", cwd=tmp_path, env=env)
    assert small.returncode == 0, small.stderr
    assert json.loads(small.stdout)["robot_radius"] == 0.3
    assert json.loads(small.stdout)["cells"] > 100

    shown = run(bin_dir / "blindloc", "demo", "--trials", "2000", cwd=tmp_path, env=env)
    assert shown.returncode == 0, shown.stderr
    plan = json.loads((tmp_path / "lab-plan.json").read_text())
    assert plan["result"]["localized"] is True and plan["format"] == "blindloc.plan/1"
    assert (tmp_path / "lab-plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "success (within epsilon of the target)" in shown.stdout
    assert shown.stdout.startswith(f"plan: {len(plan['steps'])} stages")
    # What a newcomer mistypes: one line, naming the command that lists the maps.
    wrong = run(bin_dir / "blindloc", "plan", "lba", cwd=tmp_path, env=env)
    assert wrong.returncode == 1 and "blindloc maps lists them" in wrong.stderr
    assert "Traceback" not in wrong.stderr
