"""The robot profile: one file for a robot's numbers, read by every command (issue 26)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import pytest
import typer
import yaml

from blindloc import load
from blindloc.cli import main
from blindloc.cli.app import app
from blindloc.errors import InputError
from blindloc.robot import oi
from blindloc.robot.emulator import Emulator, Pose, PtyServer
from blindloc.robot.profile import RobotProfile, calibrated, nominal, parse_profile
from tests.test_robot import FakeClock, virtual_link

ROOT = Path(__file__).resolve().parent.parent
MAPS = ROOT / "maps"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")

#: Every robot quantity's one option name, and its metavar.
ROBOT_OPTIONS = {"--robot": "FILE", "--robot-radius": "M", "--sigma": "RAD",
                 "--bias-sigma": "F", "--drive-speed": "M/S", "--speed-sigma": "F",
                 "--latency": "S", "--latency-sigma": "S", "--clock-resolution": "S",
                 "--baud": "auto|default|115200|57600|19200"}


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, ANSI.sub("", out), ANSI.sub("", err)


def test_the_shipped_profiles_are_their_models_nominal_robot() -> None:
    for name in ("create2", "roomba500"):
        path = ROOT / "robots" / f"{name}.yaml"
        p = parse_profile(path.read_text(), str(path))
        assert p.model == name and p.baud == oi.MODELS[name].baud and p.radius == 0.17
        # The numbers every command assumed before profiles existed.
        assert (p.sigma, p.drive_speed, p.speed_sigma, p.latency, p.latency_sigma,
                p.clock_resolution, p.bias_sigma) == (0.01, 0.2, 0.03, 0.1, 0.05, 0.015, 0.0)
        again = parse_profile(yaml.safe_dump(p.to_dict()), "again.yaml")
        assert again == p


@pytest.mark.parametrize(("text", "message"), [
    ("format: blindloc.robot/1\nsigma: -0.1\n", "r.yaml:2: sigma must be a number in 0..10"),
    ("format: blindloc.robot/1\nmodel: create2\ndrive_speed: fast\n",
     "r.yaml:3: drive_speed must be a number"),
    ("format: blindloc.robot/1\nsigma: 0.01\nsigma: 0.02\n", "r.yaml:3: duplicate key 'sigma'"),
    ("format: blindloc.robot/1\nsigmaa: 0.01\n", "r.yaml:2: sigmaa: unknown key"),
    ("format: blindloc.robot/1\nmodel: roomba9000\n", "r.yaml:2: model must be one of"),
    ("format: blindloc.robot/1\nbaud: 9600\n", "r.yaml:2: baud must be one of"),
    ("format: blindloc.robot/1\nspeed_sigma: .nan\n", "r.yaml:2: speed_sigma must be a number"),
    ("format: blindloc.map/1\n", "r.yaml:1: not a robot profile"),
    ("- 1\n- 2\n", "r.yaml: not a robot profile"),
    ("format: [\n", "r.yaml:2: not valid YAML"),
])
def test_a_bad_profile_is_refused_naming_the_line(text: str, message: str) -> None:
    with pytest.raises(InputError, match=re.escape(message)):
        parse_profile(text, "r.yaml")


def test_a_new_drive_speed_rescales_the_measured_spin_rate() -> None:
    p = RobotProfile(spin_rate=1.5, drive_speed=0.2)
    assert p.override(drive_speed=0.4).spin_rate == pytest.approx(3.0)
    assert p.override(sigma=None).sigma == p.sigma  # None: not given, the profile's stays
    assert RobotProfile(speed_factor=0.9, drive_speed=0.3).clock_speed == pytest.approx(0.27)


def test_old_calibration_files_load_as_a_profile() -> None:
    spin = parse_profile("format: blindloc.calibration/1\nmodel: roomba500\nspeed: 0.25\n"
                         "angular_rate: 2.0\nseconds: 10\nmeasured_deg: [1146, 1146]\n"
                         "sigma: 0.004\n", "calib.yaml")
    assert (spin.model, spin.drive_speed, spin.spin_rate) == ("roomba500", 0.25, 2.0)
    assert spin.sigma == 0.004 and spin.spin_rate_sigma == 0.0 and spin.bias_sigma == 0.0
    drives = parse_profile("format: blindloc.drive-calibration/1\nspeed: 0.2\n"
                           "drive_speed: 0.19\nspeed_sigma: 0.04\n", "drive.yaml")
    assert drives.speed_factor == pytest.approx(0.95) and drives.speed_sigma == 0.04
    assert drives.clock_speed == pytest.approx(0.19)
    # One spin measures the rate only: the heading error stays what it was.
    one = calibrated(nominal().override(sigma=0.02), {
        "format": "blindloc.calibration/1", "speed": 0.2, "angular_rate": 1.7, "sigma": 0.01,
        "seconds": 14.8, "measured_deg": [1440.0]})
    assert one.sigma == 0.02 and one.spin_rate == 1.7


def _options(command: Any) -> dict[str, tuple[str, bool]]:
    found = {}
    for param in command.params:
        if param.param_type_name == "option":
            for name in param.opts:
                if name.startswith("--"):
                    found[name] = (param.metavar or "", param.hidden)
    return found


def test_every_command_spells_each_robot_quantity_the_same_way() -> None:
    group: Any = typer.main.get_command(app)
    seen = 0
    for name, command in group.commands.items():
        opts = _options(command)
        robot = {o for o in opts if o in ROBOT_OPTIONS and o != "--robot"}
        for flag in robot:
            seen += 1
            assert opts[flag][0] == ROBOT_OPTIONS[flag], (name, flag)
        if opts.get("--model", ("",))[0] == "|".join(oi.MODELS):
            robot.add("--model")  # the robot's generation (elsewhere --model is the belief's)
            # A command that takes any robot quantity takes the profile that holds them all.
            assert "--robot" in opts and not opts["--robot"][1], name
        # The old names are hidden aliases, never shown beside the new ones.
        for old in ("--speed", "--calibration"):
            assert old not in opts or opts[old][1], (name, old)
    assert seen > 20


def test_the_options_override_the_profile_and_the_plan_records_it(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    robot = tmp_path / "robot.yaml"
    robot.write_text("format: blindloc.robot/1\nradius: null\nsigma: 0.02\nbias_sigma: 0.0\n"
                     "latency: 0.3\n")
    plan = tmp_path / "plan.json"
    code, _, err = run(capsys, "plan", MAPS / "square.yaml", "--robot", robot, "-o", plan,
                       "--verify", 0, "-q", "--no-cache")
    assert code in (0, 3), err
    doc = json.loads(plan.read_text())
    assert doc["model"]["sigma"] == 0.02 and doc["robot"]["sigma"] == 0.02
    assert doc["robot"]["radius"] == 0.0 and doc["robot"]["latency"] == 0.3
    code, _, err = run(capsys, "plan", MAPS / "square.yaml", "--robot", robot, "--sigma",
                       0.015, "-o", plan, "--verify", 0, "-q", "--no-cache")
    doc = json.loads(plan.read_text())
    assert doc["model"]["sigma"] == 0.015 == doc["robot"]["sigma"]
    # simulate needs no --robot: the plan's robot is simulated, options still override it.
    code, out, err = run(capsys, "simulate", plan, "--map", MAPS / "square.yaml", "--json",
                         "--trials", 200, "--no-cache")
    assert json.loads(out)["sigma"] == 0.015, err
    code, out, _ = run(capsys, "simulate", plan, "--map", MAPS / "square.yaml", "--json",
                       "--trials", 200, "--no-cache", "--sigma", 0.03)
    report = json.loads(out)
    assert report["sigma"] == 0.03 and report["prediction"]["recomputed"]
    # A plan made without a profile records none: default plans are as they were.
    code, _, _ = run(capsys, "plan", MAPS / "square.yaml", "-o", plan, "--verify", 0, "-q",
                     "--no-cache")
    assert "robot" not in json.loads(plan.read_text())
    # A profile of another radius cannot run a plan made on another C-space.
    code, _, err = run(capsys, "simulate", plan, "--map", MAPS / "square.yaml", "--robot",
                       "create2", "--no-cache")
    assert code == 1 and "radius 0.17 m differs from the plan's (0 m)" in err


def test_calibrate_plan_simulate_and_execute_online_with_one_profile(
        capsys: pytest.CaptureFixture[str], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The chain a user runs: calibrate on the (emulated) robot, then every command reads the
    # profile. The emulated robot spins 4% fast; the calibration measures it, and the closed
    # loop on the profile's rate ends where its belief says.
    lab = str(MAPS / "lab.yaml")
    plan = tmp_path / "plan.json"
    profile = tmp_path / "robot.yaml"
    clock = FakeClock()
    monkeypatch.setattr("blindloc.cli.calibrate.SystemClock", lambda: clock)
    monkeypatch.setattr("blindloc.cli.robot.SystemClock", lambda: clock)
    world = load(lab, 0.05, None, cache=False)
    emu = Emulator(world.physics, Pose(1.0, 0.17, 0.0), oi.MODELS["create2"], sigma=0.005,
                   seed=5, rate_error=0.04, speed_sigma=0.02, latency=0.05,
                   latency_sigma=0.01, snap=world.snap)
    server = PtyServer(emu, clock.now, 115200).start()
    virtual_link(clock, server, monkeypatch)
    try:
        before = emu.pose.theta
        code, _, err = run(capsys, "calibrate", "--port", server.path, "--turns", 2,
                           "--measured", 720 * 1.04, "--yes", "-o", profile)
        assert code == 0, err
        server.settle()
        # It really turned 4% more than nominal, and the profile says so.
        assert (emu.pose.theta - before) == pytest.approx(4 * math.pi * 1.04, abs=0.02)
        prof = yaml.safe_load(profile.read_text())
        nominal_rate = 2 * 0.2 / oi.MODELS["create2"].wheelbase
        assert prof["spin_rate"] == pytest.approx(1.04 * nominal_rate, rel=1e-4)
        emu.pose.theta = 0.0  # put it back facing the initial heading, as a user would
        code, _, err = run(capsys, "plan", lab, "--robot", profile, "-o", plan, "-q")
        assert code == 0, err
        assert json.loads(plan.read_text())["robot"]["spin_rate"] == prof["spin_rate"]
        code, out, err = run(capsys, "simulate", plan, "--map", lab, "--json", "--trials",
                             2000)
        assert code == 0 and json.loads(out)["success"] >= 0.95, err
        log = tmp_path / "run.jsonl"
        code, _, err = run(capsys, "execute", plan, "--online", "--robot", profile, "--map",
                           lab, "--port", server.path, "--yes", "--log", log)
        assert code == 0, err
        server.settle()
    finally:
        server.close()
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert rows and rows[-1]["peak"] >= 0.95
    x, y = rows[-1]["point"]
    assert math.hypot(emu.pose.x - x, emu.pose.y - y) <= 2 * 0.05

