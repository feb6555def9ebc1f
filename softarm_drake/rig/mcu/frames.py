"""The framed serial protocol between the host and the valve MCU, written
once for both sides: the host (``softarm_drake.rig.bridge``, the
serial bridge) and the reference MCU program (``main.py`` beside this file)
import it. It runs unchanged under MicroPython and CPython, so it uses only
what MicroPython's own modules offer: ``struct.calcsize`` / ``pack`` /
``pack_into`` / ``unpack_from`` (MicroPython has no ``struct.Struct``), plain
classes (no dataclasses, no annotations) and no f-strings (the small ports
are built without them).

Every frame, both directions, little-endian::

    offset  size  field
    0       2     sync        0xA5 0x5A
    2       1     type        see below
    3       2     sequence    uint16, +1 per frame sent (wraps)
    5       1     length      payload bytes, 0..64
    6       n     payload
    6+n     2     crc         CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF)
                              over type, sequence, length and payload

    type  direction    payload
    0x01  host -> MCU  SET_PRESSURES  5 x float32 set-points (Pa): pea, b1, b2, b3, b4
    0x02  host -> MCU  VENT           none: every valve to 0 Pa (exhaust)
    0x03  host -> MCU  HEARTBEAT      uint32 host clock (ms)
    0x81  MCU -> host  PRESSURES      uint32 MCU clock (us; wraps at 2**30, as MicroPython's
                                      ticks_us on every port), 5 x float32 readings (Pa)
    0x82  MCU -> host  MCU_STATUS     uint8 state (0 ok, 1 vented), uint16 bad frames seen

A receiver scans for the sync bytes, reads the header, waits for the whole
frame and checks the CRC. A frame with a bad CRC, a length above 64, an
unknown type or a payload of the wrong size is counted and dropped, never
acted on; the scan then restarts one byte after the rejected sync, so a
corrupt byte costs at most the frames it touches. The MCU vents on its own
when no valid frame arrives for 500 ms; the host sends a heartbeat every
100 ms while its controller is alive.
"""

import struct

SYNC = b"\xa5\x5a"
HEADER = "<BHB"  # type, sequence, length
HEADER_SIZE = struct.calcsize(HEADER)
CRC = "<H"
MAX_PAYLOAD = 64

SET_PRESSURES = 0x01
VENT = 0x02
HEARTBEAT = 0x03
PRESSURES = 0x81
MCU_STATUS = 0x82

#: payload format per type (None: no payload)
PAYLOADS = {
    SET_PRESSURES: "<5f",
    VENT: None,
    HEARTBEAT: "<I",
    PRESSURES: "<I5f",
    MCU_STATUS: "<BH",
}
#: payload size per type (bytes)
PAYLOAD_SIZES = {t: 0 if f is None else struct.calcsize(f) for t, f in PAYLOADS.items()}
NAMES = {
    SET_PRESSURES: "SET_PRESSURES",
    VENT: "VENT",
    HEARTBEAT: "HEARTBEAT",
    PRESSURES: "PRESSURES",
    MCU_STATUS: "MCU_STATUS",
}

MCU_OK = 0
MCU_VENTED = 1

#: the MCU's clock in PRESSURES wraps here: MicroPython's ``ticks_us`` period on every
#: port (2**30 us, about 17.9 min); the host unwraps it (:class:`McuClock`)
TICKS_PERIOD = 1 << 30


class McuClock:
    """The host's view of the MCU's wrapping microsecond clock: each reading
    (``0 <= raw < TICKS_PERIOD``) becomes seconds since the first one,
    monotonic across wraps (a step is taken as the shortest way round the
    period, as ``time.ticks_diff`` does)."""

    def __init__(self):
        self.last = None
        self.us = 0

    def seconds(self, raw):
        raw = int(raw) & (TICKS_PERIOD - 1)
        if self.last is not None:
            half = TICKS_PERIOD // 2
            self.us += ((raw - self.last + half) & (TICKS_PERIOD - 1)) - half
        self.last = raw
        return self.us * 1e-6


