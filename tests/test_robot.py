"""The robot: protocol bytes against the spec's golden vectors, the driver against the emulator."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from blindloc.cli import main
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.planning import Settings, plan_map
from blindloc.planning.planio import dumps
from blindloc.robot import oi
from blindloc.robot.driver import LinkError, Roomba, SafetyAbort, open_port, run_plan
from blindloc.robot.emulator import Emulator, Pose, PtyServer

MAPS = Path(__file__).resolve().parent.parent / "maps"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
CREATE2 = oi.MODELS["create2"]


# -- bytes ---------------------------------------------------------------------------------

def test_drive_golden_vector_and_special_radii() -> None:
    assert oi.drive(-200, 500) == bytes([137, 255, 56, 1, 244])
    assert oi.drive(200, oi.STRAIGHT) == bytes([137, 0, 200, 128, 0])
    assert oi.drive(100, oi.SPIN_LEFT) == bytes([137, 0, 100, 0, 1])
    assert oi.drive(100, oi.SPIN_RIGHT) == bytes([137, 0, 100, 255, 255])
    assert oi.stop() == bytes([137, 0, 0, 0, 0])
    assert oi.query(7) == bytes([142, 7]) and oi.pause_stream() == bytes([150, 0])
    assert oi.baud(57600) == bytes([129, 10]) and oi.baud(115200) == bytes([129, 11])
    for bad in ((501, 0), (0, 2001), (0, -2001)):
        with pytest.raises(ValueError):
            oi.drive(*bad)


def test_sensor_decoding() -> None:
    b = oi.bumps(0b0001)
    assert b.right and not b.left and b.bumped and not b.dropped
    assert oi.bumps(0b0010).left and oi.bumps(0b0011).bumped
    assert oi.bumps(0b0100).drop_right and oi.bumps(0b1000).drop_left
    assert not oi.bumps(0b10000).dropped and oi.bumps(0b10000, sci=True).drop_caster
    g = oi.group1(bytes([2, 0, 0, 1, 0, 0, 0, 0, 0, 0]))
    assert g.bumps.left and g.cliff
    with pytest.raises(ValueError):
        oi.group1(bytes([40] + [0] * 9))
    with pytest.raises(ValueError):
        oi.group1(bytes(9))
    assert oi.GROUP_SIZES == {0: 26, 1: 10, 2: 6, 3: 10, 100: 80}
    assert (oi.MODELS["roomba400"].baud, oi.MODELS["roomba400"].wheelbase) == (57600, 0.258)
    assert (CREATE2.baud, CREATE2.wheelbase) == (115200, 0.235)


GOLDEN = bytes([19, 5, 29, 2, 25, 13, 0, 163])


def test_stream_frame_golden_and_parser() -> None:
    assert oi.stream_frame({29: bytes([2, 25]), 13: bytes([0])}) == GOLDEN
    parser = oi.StreamParser()
    assert list(parser.feed(GOLDEN)) == [{29: bytes([2, 25]), 13: bytes([0])}]


def test_stream_parser_survives_junk_lost_bytes_and_bad_checksums() -> None:
    parser = oi.StreamParser()
    bad = bytearray(GOLDEN)
    bad[-1] ^= 0xFF
    lost = GOLDEN[:3] + GOLDEN[4:]
    data = b"\x00\xff\x13" + bytes(bad) + lost + GOLDEN + b"\x13\x05" + GOLDEN
    frames: list[dict[int, bytes]] = []
    for i in range(0, len(data), 3):   # in pieces, as a serial port delivers them
        frames += parser.feed(data[i:i + 3])
    assert frames == [{29: bytes([2, 25]), 13: bytes([0])}] * 2
    assert parser.dropped > 0


# -- the driver against the emulator, in virtual time --------------------------------------

class FakeClock:
    """Virtual time: sleeping advances it at once (after the emulator caught up)."""

    def __init__(self) -> None:
        self.t = 0.0
        self.settle: Callable[[], None] = lambda: None
        self.hooks: list[Callable[[float], None]] = []

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.settle()
        self.t += max(seconds, 0.0)
        for hook in self.hooks:
            hook(self.t)


def virtual_link(clock: FakeClock, server: PtyServer, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run a driver on ``clock`` against ``server``: each byte it writes is counted, so that
    the clock's jumps wait for exactly those bytes to be handled, not for a quiet link."""
    clock.settle = server.settle
    init = Roomba.__init__

    def counted(self: Roomba, port: Any, model: oi.Model, clock: Any = None,
                sent: Callable[[bytes], None] | None = None) -> None:
        def both(data: bytes) -> None:
            if sent is not None:
                sent(data)
            server.wrote(data)

        init(self, port, model, clock, both)

    # Every driver made from here on (the CLI's too) tells the emulator what it wrote.
    monkeypatch.setattr(Roomba, "__init__", counted)


