"""A virtual Roomba: the Open Interface byte protocol outside, a disk robot in a map inside.

It is the test double for ``execute`` and lets a user rehearse a run.

The robot's centre moves in the configuration space C (a disk in the map is a point in C),
built with arcs far finer than the planner's (:func:`blindloc.geometry.physics.physics_space`).
A straight drive runs until it meets C's boundary, then the robot pushes against the wall
with its bumper pressed. Arcs and Drive Direct are accepted but not modelled (the robot
stays put): ``execute`` uses only straight drives and spins in place. Every straight drive
starts with a fresh N(0, sigma^2) added to the heading error the robot carries; spins turn
at ``2 |v| / wheelbase`` times ``1 + rate_error``.
"""

from __future__ import annotations

import fcntl
import math
import os
import select
import struct
import termios
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from blindloc.geometry.cspace import CSpace
from blindloc.robot import oi
from blindloc.sim.simulate import Simulator

#: Commands and the number of argument bytes each takes (148/149 take a count first).
ARGS = {128: 0, 129: 1, 130: 0, 131: 0, 132: 0, 133: 0, 134: 0, 135: 0, 136: 0, 137: 4,
        139: 3, 140: 2, 141: 1, 142: 1, 144: 3, 145: 4, 146: 4, 147: 1, 150: 1, 173: 0}

#: Contact within this angle of straight ahead presses both bumpers.
HEAD_ON = math.radians(15)

#: A pty hands bytes over asynchronously: the link counts as settled once it has been quiet
#: this long (seconds of real time).
SETTLE = 0.0015

#: termios speed constants for the bauds the robot knows.
SPEEDS = {getattr(termios, f"B{b}"): b for b in (19200, 57600, 115200)}


@dataclass
class Pose:
    """The robot's true state: centre (metres, in C), heading (radians), and its wall."""

    x: float
    y: float
    theta: float
    edge: int = -1