def crc16_ccitt(data, crc=0xFFFF, start=0, end=None):
    """CRC-16/CCITT-FALSE of ``data[start:end]`` (check value of
    b'123456789': 0x29B1), without copying the slice."""
    for i in range(start, len(data) if end is None else end):
        crc ^= data[i] << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def frame_size(frame_type):
    """Bytes of a whole frame of ``frame_type``."""
    return 2 + HEADER_SIZE + PAYLOAD_SIZES[frame_type] + 2


def encode_into(buf, frame_type, sequence, values=()):
    """Write one frame of ``frame_type`` into ``buf`` (a bytearray of at
    least :func:`frame_size` bytes) and return its length: no allocation,
    for a board's main loop."""
    fmt = PAYLOADS[frame_type]
    n = PAYLOAD_SIZES[frame_type]
    buf[0] = 0xA5
    buf[1] = 0x5A
    struct.pack_into(HEADER, buf, 2, frame_type, sequence & 0xFFFF, n)
    if fmt is not None:
        struct.pack_into(fmt, buf, 2 + HEADER_SIZE, *values)
    end = 2 + HEADER_SIZE + n
    struct.pack_into(CRC, buf, end, crc16_ccitt(buf, 0xFFFF, 2, end))
    return end + 2


def encode(frame_type, sequence, values=()):
    """One frame of ``frame_type`` with ``values`` packed per :data:`PAYLOADS`."""
    buf = bytearray(frame_size(frame_type))
    encode_into(buf, frame_type, sequence, values)
    return bytes(buf)


class Frame:
    """A valid frame: its type, sequence and unpacked payload values."""

    def __init__(self, frame_type, sequence, values):
        self.type = frame_type
        self.sequence = sequence
        self.values = values

    def __repr__(self):
        name = NAMES.get(self.type, hex(self.type))
        return "Frame(" + name + ", " + str(self.sequence) + ", " + repr(self.values) + ")"


class ParserStats:
    """What a parser has seen: valid frames and each kind of rejection."""

    def __init__(self):
        self.frames = 0
        self.bad_crc = 0
        self.bad_length = 0
        self.unknown_type = 0
        self.garbage_bytes = 0

    @property
    def dropped(self):
        """Frames rejected (bad CRC, length or type)."""
        return self.bad_crc + self.bad_length + self.unknown_type


class FrameParser:
    """Streaming receiver: ``feed(bytes)`` returns the valid frames in them."""

    def __init__(self):
        self._buf = b""
        self.stats = ParserStats()

    def feed(self, data):
        buf = self._buf + bytes(data)
        out = []
        start = 0  # index of the first unread byte
        while True:
            i = buf.find(SYNC, start)
            if i < 0:
                keep = 1 if buf.endswith(SYNC[:1]) and len(buf) > start else 0
                self.stats.garbage_bytes += len(buf) - start - keep
                self._buf = buf[len(buf) - keep :]
                return out
            self.stats.garbage_bytes += i - start
            start = i
            if len(buf) - start < 2 + HEADER_SIZE:
                break
            ftype, seq, length = struct.unpack_from(HEADER, buf, start + 2)
            if length > MAX_PAYLOAD:
                self.stats.bad_length += 1
                start += 1
                continue
            end = start + 2 + HEADER_SIZE + length + 2
            if len(buf) < end:
                break
            if struct.unpack_from(CRC, buf, end - 2)[0] != crc16_ccitt(buf, 0xFFFF, start + 2, end - 2):
                self.stats.bad_crc += 1
                start += 1
                continue
            if ftype not in PAYLOADS or PAYLOAD_SIZES[ftype] != length:
                self.stats.unknown_type += 1
                start = end
                continue
            fmt = PAYLOADS[ftype]
            values = () if fmt is None else struct.unpack_from(fmt, buf, start + 2 + HEADER_SIZE)
            start = end
            self.stats.frames += 1
            out.append(Frame(ftype, seq, values))
        self._buf = buf[start:]
        return out