@pytest.fixture(scope="module")
def lab() -> tuple[object, object, dict[str, object]]:
    world = parse_map((MAPS / "lab.yaml").read_bytes(), str(MAPS / "lab.yaml"))
    cspace = configuration_space(world, 0.05)
    doc = json.loads(dumps(plan_map(world, 0.05, Settings()), world, 0.05))
    return world, cspace, doc


@pytest.fixture
def rig(lab: tuple[object, object, dict[str, object]], request: pytest.FixtureRequest,
        monkeypatch: pytest.MonkeyPatch
        ) -> Iterator[tuple[Emulator, PtyServer, Roomba, FakeClock, list[bytes]]]:
    _, cspace, _ = lab
    options = getattr(request, "param", {})
    clock = FakeClock()
    emu = Emulator(cspace, Pose(1.0, 0.17, 0.0), CREATE2,  # type: ignore[arg-type]
                   sigma=options.get("sigma", 0.0), seed=options.get("seed", 1),
                   bumper=options.get("bumper", True))
    server = PtyServer(emu, clock.now, options.get("robot_baud", 115200),
                       stale=options.get("stale", False)).start()
    virtual_link(clock, server, monkeypatch)
    sent: list[bytes] = []
    robot = Roomba(open_port(server.path, options.get("baud", 115200), timeout=2.0), CREATE2,
                   clock, sent=sent.append)
    yield emu, server, robot, clock, sent
    robot.close()
    server.close()


RATE = 2 * 0.2 / CREATE2.wheelbase


@pytest.mark.parametrize("rig", [{}, {"sigma": 0.01, "seed": 3}], indirect=True,
                         ids=["noiseless", "noisy"])
def test_executing_a_plan_brings_the_robot_to_the_planned_point(
        lab: tuple[object, object, dict[str, object]],
        rig: tuple[Emulator, PtyServer, Roomba, FakeClock, list[bytes]]) -> None:
    _, _, doc = lab
    emu, server, robot, clock, _ = rig
    robot.connect()
    robot.safe()
    rows: list[dict[str, object]] = []
    steps = doc["steps"]
    run_plan(robot, [s["turn"] for s in steps], RATE, 200, 60, log=rows.append)  # type: ignore[index, union-attr]
    server.settle()
    target = doc["result"]["point"]  # type: ignore[index]
    assert math.hypot(emu.pose.x - target[0], emu.pose.y - target[1]) <= 0.05
    assert len(rows) == len(steps) and all(r["bumps"] for r in rows)  # type: ignore[arg-type]


def test_a_drive_the_clock_stops_ends_after_its_time_without_a_bump(
        rig: tuple[Emulator, PtyServer, Roomba, FakeClock, list[bytes]]) -> None:
    # From the lab's south wall, facing north: 1.5 s at 0.2 m/s is 0.3 m, well short of
    # any wall; the stop falls on its time, not on the next 15 ms poll.
    emu, server, robot, _, _ = rig
    robot.connect()
    robot.safe()
    robot.spin(math.pi / 2, RATE, 200)
    drove = robot.drive_until_bump(200, 60, stop_after=1.5)
    server.settle()
    assert drove.bumps == 0 and drove.seconds == pytest.approx(1.5, abs=1e-6)
    assert (emu.pose.x, emu.pose.y) == (pytest.approx(1.0, abs=1e-6),
                                        pytest.approx(0.17 + 0.3, abs=1e-3))
    assert emu.pose.edge == -1
    # A stop later than the wall: the bump ends it.
    drove = robot.drive_until_bump(200, 60, stop_after=600.0)
    server.settle()
    assert drove.bumps and drove.seconds < 600


