"""The host's side of the valve serial protocol: the wire format and the
MCU's allocation-free codec of :mod:`softarm_drake.rig.mcu.frames` (re-exported
here, so the host imports one module), plus what only the host needs: frames
encoded and decoded with ``struct``, the MCU's wrapping clock unwrapped, and
the check of an MCU's MCU_HELLO. The frame table is in ``mcu/frames.py`` and
docs/rig.md ("The frame").
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from softarm_drake.rig.mcu import frames as _wire
from softarm_drake.rig.mcu.frames import (  # noqa: F401 - the protocol, for the host's one import
    DATA_FRAMES,
    F32_INT_MAX,
    HEADER_SIZE,
    HEARTBEAT,
    HELLO,
    MAX_PAYLOAD,
    MCU_HELLO,
    MCU_OK,
    MCU_STATUS,
    MCU_VENTED,
    NAMES,
    NAN_PA,
    PAYLOAD_AT,
    PAYLOAD_SIZES,
    PAYLOADS,
    PRESSURES,
    PROTOCOL_VERSION,
    SET_PRESSURES,
    SYNC,
    TICKS_PERIOD,
    VENT,
    ParserStats,
    begin,
    crc16_ccitt,
    frame_size,
    get_pa,
    get_u16,
    put_f32_int,
    put_hello,
    put_u8,
    put_u16,
    put_u32,
    seal,
)


class McuClock:
    """The host's view of the MCU's wrapping microsecond clock: each reading
    (``0 <= raw < TICKS_PERIOD``) becomes seconds since the first one,
    monotonic across wraps (a step is taken as the shortest way round the
    period, as ``time.ticks_diff`` does)."""

    def __init__(self):
        self.last: int | None = None
        self.us = 0

    def seconds(self, raw) -> float:
        raw = int(raw) & (TICKS_PERIOD - 1)
        if self.last is not None:
            half = TICKS_PERIOD // 2
            self.us += ((raw - self.last + half) & (TICKS_PERIOD - 1)) - half
        self.last = raw
        return self.us * 1e-6


def encode_into(buf, frame_type: int, sequence: int, values=()) -> int:
    """Write one frame of ``frame_type`` with ``values`` packed per
    :data:`PAYLOADS` into ``buf`` (a bytearray of at least
    :func:`frame_size` bytes); returns its length."""
    begin(buf, frame_type, sequence)
    fmt = PAYLOADS[frame_type]
    if fmt is not None:
        struct.pack_into(fmt, buf, PAYLOAD_AT, *values)
    return seal(buf, frame_type)


def encode(frame_type: int, sequence: int, values=()) -> bytes:
    """One frame of ``frame_type`` with ``values`` packed per :data:`PAYLOADS`."""
    buf = bytearray(frame_size(frame_type))
    encode_into(buf, frame_type, sequence, values)
    return bytes(buf)


def hello_values(watchdog_ms: int, *, version: int = PROTOCOL_VERSION, sizes=None) -> list[int]:
    """MCU_HELLO's payload values, for this codec or (``version``, ``sizes``:
    a type -> payload size dict) for another build."""
    sizes = PAYLOAD_SIZES if sizes is None else sizes
    values = [version, watchdog_ms]
    for t in DATA_FRAMES:
        values += [t, sizes[t]]
    return values


def check_hello(values) -> str:
    """Why an MCU whose MCU_HELLO carried ``values`` cannot be driven by this
    host ('' when it can): another protocol version, or a data frame of
    another payload size."""
    version, _, *pairs = values
    if version != PROTOCOL_VERSION:
        return (
            f"the MCU speaks protocol version {version}, this host version {PROTOCOL_VERSION}: "
            "flash the MCU program of this release (docs/rig.md, 'The valve MCU')"
        )
    for k, t in enumerate(DATA_FRAMES):
        got_type, got_size = pairs[2 * k], pairs[2 * k + 1]
        if got_type != t:
            return f"the MCU's MCU_HELLO lists frame type {got_type:#04x} where {NAMES[t]} belongs"
        if got_size != PAYLOAD_SIZES[t]:
            return f"the MCU's {NAMES[t]} payload is {got_size} bytes, this host's {PAYLOAD_SIZES[t]}"
    return ""


@dataclass(frozen=True)
class Frame:
    """A valid frame: its type, sequence and unpacked payload values."""

    type: int
    sequence: int
    values: tuple

    def __repr__(self) -> str:
        return f"Frame({NAMES.get(self.type, hex(self.type))}, {self.sequence}, {self.values!r})"


class FrameParser(_wire.FrameParser):
    """The MCU's streaming parser (same scan, same rejections), with the
    host's :meth:`feed`: the valid frames as :class:`Frame` objects."""

    def values(self) -> tuple:
        """The current frame's payload unpacked per :data:`PAYLOADS`."""
        fmt = PAYLOADS[self.type]
        return () if fmt is None else struct.unpack_from(fmt, self.buf, self.offset)

    def feed(self, data) -> list[Frame]:
        """Every valid frame completed by ``data``."""
        out: list[Frame] = []
        taken, total = 0, len(data)
        while True:
            taken += self.push(data, taken, total)
            while self.next():
                out.append(Frame(self.type, self.sequence, self.values()))
            if taken >= total:
                return out