@dataclass
class Emulator:
    """The virtual robot; :meth:`handle` takes command bytes and returns the reply bytes."""

    cspace: CSpace
    pose: Pose
    model: oi.Model
    sigma: float = 0.0
    rate_error: float = 0.0
    seed: int = 1
    snap: float = 1e-6
    #: The drive-time model (blindloc.belief.clock): each straight drive's pace is off by
    #: N(0, speed_sigma^2) and it starts N(latency, latency_sigma^2) seconds late.
    speed_sigma: float = 0.0
    latency: float = 0.0
    latency_sigma: float = 0.0
    bumper: bool = True
    mode: int = 0
    velocity: int = 0
    radius: int = 0
    since: float = 0.0
    bumps: int = 0
    drops: int = 0
    cliff: bool = False
    streaming: list[int] = field(default_factory=list)
    log: list[dict[str, float]] = field(default_factory=list)
    pace: float = 1.0
    wait: float = 0.0

    def __post_init__(self) -> None:
        self.sim = Simulator(self.cspace, snap=self.snap)
        self.rng = np.random.default_rng(self.seed)
        self.pending = bytearray()
        # A start on a wall stands on that wall (refused outside C).
        where, self.pose.edge = self.sim.locate((self.pose.x, self.pose.y))
        self.pose.x, self.pose.y = float(where[0]), float(where[1])
        # Load the compiled ray kernel now, not while a driver waits for a reply.
        self.sim.drive(np.array([[self.pose.x, self.pose.y]]), np.array([self.pose.edge]),
                       np.array([self.pose.theta]))

    # -- physics ---------------------------------------------------------------------------

    def advance(self, now: float) -> None:
        """Move the robot from the last command's time to ``now``."""
        dt, self.since = max(now - self.since, 0.0), max(now, self.since)
        if dt == 0 or self.velocity == 0:
            return
        if self.radius in (oi.STRAIGHT, 0x7FFF):
            late = min(dt, self.wait)
            self.wait -= late
            if dt > late:
                self._roll(self.velocity / 1000 * (dt - late) / self.pace)
        elif self.radius in (oi.SPIN_LEFT, oi.SPIN_RIGHT):
            rate = 2 * abs(self.velocity) / 1000 / self.model.wheelbase * (1 + self.rate_error)
            sign = 1 if (self.radius == oi.SPIN_LEFT) == (self.velocity > 0) else -1
            self.pose.theta += sign * rate * dt
            self.bumps = 0

    def _roll(self, distance: float) -> None:
        p = self.pose
        heading = p.theta if distance > 0 else p.theta + math.pi
        q = np.array([[p.x, p.y]])
        edge = np.array([p.edge], dtype=np.int64)
        if not self.sim.drive(q, edge, np.array([heading]))[0]:
            self._contact(p.edge, heading)   # pushing against its own wall
            return
        gap = math.hypot(q[0, 0] - p.x, q[0, 1] - p.y)
        if abs(distance) < gap:
            p.x += abs(distance) * math.cos(heading)
            p.y += abs(distance) * math.sin(heading)
            p.edge, self.bumps = -1, 0
        else:
            p.x, p.y, p.edge = float(q[0, 0]), float(q[0, 1]), int(edge[0])
            self._contact(p.edge, heading)

    def _contact(self, edge: int, heading: float) -> None:
        if not self.bumper or edge < 0:
            return
        if math.cos(heading - self.pose.theta) < 0:
            return   # backing into a wall: there is no rear bumper
        e = self.sim.e[edge]
        # The wall is where the inward normal points away from: left or right of the heading.
        side = math.remainder(math.atan2(-e[0], e[1]) - heading, 2 * math.pi)
        self.bumps = 3 if abs(side) < HEAD_ON else (2 if side > 0 else 1)

    def inject(self, drop: bool = False, cliff: bool = False) -> None:
        """Lift a wheel or show a cliff; in Safe mode the robot stops and goes Passive."""
        if drop:
            self.drops = 3
        self.cliff = self.cliff or cliff
        self._reflexes()

    def _reflexes(self) -> None:
        if self.mode == 2 and (self.drops or self.cliff):
            self.velocity, self.mode = 0, 1

    # -- protocol --------------------------------------------------------------------------

    def packet(self, pid: int) -> bytes:
        """Return the bytes of a sensor packet or group."""
        p7 = (self.bumps if self.bumper else 0) | (self.drops << 2)
        cliffs = bytes([int(self.cliff)] * 4)
        if pid in (0, 1, 100):
            head = bytes([p7, 0]) + cliffs + bytes(4)
            return head + bytes(oi.GROUP_SIZES[pid] - 10)
        if pid in oi.GROUP_SIZES:
            return bytes(oi.GROUP_SIZES[pid])
        if pid == 7:
            return bytes([p7])
        if pid in (9, 10, 11, 12):
            return bytes([int(self.cliff)])
        if pid == 35:
            return bytes([self.mode])
        return bytes(oi.PACKET_SIZES.get(pid, 1))

    def handle(self, data: bytes, now: float) -> bytes:
        """Take command bytes arriving at time ``now``; return what the robot sends back."""
        self.pending += data
        self.advance(now)
        out = bytearray()
        while self.pending:
            op = self.pending[0]
            if op in (148, 149):
                if len(self.pending) < 2 or len(self.pending) < 2 + self.pending[1]:
                    break
                n = 2 + self.pending[1]
            elif op in ARGS:
                n = 1 + ARGS[op]
                if len(self.pending) < n:
                    break
            else:
                del self.pending[:1]   # junk: a real robot ignores unknown bytes too
                continue
            cmd = bytes(self.pending[:n])
            del self.pending[:n]
            self.advance(now)
            out += self._command(cmd)
        if self.streaming:
            out += oi.stream_frame({pid: self.packet(pid) for pid in self.streaming})
        return bytes(out)

    def _command(self, cmd: bytes) -> bytes:
        op = cmd[0]
        sci = self.model.sci
        if op != oi.START and self.mode == 0:
            return b""   # Off: only Start wakes the interface
        if op == oi.START:
            self.mode, self.velocity = 1, 0
        elif op == oi.CONTROL or (op == oi.SAFE and (self.mode == 3 or not sci)):
            self.mode = 2   # SCI enters Safe by 131 only from Full
        elif op == oi.FULL and (self.mode >= 2 or not sci):
            self.mode = 3
        elif op == oi.STOP and not sci:
            self.mode, self.velocity = 0, 0
        elif op == oi.DRIVE and self.mode >= 2:
            velocity = max(-500, min(500, int.from_bytes(cmd[1:3], "big", signed=True)))
            radius = int.from_bytes(cmd[3:5], "big", signed=False)
            if velocity and radius in (oi.STRAIGHT, 0x7FFF) and self.velocity == 0:
                # One stage, one heading error: it joins the error the robot carries.
                self.pose.theta += float(self.rng.normal(0.0, self.sigma)) if self.sigma else 0
                # Drawn only when asked for, so that the heading errors stay the same.
                if self.speed_sigma > 0:
                    self.pace = max(1 + self.speed_sigma * float(self.rng.normal()), 0.2)
                if self.latency > 0 or self.latency_sigma > 0:
                    self.wait = max(self.latency + self.latency_sigma * float(self.rng.normal())
                                    if self.latency_sigma else self.latency, 0.0)
            self.velocity, self.radius = velocity, radius
            self.log.append({"t": self.since, "x": self.pose.x, "y": self.pose.y,
                             "theta": self.pose.theta})
        elif op == oi.SENSORS:
            if sci and cmd[1] > 3:
                return b""   # SCI knows only the groups 0-3
            return self.packet(cmd[1])
        elif op == 149:
            return b"".join(self.packet(pid) for pid in cmd[2:])
        elif op == oi.STREAM:
            self.streaming = list(cmd[2:])
        elif op == oi.PAUSE_STREAM and cmd[1] == 0:
            self.streaming = []
        self._reflexes()
        return b""