@pytest.mark.parametrize(("start", "heading"), [((2.5, 1.5), 0.03), ((0.9, 3.1), -0.04)],
                         ids=["centre", "north-west"])
def test_a_plan_from_anywhere_brings_a_robot_put_down_inside_to_the_planned_point(
        lab: tuple[object, object, dict[str, object]], start: tuple[float, float],
        heading: float, monkeypatch: pytest.MonkeyPatch) -> None:
    # Put down in the middle of the floor, facing the initial heading only roughly: the
    # plan's first drive takes it to a wall, the rest to the planned point.
    world, cspace, _ = lab
    made = plan_map(world, 0.05, Settings(start="anywhere", initial_sigma=0.05))  # type: ignore[arg-type]
    doc = json.loads(dumps(made, world, 0.05))  # type: ignore[arg-type]
    assert doc["start"] == "anywhere"
    clock = FakeClock()
    emu = Emulator(cspace, Pose(start[0], start[1], heading), CREATE2, sigma=0.0)  # type: ignore[arg-type]
    assert emu.pose.edge == -1   # inside C, on no wall
    server = PtyServer(emu, clock.now, 115200).start()
    virtual_link(clock, server, monkeypatch)
    robot = Roomba(open_port(server.path, 115200, timeout=2.0), CREATE2, clock)
    try:
        robot.connect()
        robot.safe()
        run_plan(robot, [st["turn"] for st in doc["steps"]], RATE, 200, 60)  # type: ignore[union-attr]
        server.settle()
    finally:
        robot.close()
        server.close()
    x, y = doc["result"]["point"]  # type: ignore[index]
    assert math.hypot(emu.pose.x - x, emu.pose.y - y) <= 2 * 0.05


def test_emulate_refuses_a_start_of_four_numbers(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["emulate", str(MAPS / "square.yaml"), "--start", "1,1,0,0"])
    _, err = capsys.readouterr()
    assert code == 1 and "X,Y or X,Y,HEADING" in err


@pytest.mark.parametrize("rig", [{"robot_baud": 57600}], indirect=True)
def test_wrong_baud_is_a_clear_link_error(rig: tuple[Emulator, PtyServer, Roomba, FakeClock,
                                                     list[bytes]]) -> None:
    _, _, robot, _, _ = rig
    robot.port.timeout = 0.2  # type: ignore[attr-defined]
    with pytest.raises(LinkError, match="wrong baud rate"):
        robot.connect()


@pytest.mark.parametrize("rig", [{"stale": True}], indirect=True)
def test_a_stale_stream_at_connect_is_ignored(rig: tuple[Emulator, PtyServer, Roomba,
                                                         FakeClock, list[bytes]]) -> None:
    emu, _, robot, _, sent = rig
    robot.connect()
    assert sent[0] == oi.pause_stream()
    assert not robot.sensors().bumps.bumped   # the stale frames said "bumped"; it is not


def test_a_wheel_drop_mid_drive_aborts_with_the_motors_stopped(
        rig: tuple[Emulator, PtyServer, Roomba, FakeClock, list[bytes]]) -> None:
    emu, server, robot, clock, sent = rig
    robot.connect()
    robot.safe()
    robot.spin(1.2, RATE, 200)
    clock.hooks.append(lambda t: emu.inject(drop=True) if t > clock_start + 2.0 else None)
    clock_start = clock.t
    with pytest.raises(SafetyAbort, match="wheel dropped"):
        robot.drive_until_bump(200, 60)
    server.settle()
    assert emu.velocity == 0 and sent[-1] == oi.stop()


@pytest.mark.parametrize("rig", [{"bumper": False}], indirect=True)
def test_a_bumper_that_never_fires_aborts_on_time(
        rig: tuple[Emulator, PtyServer, Roomba, FakeClock, list[bytes]]) -> None:
    emu, server, robot, clock, sent = rig
    robot.connect()
    robot.safe()
    robot.spin(1.2, RATE, 200)
    start = clock.t
    with pytest.raises(SafetyAbort, match="no bump after 5.0 s"):
        robot.drive_until_bump(200, 5.0)
    assert 5.0 < clock.t - start < 5.1 and sent[-1] == oi.stop()


