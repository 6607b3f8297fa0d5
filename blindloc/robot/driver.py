"""A Roomba over a serial link: connect, Safe mode, timed spins, drives until the bump, stop.

Every wait goes through a :class:`Clock`, so tests can run the real code path against the
emulator in virtual time. Whatever happens, :meth:`Roomba.close` stops the motors and
returns the robot to Passive (so that it charges).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from blindloc.errors import BlindlocError
from blindloc.robot import oi

#: Seconds to wait after a mode change, and between two sensor queries.
MODE_WAIT = 0.02
POLL = 0.015

#: Bauds a probe tries, in order.
PROBE = (115200, 57600, 19200)


class LinkError(BlindlocError):
    """The serial link failed: no port, no reply, the port vanished."""


class SafetyAbort(BlindlocError):
    """The run stopped for safety: a wheel drop, a cliff, Passive mode, no bump in time."""


class Clock(Protocol):
    """Time as the driver sees it (seconds)."""

    def now(self) -> float:
        """Return the current time."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait this long."""
        ...


class SystemClock:
    """The real clock."""

    def now(self) -> float:
        """Return ``time.monotonic()``."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """Sleep for real."""
        time.sleep(max(seconds, 0.0))


class Port(Protocol):
    """The part of ``serial.Serial`` the driver uses."""

    baudrate: int

    def write(self, data: bytes) -> int | None:
        """Send bytes."""
        ...

    def read(self, size: int) -> bytes:
        """Receive up to ``size`` bytes (fewer on timeout)."""
        ...

    def reset_input_buffer(self) -> None:
        """Drop unread input."""
        ...

    def close(self) -> None:
        """Close the port."""
        ...


def open_port(url: str, baud: int, timeout: float = 0.2) -> Port:
    """Open a device path, a pty path, ``socket://host:port`` or any pyserial URL."""
    import serial

    try:
        port: Port = serial.serial_for_url(url, baudrate=baud, timeout=timeout,
                                           write_timeout=1.0)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise LinkError(f"{url}: cannot open the serial port: {exc}") from None
    return port


@dataclass(frozen=True)
class Drive:
    """What one drive did: seconds until the bump (or the stop) and the bump bits."""

    seconds: float
    bumps: int