class PtyServer:
    """Serve an emulator on a pseudo-terminal: :attr:`path` is the port to open.

    Parameters
    ----------
    emulator : Emulator
        The robot.
    now : callable
        The clock the emulator's physics follows (the driver's, in tests).
    baud : int
        The robot's baud rate: input arriving at another rate gets no reply, as on a real
        link.
    """

    def __init__(self, emulator: Emulator, now: Callable[[], float], baud: int,
                 stale: bool = False) -> None:
        self.emulator = emulator
        self.now = now
        self.baud = baud
        self.master, self.slave = os.openpty()
        self.path = os.ttyname(self.slave)
        self.stopped = threading.Event()
        self.busy = threading.Event()
        #: Bytes the driver says it wrote (:meth:`wrote`) and bytes read off the link.
        self.expected = self.received = 0
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        if stale:
            # A stream an earlier session left running: frames already in the driver's way.
            os.write(self.master, oi.stream_frame({7: bytes([3])}) * 5 + b"\x13\x02")

    def start(self) -> PtyServer:
        """Start serving in a background thread."""
        self.thread.start()
        return self

    def wrote(self, data: bytes) -> None:
        """Count bytes a driver wrote to the link; :meth:`settle` then waits for just those."""
        self.expected += len(data)

    def settle(self) -> None:
        """Wait until every byte written to the robot has been handled (virtual time).

        A driver on a virtual clock calls this before its clock jumps, so that each command
        takes effect at the virtual time it was sent. A driver that counts its bytes
        (:meth:`wrote`) is settled once they have all been read and handled; otherwise the
        link counts as settled once it has been quiet for :data:`SETTLE`.
        """
        while self.expected and not self.stopped.is_set():
            if self.received >= self.expected and not self.busy.is_set() and not \
                    struct.unpack("i", fcntl.ioctl(self.master, termios.FIONREAD,
                                                   b"\0\0\0\0"))[0]:
                return
            time.sleep(0.00005)
        quiet_since = None
        while not self.stopped.is_set():
            waiting = struct.unpack("i", fcntl.ioctl(self.master, termios.FIONREAD,
                                                     b"\0\0\0\0"))[0]
            if waiting or self.busy.is_set():
                quiet_since = None
            elif quiet_since is None:
                quiet_since = time.monotonic()
            elif time.monotonic() - quiet_since >= SETTLE:
                return
            time.sleep(0.0005)

    def _rate(self) -> int | None:
        try:
            return SPEEDS.get(termios.tcgetattr(self.slave)[4])
        except termios.error:
            return None

    def _serve(self) -> None:
        while not self.stopped.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.02)
            if not ready:
                continue
            self.busy.set()
            try:
                data = os.read(self.master, 4096)
            except OSError:
                self.busy.clear()
                return
            self.received += len(data)
            try:
                if self._rate() != self.baud:
                    continue   # garbage at the wrong baud: a real robot stays silent
                with self.lock:
                    reply = self.emulator.handle(data, self.now())
                if reply:
                    os.write(self.master, reply)
            finally:
                self.busy.clear()

    def close(self) -> None:
        """Stop serving and close the terminal."""
        self.stopped.set()
        self.thread.join(timeout=1)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
