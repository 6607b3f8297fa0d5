"""The Roomba serial protocol (SCI / Open Interface) as bytes: pure encoders and decoders.

Facts and pitfalls are in docs/roomba-oi.md (a copy of the project's protocol notes):
big-endian two's complement, the special radii packed unsigned, right bump in bit 0, the
stream's checksum over the whole frame.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass

START, BAUD, CONTROL, SAFE, FULL = 128, 129, 130, 131, 132
DRIVE, DRIVE_DIRECT, SENSORS, STREAM, PAUSE_STREAM, STOP = 137, 145, 142, 148, 150, 173

#: Drive radii with a meaning of their own (mm).
STRAIGHT = 0x8000
SPIN_LEFT = 0x0001      # counter-clockwise, in place
SPIN_RIGHT = 0xFFFF     # clockwise, in place

#: Bytes a sensor group or packet query returns.
GROUP_SIZES = {0: 26, 1: 10, 2: 6, 3: 10, 100: 80}
PACKET_SIZES = {**{i: 1 for i in range(7, 19)}, 19: 2, 20: 2, 21: 1, 22: 2, 23: 2, 24: 1,
                25: 2, 26: 2, **{i: 2 for i in range(27, 32)}, 32: 1, 33: 2,
                **{i: 1 for i in range(34, 39)}, **{i: 2 for i in range(39, 45)}, 45: 1,
                **{i: 2 for i in range(46, 52)}, 52: 1, 53: 1,
                **{i: 2 for i in range(54, 58)}, 58: 1}

#: Baud codes for ``[129][code]``.
BAUD_CODES = {19200: 7, 57600: 10, 115200: 11}

STREAM_HEADER = 19


@dataclass(frozen=True)
class Model:
    """One robot generation's link and geometry.

    Attributes
    ----------
    name : str
        The ``--model`` name.
    baud : int
        Default baud rate.
    wheelbase : float
        Distance between the wheels, metres (spin rate = 2 v / wheelbase).
    sci : bool
        The 400 series' SCI: no packet 7 alone (ask for group 1), no Stop opcode.
    """

    name: str
    baud: int
    wheelbase: float
    sci: bool


MODELS = {m.name: m for m in (
    Model("roomba400", 57600, 0.258, True),
    Model("roomba500", 115200, 0.235, False),
    Model("roomba600", 115200, 0.235, False),
    Model("create2", 115200, 0.235, False),
)}


def drive(velocity_mm_s: int, radius: int) -> bytes:
    """Return Drive ``[137][vel hi][vel lo][rad hi][rad lo]``.

    Parameters
    ----------
    velocity_mm_s : int
        -500..500 mm/s (negative: backwards).
    radius : int
        -2000..2000 mm (positive turns left), or STRAIGHT, SPIN_LEFT, SPIN_RIGHT.

    Returns
    -------
    bytes
        Five bytes. The radius is packed unsigned, so 0x8000 and 0xFFFF are representable.
    """
    if not -500 <= velocity_mm_s <= 500:
        raise ValueError(f"velocity must lie in -500..500 mm/s, got {velocity_mm_s}")
    if radius not in (STRAIGHT, SPIN_LEFT, SPIN_RIGHT) and not -2000 <= radius <= 2000:
        raise ValueError(f"radius must lie in -2000..2000 mm or be special, got {radius}")
    return struct.pack(">BhH", DRIVE, velocity_mm_s, radius & 0xFFFF)


def stop() -> bytes:
    """Return Drive with zero velocity (every generation; Stop 173 is Create 2/600 only)."""
    return bytes([DRIVE, 0, 0, 0, 0])


def query(packet: int) -> bytes:
    """Return the sensor query ``[142][packet]``."""
    return bytes([SENSORS, packet])


def pause_stream() -> bytes:
    """Return ``[150][0]``: stop a stream an earlier session may have left running."""
    return bytes([PAUSE_STREAM, 0])


def stream(packets: list[int]) -> bytes:
    """Return ``[148][n][ids...]``: stream these packets every 15 ms."""
    return bytes([STREAM, len(packets), *packets])


def baud(rate: int) -> bytes:
    """Return the baud change ``[129][code]``."""
    return bytes([BAUD, BAUD_CODES[rate]])


@dataclass(frozen=True)
class Bumps:
    """Packet 7: bumpers and wheel drops (bit 0 right bump, bit 1 left, 2/3 wheel drops)."""

    right: bool
    left: bool
    drop_right: bool
    drop_left: bool
    drop_caster: bool
    raw: int

    @property
    def bumped(self) -> bool:
        """Either bumper is pressed (a head-on hit presses both)."""
        return self.right or self.left

    @property
    def dropped(self) -> bool:
        """A wheel (or the SCI caster) has dropped: the robot is lifted or over an edge."""
        return self.drop_right or self.drop_left or self.drop_caster


def bumps(byte: int, sci: bool = False) -> Bumps:
    """Decode packet 7 (bit 4 is the caster drop on SCI only)."""
    return Bumps(right=bool(byte & 1), left=bool(byte & 2), drop_right=bool(byte & 4),
                 drop_left=bool(byte & 8), drop_caster=sci and bool(byte & 16), raw=byte)


@dataclass(frozen=True)
class Group1:
    """Sensor group 1 (packets 7-16): bumps, wall, four cliffs, virtual wall, overcurrents."""

    bumps: Bumps
    wall: bool
    cliffs: tuple[bool, bool, bool, bool]

    @property
    def cliff(self) -> bool:
        """Any cliff sensor sees a drop."""
        return any(self.cliffs)


def group1(data: bytes, sci: bool = False) -> Group1:
    """Decode the 10 bytes of group 1; refuse a reply that cannot be one."""
    if len(data) != 10:
        raise ValueError(f"group 1 is 10 bytes, got {len(data)}")
    if data[0] > 31 or any(b > 1 for b in data[1:7]):
        raise ValueError(f"not a group 1 reply: {list(data)}")
    return Group1(bumps=bumps(data[0], sci), wall=bool(data[1]),
                  cliffs=(bool(data[2]), bool(data[3]), bool(data[4]), bool(data[5])))


def stream_frame(packets: dict[int, bytes]) -> bytes:
    """Encode one stream frame ``[19][N][id][data]...[checksum]`` (the emulator's side)."""
    body = b"".join(bytes([pid]) + data for pid, data in packets.items())
    frame = bytes([STREAM_HEADER, len(body)]) + body
    return frame + bytes([(-sum(frame)) & 0xFF])


class StreamParser:
    """Frames out of a byte stream that may start mid-frame, lose bytes or carry junk.

    Feed it bytes; it yields each frame's packets as ``{id: data}``. On a bad checksum or a
    frame that does not parse it slides one byte past the header and looks for the next 19.
    """

    def __init__(self, sizes: dict[int, int] | None = None) -> None:
        self.sizes = {**PACKET_SIZES, **(sizes or {})}
        self.buffer = bytearray()
        self.dropped = 0

    def feed(self, data: bytes) -> Iterator[dict[int, bytes]]:
        """Add bytes; yield every complete, valid frame now in the buffer."""
        self.buffer += data
        while True:
            start = self.buffer.find(STREAM_HEADER)
            if start < 0:
                self.dropped += len(self.buffer)
                self.buffer.clear()
                return
            if start:
                self.dropped += start
                del self.buffer[:start]
            if len(self.buffer) < 2:
                return
            n = self.buffer[1]
            if len(self.buffer) < n + 3:
                return
            frame = bytes(self.buffer[:n + 3])
            packets = self._packets(frame[2:2 + n]) if sum(frame) & 0xFF == 0 else None
            if packets is None:
                self.dropped += 1
                del self.buffer[:1]
                continue
            del self.buffer[:n + 3]
            yield packets

    def _packets(self, body: bytes) -> dict[int, bytes] | None:
        out: dict[int, bytes] = {}
        i = 0
        while i < len(body):
            size = self.sizes.get(body[i])
            if size is None or i + 1 + size > len(body):
                return None
            out[body[i]] = body[i + 1:i + 1 + size]
            i += 1 + size
        return out