def test_ctrl_c_mid_drive_sends_the_stop_bytes(
        rig: tuple[Emulator, PtyServer, Roomba, FakeClock, list[bytes]]) -> None:
    emu, server, robot, clock, sent = rig
    robot.connect()
    robot.safe()
    robot.spin(1.2, RATE, 200)

    def interrupt(t: float) -> None:
        if t > 1.0 + start:
            raise KeyboardInterrupt

    start = clock.t
    clock.hooks.append(interrupt)
    with pytest.raises(KeyboardInterrupt):
        robot.drive_until_bump(200, 60)
    clock.hooks.clear()
    robot.close()   # what execute's finally does
    server.settle()
    assert sent[-2:] == [oi.stop(), bytes([oi.START])]
    assert emu.velocity == 0 and emu.mode == 1


def test_the_emulator_presses_the_bumper_on_the_side_of_the_wall() -> None:
    world = parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\n", "square.yaml")
    cspace = configuration_space(world, 0.05)
    for heading, bits in ((0.0, 3), (0.6, 1), (-0.6, 2)):
        emu = Emulator(cspace, Pose(2.0, 2.0, heading), CREATE2)
        emu.handle(bytes([128, 130]) + oi.drive(200, oi.STRAIGHT), 0.0)
        # Drive east into the wall x = 4: turned left of it, the wall is on the right.
        emu.handle(b"", 20.0)
        assert emu.packet(7)[0] == bits, heading
    # Passive mode ignores Drive; Safe mode stops and drops to Passive on a cliff.
    emu = Emulator(cspace, Pose(2.0, 2.0, 0.0), CREATE2)
    emu.handle(bytes([128]) + oi.drive(200, oi.STRAIGHT), 0.0)
    assert emu.velocity == 0
    emu.handle(bytes([130]) + oi.drive(200, oi.STRAIGHT), 0.0)
    emu.inject(cliff=True)
    assert emu.velocity == 0 and emu.mode == 1


# -- the commands --------------------------------------------------------------------------

def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, ANSI.sub("", out), ANSI.sub("", err)


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    # A 1.2 x 0.9 m box with a notch: a plan there runs in seconds of real time.
    folder = tmp_path_factory.mktemp("small")
    room = folder / "box.yaml"
    room.write_text("outer: [[0, 0], [1.2, 0], [1.2, 0.9], [0.5, 0.9], [0.5, 0.6], "
                    "[0, 0.6]]\n")
    world = parse_map(room.read_bytes(), str(room))
    plan = folder / "plan.json"
    plan.write_text(dumps(plan_map(world, 0.05, Settings()), world, 0.05))
    return room, plan


def test_execute_dry_run_prints_the_bytes(capsys: pytest.CaptureFixture[str],
                                          small: tuple[Path, Path]) -> None:
    room, plan = small
    code, out, _ = run(capsys, "execute", plan, "--dry-run")
    assert code == 0 and "137 0 200 128 0" in out and out.strip().endswith("128")
    code, _, err = run(capsys, "execute", plan)
    assert code == 1 and "--port is needed" in err
    code, _, err = run(capsys, "execute", plan, "--port", "/dev/nonexistent-port", "--yes")
    assert code == 5 and "cannot open the serial port" in err
    code, _, err = run(capsys, "execute", plan, "--map", MAPS / "lab.yaml", "--dry-run")
    assert code == 1 and "was made for the map" in err