class Roomba:
    """One robot on one link.

    Parameters
    ----------
    port : Port
        An open serial port (see :func:`open_port`).
    model : oi.Model
        The robot generation.
    clock : Clock
        How the driver waits.
    sent : callable, optional
        Called with every command written (for logs and ``--dry-run``).
    """

    def __init__(self, port: Port, model: oi.Model, clock: Clock | None = None,
                 sent: Callable[[bytes], None] | None = None) -> None:
        self.port = port
        self.model = model
        self.clock = clock or SystemClock()
        self.sent = sent
        self.last_query = -1e9
        self.moving = False
        #: Some 600-series firmware reports the OI mode plus one; learnt at connect.
        self.mode_offset = 0

    def write(self, data: bytes) -> None:
        """Send a command; a vanished port is a LinkError."""
        try:
            self.port.write(data)
        except Exception as exc:   # pyserial raises SerialException, OSError or its own
            raise LinkError(f"the serial port stopped working: {exc}") from None
        if self.sent is not None:
            self.sent(data)

    def _read(self, size: int) -> bytes:
        try:
            return bytes(self.port.read(size))
        except Exception as exc:
            raise LinkError(f"the serial port stopped working: {exc}") from None

    def query(self, packet: int, size: int) -> bytes:
        """Ask for a sensor packet (or group) and return its bytes, at most every 15 ms."""
        wait = self.last_query + POLL - self.clock.now()
        if wait > 0:
            self.clock.sleep(wait)
        try:
            # One lost byte would shift every later reply: start each query clean.
            self.port.reset_input_buffer()
        except Exception as exc:
            raise LinkError(f"the serial port stopped working: {exc}") from None
        self.write(oi.query(packet))
        self.last_query = self.clock.now()
        data = self._read(size)
        if len(data) != size:
            raise LinkError(f"the robot sent {len(data)} of {size} bytes for sensor packet "
                            f"{packet}: wrong baud rate, robot off or asleep, or wrong port")
        return data

    def sensors(self) -> oi.Group1:
        """Bumps, wheel drops and cliffs (group 1, which every generation has).

        One garbled reply (line noise) is asked again; two in a row are a link error.
        """
        data = self.query(1, oi.GROUP_SIZES[1])
        try:
            return oi.group1(data, self.model.sci)
        except ValueError:
            data = self.query(1, oi.GROUP_SIZES[1])
        try:
            return oi.group1(data, self.model.sci)
        except ValueError as exc:
            raise LinkError(f"garbled sensor reply ({exc}): wrong baud rate?") from None

    def mode(self) -> int | None:
        """OI mode (0 off, 1 passive, 2 safe, 3 full); None on SCI, which cannot tell."""
        if self.model.sci:
            return None
        return int(self.query(35, 1)[0]) - self.mode_offset

    def connect(self) -> None:
        """Wake the link: stop a stale stream, flush, Start (Passive), check it answers."""
        self.write(oi.pause_stream())
        self.clock.sleep(0.05)
        self.port.reset_input_buffer()
        self.write(bytes([oi.START]))
        self.clock.sleep(MODE_WAIT)
        self.sensors()
        if not self.model.sci:
            # Just after Start the robot is Passive (1): firmware that says 2 adds one.
            self.mode_offset = 1 if self.query(35, 1)[0] == 2 else 0

    def probe(self) -> int:
        """Find the baud rate: the first of 115200, 57600, 19200 that answers group 1."""
        for rate in PROBE:
            self.port.baudrate = rate
            try:
                self.connect()
            except LinkError:
                continue
            return rate
        raise LinkError("no reply at 115200, 57600 or 19200 baud: is the robot on, awake "
                        "(press Clean) and on this port?")

    def safe(self) -> None:
        """Enter Safe mode (Control, 130, reaches Safe on every generation)."""
        self.write(bytes([oi.CONTROL]))
        self.clock.sleep(MODE_WAIT)

    def full(self) -> None:
        """Enter Full mode: the robot's own cliff and wheel-drop reflexes are off.

        The driver's checks still abort on them; Safe mode (the default) is the safer one.
        """
        self.safe()
        self.write(bytes([oi.FULL]))
        self.clock.sleep(MODE_WAIT)

    def stop(self) -> None:
        """Stop the wheels."""
        self.write(oi.stop())
        self.moving = False

    def close(self) -> None:
        """Stop, return to Passive, close the port; never raises."""
        for data in (oi.stop(), bytes([oi.START])):
            try:
                self.port.write(data)
                if self.sent is not None:
                    self.sent(data)
            except BaseException:   # noqa: B036 - the port may be gone, or a second signal
                break
        self.moving = False
        try:
            self.port.close()
        except Exception:
            pass

    def check(self, polls: int) -> oi.Group1:
        """Read the sensors; abort on a wheel drop, a cliff or (now and then) Passive mode."""
        g = self._safe_sensors()
        if polls % 8 == 7 and self.mode() == 1:
            self.stop()
            self._safe_sensors()   # say why, if the sensors still show it
            raise SafetyAbort("the robot dropped to Passive mode (a safety reflex): stopped")
        return g

    def _safe_sensors(self) -> oi.Group1:
        g = self.sensors()
        if g.bumps.dropped or g.cliff:
            self.stop()
            what = "a wheel dropped" if g.bumps.dropped else "a cliff sensor fired"
            raise SafetyAbort(f"{what}: stopped (put the robot back on the floor)")
        return g

    def spin(self, angle: float, rate: float, speed_mm_s: int) -> float:
        """Turn in place by ``angle`` radians at ``rate`` rad/s; return the seconds spun."""
        if angle == 0:
            return 0.0
        seconds = abs(angle) / rate
        self.write(oi.drive(speed_mm_s, oi.SPIN_LEFT if angle > 0 else oi.SPIN_RIGHT))
        self.moving = True
        end = self.clock.now() + seconds
        polls = 0
        while self.clock.now() < end - 1e-9:
            left = end - self.clock.now()
            if left > 0.1:
                self.check(polls)   # a spin may be long: watch for drops meanwhile
                polls += 1
                left = end - self.clock.now()
            self.clock.sleep(min(left, 0.1))
        self.stop()
        return seconds

    def drive_until_bump(self, speed_mm_s: int, max_seconds: float,
                         stop_after: float | None = None) -> Drive:
        """Drive straight until a bumper fires; abort after ``max_seconds`` without one.

        With ``stop_after`` (seconds) the drive also ends, without a bump (``bumps`` 0),
        once that long has passed since it was commanded: a drive the clock stops.
        """
        self.write(oi.drive(speed_mm_s, oi.STRAIGHT))
        self.moving = True
        start = self.clock.now()
        polls = 0
        while True:
            if stop_after is not None and self.clock.now() - start >= stop_after - 1e-9:
                # Before the next query: its wait for the sensors would make the stop late.
                self.stop()
                return Drive(seconds=self.clock.now() - start, bumps=0)
            g = self.check(polls)
            polls += 1
            elapsed = self.clock.now() - start
            if g.bumps.bumped:
                self.stop()
                return Drive(seconds=elapsed, bumps=g.bumps.raw)
            if elapsed > max_seconds:
                self.stop()
                raise SafetyAbort(f"no bump after {max_seconds:.1f} s of driving, longer than "
                                  "any drive in this map can take: stopped")
            # The stop falls on its time, not on the next poll: a poll late is 3 mm long.
            self.clock.sleep(POLL if stop_after is None else
                             max(min(POLL, stop_after - elapsed), 0.0))


def run_plan(robot: Roomba, turns: list[float], rate: float, speed_mm_s: int,
             max_seconds: float, log: Callable[[dict[str, Any]], None] | None = None) -> None:
    """Execute a plan's stages: turn, drive until the bump, log each stage."""
    for k, turn in enumerate(turns, start=1):
        spun = robot.spin(turn, rate, speed_mm_s)
        drove = robot.drive_until_bump(speed_mm_s, max_seconds)
        if log is not None:
            log({"stage": k, "turn": turn, "spin_s": round(spun, 4),
                 "drive_s": round(drove.seconds, 4), "bumps": drove.bumps})