def test_execute_runs_a_plan_on_the_emulator_in_real_time(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, small: tuple[Path, Path]) -> None:
    from blindloc.robot.driver import SystemClock

    room, plan = small
    world = parse_map(room.read_bytes(), str(room))
    cspace = configuration_space(world, 0.05)
    emu = Emulator(cspace, Pose(0.0, 0.3, 0.0), CREATE2)
    server = PtyServer(emu, SystemClock().now, 115200).start()
    log = tmp_path / "run.jsonl"
    try:
        code, _, err = run(capsys, "execute", plan, "--port", server.path, "--yes", "--map",
                           room, "--drive-speed", 0.5, "--log", log)
    finally:
        server.close()
    doc = json.loads(plan.read_text())
    assert code == 0, err
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["stage"] for r in rows] == list(range(1, len(doc["steps"]) + 1))
    x, y = doc["result"]["point"]
    # Real time: a spin is off by the scheduling jitter of the two threads, a few ms.
    assert math.hypot(emu.pose.x - x, emu.pose.y - y) <= 0.08


def test_calibrate_writes_the_rate_and_execute_reads_it(capsys: pytest.CaptureFixture[str],
                                                        tmp_path: Path,
                                                        small: tuple[Path, Path]) -> None:
    out = tmp_path / "robot.yaml"
    code, _, err = run(capsys, "calibrate", "--measured", "1300,1310,1290", "--turns", 4,
                       "-o", out)
    assert code == 0, err
    prof = yaml.safe_load(out.read_text())
    assert prof["format"] == "blindloc.robot/1"
    nominal = 2 * 0.2 / CREATE2.wheelbase
    rate = math.radians(1300) / (4 * 2 * math.pi / nominal)
    assert prof["spin_rate"] == pytest.approx(rate, rel=1e-5) and prof["sigma"] > 0
    spin = prof["calibrated"]["spin"]
    assert spin["rate_factor"] == pytest.approx(1300 / 1440, rel=1e-5)
    # Three spins 10 deg apart: the rate's spread, and how well their mean knows it.
    spread = math.radians(10) / spin["seconds"]
    assert prof["spin_rate_sigma"] == pytest.approx(spread, rel=1e-4)
    assert prof["bias_sigma"] == pytest.approx(spread / rate / math.sqrt(3), rel=1e-4)
    _, plan = small
    first = json.loads(plan.read_text())["steps"][0]["turn"]
    seconds = abs(first) / rate
    for flag in ("--robot", "--calibration"):  # --calibration: the old name, kept hidden
        code, text, _ = run(capsys, "execute", plan, "--dry-run", flag, out)
        assert code == 0 and f"for {seconds:.3f} s" in text
    # At twice the speed (--speed: the old name of --drive-speed) the measured rate doubles.
    code, text, _ = run(capsys, "execute", plan, "--dry-run", "--robot", out, "--speed", 0.4)
    assert code == 0 and f"for {seconds / 2:.3f} s" in text
    # The calibration files of earlier releases still load; a broken one is refused.
    old = tmp_path / "calib.yaml"
    old.write_text(f"format: blindloc.calibration/1\nangular_rate: {rate}\nspeed: 0.2\n")
    code, text, _ = run(capsys, "execute", plan, "--dry-run", "--robot", old)
    assert code == 0 and f"for {seconds:.3f} s" in text
    bad = tmp_path / "bad.yaml"
    bad.write_text("format: blindloc.calibration/1\nangular_rate: -1\nspeed: 0.2\n")
    code, _, err = run(capsys, "execute", plan, "--dry-run", "--calibration", bad)
    assert code == 1 and "bad.yaml:2: angular_rate must be a finite number > 0" in err
    # The spin it timed is the nominal time of the turns asked for.
    assert spin["seconds"] == pytest.approx(4 * 2 * math.pi / nominal, abs=1e-4)
    # A second calibration updates the profile: the drives join the spins, nothing is lost.
    code, _, err = run(capsys, "calibrate", "--distance", 3, "--durations", "15.2,15.0,15.4",
                       "-o", out)
    assert code == 0, err
    both = yaml.safe_load(out.read_text())
    assert both["spin_rate"] == prof["spin_rate"] and both["sigma"] == prof["sigma"]
    assert both["speed_factor"] == pytest.approx(3 / 15.2 / 0.2, rel=1e-5)
    assert set(both["calibrated"]) == {"spin", "drives"}


def test_firmware_that_reports_mode_plus_one_still_shows_passive(
        rig: tuple[Emulator, PtyServer, Roomba, FakeClock, list[bytes]]) -> None:
    emu, server, robot, clock, _ = rig
    real = emu.packet
    emu.packet = lambda pid: bytes([real(35)[0] + 1]) if pid == 35 else real(pid)  # type: ignore[method-assign]
    robot.connect()
    robot.safe()
    assert robot.mode() == 2
    emu.mode = 1   # a reflex dropped it to Passive
    assert robot.mode() == 1


def test_robot_command_errors_are_caught_before_moving(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, small: tuple[Path, Path]) -> None:
    from blindloc.cli.link import Stop

    # SIGTERM must not look like a link error to the driver's except clauses.
    assert not issubclass(Stop, Exception)
    _, plan = small
    cal = tmp_path / "inf.yaml"
    cal.write_text("format: blindloc.calibration/1\nangular_rate: .inf\nspeed: 0.2\n")
    code, _, err = run(capsys, "execute", plan, "--dry-run", "--calibration", cal)
    assert code == 1 and "finite number > 0" in err
    code, _, err = run(capsys, "execute", plan, "--port", "/dev/null", "--yes", "--log",
                       tmp_path / "no" / "run.jsonl")
    assert code == 1 and "--log" in err and "cannot write" in err
    code, _, err = run(capsys, "calibrate", "--port", "/dev/nonexistent-port", "--yes")
    assert code == 5 and "cannot open the serial port" in err
    code, _, err = run(capsys, "calibrate", "--measured", "14000", "--turns", 1)
    assert code == 1 and "within half of the nominal" in err
    code, _, err = run(capsys, "emulate", MAPS / "square.yaml", "--poses",
                       tmp_path / "no" / "p.jsonl")
    assert code == 1 and "no such directory" in err


def test_one_garbled_reply_is_asked_again_two_are_a_link_error() -> None:
    class Noisy:
        """A port whose first replies are garbage."""

        baudrate = 115200

        def __init__(self, bad: int) -> None:
            self.bad = bad
            self.written: list[bytes] = []

        def write(self, data: bytes) -> int:
            self.written.append(data)
            return len(data)

        def read(self, size: int) -> bytes:
            if self.bad:
                self.bad -= 1
                return bytes([99] * size)
            return bytes(size)

        def reset_input_buffer(self) -> None:
            pass

        def close(self) -> None:
            pass

    assert not Roomba(Noisy(1), CREATE2, FakeClock()).sensors().bumps.bumped
    with pytest.raises(LinkError, match="garbled"):
        Roomba(Noisy(2), CREATE2, FakeClock()).sensors()


def test_the_emulator_speaks_each_generation_s_dialect() -> None:
    world = parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\n", "square.yaml")
    cspace = configuration_space(world, 0.05)
    sci = Emulator(cspace, Pose(2.0, 2.0, 0.0), oi.MODELS["roomba400"])
    assert sci.handle(bytes([130]), 0.0) == b"" and sci.mode == 0   # Off until Start
    sci.handle(bytes([128, 131]), 0.0)
    assert sci.mode == 1                                              # 131 needs Full on SCI
    assert sci.handle(oi.query(7), 0.0) == b"" and len(sci.handle(oi.query(1), 0.0)) == 10
    sci.handle(bytes([130, 173]), 0.0)
    assert sci.mode == 2                                              # no Stop opcode on SCI
    oi_robot = Emulator(cspace, Pose(2.0, 2.0, 0.0), CREATE2)
    oi_robot.handle(bytes([128, 131]) + bytes([137, 3, 232, 128, 0]), 0.0)   # 1000 mm/s
    assert oi_robot.mode == 2 and oi_robot.velocity == 500
    # Backing into a wall presses no bumper (there is none at the back).
    oi_robot.handle(oi.drive(-200, oi.STRAIGHT), 0.0)
    oi_robot.handle(b"", 30.0)
    assert oi_robot.pose.x == pytest.approx(0.0) and oi_robot.packet(7)[0] == 0


def test_the_closed_loop_drives_the_emulator_to_the_cell_it_believes(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # execute --online's loop over the pty: the emulated robot drives at a pace off by
    # 3% and starts each drive late; the headings come from the belief its measured
    # durations sharpen, and it stops where the belief says, within 2 epsilon.
    from blindloc.belief.clock import DriveClock
    from blindloc.cli.loop import run_online
    from blindloc.planning.online import Localizer, Policy
    from blindloc.world import load_plan

    plan = tmp_path / "lab.json"
    assert main(["plan", str(MAPS / "lab.yaml"), "-o", str(plan), "-q", "--verify", "0"]) == 0
    run = load_plan(str(plan), str(MAPS / "lab.yaml"), cache=False)
    clock = FakeClock()
    emu = Emulator(run.world.physics, Pose(1.0, 0.17, 0.0), CREATE2, sigma=0.01, seed=4,
                   speed_sigma=0.03, latency=0.05, latency_sigma=0.01, snap=run.world.snap)
    server = PtyServer(emu, clock.now, 115200).start()
    virtual_link(clock, server, monkeypatch)
    robot = Roomba(open_port(server.path, 115200, timeout=2.0), CREATE2, clock)
    log = tmp_path / "run.jsonl"
    try:
        robot.connect()
        robot.safe()
        with log.open("w") as sink:
            clock_model = DriveClock(0.2, 0.03, 0.05, 0.01, 0.015)
            loc = Localizer(run.world.cells, run.world.profiles, run.sigma, clock_model,
                            Policy(delta=0.05), np.random.default_rng(1))
            run_online(robot, run.world, loc, RATE, 200, 60, sink)
        server.settle()
    finally:
        robot.close()
        server.close()
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert rows and rows[-1]["peak"] >= 0.95
    x, y = rows[-1]["point"]
    assert math.hypot(emu.pose.x - x, emu.pose.y - y) <= 2 * 0.05


def test_execute_online_needs_the_map(capsys: pytest.CaptureFixture[str],
                                      tmp_path: Path) -> None:
    plan = tmp_path / "lab.json"
    assert main(["plan", str(MAPS / "lab.yaml"), "-o", str(plan), "-q", "--verify", "0"]) == 0
    capsys.readouterr()
    assert main(["execute", str(plan), "--online", "--port", "/dev/null", "--yes"]) == 1
    assert "--online needs --map" in capsys.readouterr()[1]


def test_drive_calibration_recovers_the_emulators_speed_and_its_spread(
        capsys: pytest.CaptureFixture[str], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Wall-to-wall drives in a 4 m square with a known pace error: the calibration's speed
    # and spread are the emulator's, within what 16 drives at 0.5 m/s can tell.
    from blindloc.robot.calibration import drive_calibration

    square = configuration_space(parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]\n",
                                           "square.yaml"), 0.05)
    clock = FakeClock()
    emu = Emulator(square, Pose(0.0, 2.0, 0.0), CREATE2, speed_sigma=0.05, seed=3)
    server = PtyServer(emu, clock.now, 115200).start()
    virtual_link(clock, server, monkeypatch)
    robot = Roomba(open_port(server.path, 115200, timeout=2.0), CREATE2, clock)
    times = []
    try:
        robot.connect()
        robot.safe()
        for k in range(16):
            if k:
                robot.spin(math.pi, 2 * 0.5 / CREATE2.wheelbase, 500)
            times.append(robot.drive_until_bump(500, 60).seconds)
    finally:
        robot.close()
        server.close()
    doc = drive_calibration("create2", 0.5, 4.0, times)
    assert doc["drive_speed"] == pytest.approx(0.5, rel=0.04)
    assert 0.03 < doc["speed_sigma"] < 0.07
    out = tmp_path / "drive.yaml"
    assert main(["calibrate", "--distance", "4", "--durations",
                 ",".join(f"{t:.4f}" for t in times), "-o", str(out), "--drive-speed",
                 "0.5"]) == 0
    assert "speed factor" in capsys.readouterr()[1]
    prof = yaml.safe_load(out.read_text())
    assert prof["drive_speed"] == 0.5
    assert prof["speed_factor"] == pytest.approx(doc["drive_speed"] / 0.5, rel=1e-5)
    assert prof["speed_sigma"] == doc["speed_sigma"]
    assert main(["calibrate", "--distance", "4", "--durations", "20"]) == 1
    assert "at least 2 timed drives" in capsys.readouterr()[1]
