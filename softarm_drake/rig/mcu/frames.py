"""The valve serial protocol's wire format and the MCU's codec, shared by
both sides: the reference MCU program (``main.py`` beside this file) and the
host (``softarm_drake.rig.serial_frames`` adds the host's ``struct``
codec, the MCU clock unwrapping and the version check on top of this file).
docs/rig.md, "The frame", describes the protocol; the comments below are the
reference. It runs unchanged under MicroPython and CPython, and what the MCU
runs per frame allocates nothing (docs/rig.md, "The valve MCU").
"""

# Every frame, both directions, little-endian:
#
#   offset  size  field
#   0       2     sync        0xA5 0x5A
#   2       1     type        see below
#   3       2     sequence    uint16, +1 per frame sent (wraps)
#   5       1     length      payload bytes, 0..64
#   6       n     payload
#   6+n     2     crc         CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF)
#                             over type, sequence, length and payload
#
#   type  direction    payload
#   0x01  host -> MCU  SET_PRESSURES  5 x float32 set-points (Pa): pea, b1, b2, b3, b4
#   0x02  host -> MCU  VENT           none: every valve to 0 Pa (exhaust)
#   0x03  host -> MCU  HEARTBEAT      uint32 host clock (ms)
#   0x04  host -> MCU  HELLO          none: asks for MCU_HELLO
#   0x81  MCU -> host  PRESSURES      uint32 MCU clock (us; wraps at 2**30, as MicroPython's
#                                     ticks_us on every port), 5 x float32 readings (Pa)
#   0x82  MCU -> host  MCU_STATUS     uint8 state (0 ok, 1 vented), uint16 bad frames seen
#   0x83  MCU -> host  MCU_HELLO      uint16 protocol version, uint16 watchdog (ms), then
#                                     (uint8 type, uint8 payload size) for each of the
#                                     five data frames above, in the table's order
#
# The header, the CRC and HELLO / MCU_HELLO are the same in every protocol
# version, so a host can always ask an MCU which version it speaks; the host
# sends no set-point to an MCU whose version or payload sizes differ from its
# own. The MCU sends MCU_HELLO at boot and when asked, and MCU_STATUS every
# 100 ms and at once when it vents.
#
# A receiver scans for the sync bytes, reads the header, waits for the whole
# frame and checks the CRC. A frame with a bad CRC, a length above 64, an
# unknown type or a payload of the wrong size is counted and dropped, never
# acted on; the scan then restarts one byte after the rejected sync, so a
# corrupt byte costs at most the frames it touches.
#
# Only what MicroPython's own modules offer: struct.calcsize (MicroPython has
# no struct.Struct), plain classes, no annotations, no f-strings (the small
# ports are built without them). The MCU reads and writes payloads with the
# integer helpers below (whole pascals as ints), because a float is a heap
# object on most ports and the loop allocates nothing. They are written by
# hand (no MicroPython module turns float32 bytes into an int without a float
# in between) and tests/test_bridge.py checks them against struct on every
# kind of float32.

import struct

#: the protocol this codec speaks (MCU_HELLO); 1 was the first, without HELLO
PROTOCOL_VERSION = 2

SYNC = b"\xa5\x5a"
HEADER = "<BHB"  # type, sequence, length
HEADER_SIZE = struct.calcsize(HEADER)
PAYLOAD_AT = 2 + HEADER_SIZE  # a payload's first byte in its frame
CRC = "<H"
MAX_PAYLOAD = 64

SET_PRESSURES = 0x01
VENT = 0x02
HEARTBEAT = 0x03
HELLO = 0x04
PRESSURES = 0x81
MCU_STATUS = 0x82
MCU_HELLO = 0x83

#: the data frames whose payload sizes MCU_HELLO states, in its order
DATA_FRAMES = (SET_PRESSURES, VENT, HEARTBEAT, PRESSURES, MCU_STATUS)

#: payload format per type (None: no payload)
PAYLOADS = {
    SET_PRESSURES: "<5f",
    VENT: None,
    HEARTBEAT: "<I",
    HELLO: None,
    PRESSURES: "<I5f",
    MCU_STATUS: "<BH",
    MCU_HELLO: "<HH10B",
}
#: payload size per type (bytes)
PAYLOAD_SIZES = {t: 0 if f is None else struct.calcsize(f) for t, f in PAYLOADS.items()}
NAMES = {
    SET_PRESSURES: "SET_PRESSURES",
    VENT: "VENT",
    HEARTBEAT: "HEARTBEAT",
    HELLO: "HELLO",
    PRESSURES: "PRESSURES",
    MCU_STATUS: "MCU_STATUS",
    MCU_HELLO: "MCU_HELLO",
}

MCU_OK = 0
MCU_VENTED = 1

#: the MCU's clock in PRESSURES wraps here: MicroPython's ``ticks_us`` period on every
#: port (2**30 us, about 17.9 min); the host unwraps it
TICKS_PERIOD = 1 << 30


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
    return PAYLOAD_AT + PAYLOAD_SIZES[frame_type] + 2


# --- integer payload helpers: what the MCU's loop uses (no allocation) -------------


def put_u8(buf, i, v):
    buf[i] = v & 0xFF


def put_u16(buf, i, v):
    buf[i] = v & 0xFF
    buf[i + 1] = (v >> 8) & 0xFF


def put_u32(buf, i, v):
    """``v`` (an int below 2**30 on a board: a small int) as uint32 LE."""
    buf[i] = v & 0xFF
    buf[i + 1] = (v >> 8) & 0xFF
    buf[i + 2] = (v >> 16) & 0xFF
    buf[i + 3] = (v >> 24) & 0xFF


def get_u16(buf, i):
    return buf[i] | (buf[i + 1] << 8)


#: what :func:`get_pa` returns for a NaN
NAN_PA = -1
#: the largest magnitude :func:`put_f32_int` writes (float32 holds every int up to it exactly)
F32_INT_MAX = (1 << 24) - 1


def get_pa(buf, i, ceiling):
    """The float32 at ``buf[i:i+4]`` as whole pascals, rounded to nearest
    and clamped to ``[0, ceiling]`` (an int below 2**23): negative values,
    -0 and -inf give 0, +inf and anything above give ``ceiling``, a NaN gives
    :data:`NAN_PA`. Integer arithmetic only."""
    b2 = buf[i + 2]
    b3 = buf[i + 3]
    exponent = ((b3 & 0x7F) << 1) | (b2 >> 7)
    fraction = ((b2 & 0x7F) << 16) | (buf[i + 1] << 8) | buf[i]
    if exponent == 0xFF:
        if fraction:
            return NAN_PA
        return 0 if b3 & 0x80 else ceiling
    if b3 & 0x80 or exponent == 0:  # negative, or zero / subnormal (below 1.2e-38)
        return 0
    shift = 150 - exponent  # value = (2**23 + fraction) * 2**-shift
    if shift <= 0:
        return ceiling  # at least 2**23
    if shift > 24:
        return 0  # below 0.5
    v = ((0x800000 | fraction) + (1 << (shift - 1))) >> shift
    return ceiling if v > ceiling else v


def put_f32_int(buf, i, v):
    """The int ``v`` as a float32 at ``buf[i:i+4]``, exactly (clamped to
    +-:data:`F32_INT_MAX`). Integer arithmetic only."""
    sign = 0
    if v < 0:
        sign = 0x80
        v = -v
    if v > F32_INT_MAX:
        v = F32_INT_MAX
    if v == 0:
        buf[i] = buf[i + 1] = buf[i + 2] = 0
        buf[i + 3] = sign
        return
    e = 0  # floor(log2(v)), at most 23
    t = v >> 1
    while t:
        t >>= 1
        e += 1
    mantissa = (v << (23 - e)) & 0x7FFFFF
    biased = e + 127
    buf[i] = mantissa & 0xFF
    buf[i + 1] = (mantissa >> 8) & 0xFF
    buf[i + 2] = ((mantissa >> 16) & 0x7F) | ((biased & 1) << 7)
    buf[i + 3] = sign | (biased >> 1)


def put_hello(buf, sequence, watchdog_ms):
    """The MCU_HELLO frame of this codec into ``buf``; returns its length."""
    begin(buf, MCU_HELLO, sequence)
    put_u16(buf, PAYLOAD_AT, PROTOCOL_VERSION)
    put_u16(buf, PAYLOAD_AT + 2, watchdog_ms)
    for k in range(len(DATA_FRAMES)):
        buf[PAYLOAD_AT + 4 + 2 * k] = DATA_FRAMES[k]
        buf[PAYLOAD_AT + 5 + 2 * k] = PAYLOAD_SIZES[DATA_FRAMES[k]]
    return seal(buf, MCU_HELLO)


def begin(buf, frame_type, sequence):
    """Write the sync and header of a ``frame_type`` frame into ``buf``;
    the payload goes from :data:`PAYLOAD_AT`, then :func:`seal`."""
    buf[0] = 0xA5
    buf[1] = 0x5A
    buf[2] = frame_type
    put_u16(buf, 3, sequence)
    buf[5] = PAYLOAD_SIZES[frame_type]


def seal(buf, frame_type):
    """Write the CRC of the frame in ``buf``; returns its length."""
    end = PAYLOAD_AT + PAYLOAD_SIZES[frame_type]
    put_u16(buf, end, crc16_ccitt(buf, 0xFFFF, 2, end))
    return end + 2


class ParserStats:
    """What a parser has seen: valid frames and each kind of rejection
    (``last_rejection``: a constant string naming the latest)."""

    def __init__(self):
        self.frames = 0
        self.bad_crc = 0
        self.bad_length = 0
        self.unknown_type = 0
        self.garbage_bytes = 0
        self.last_rejection = ""

    @property
    def dropped(self):
        """Frames rejected (bad CRC, length or type)."""
        return self.bad_crc + self.bad_length + self.unknown_type


class FrameParser:
    """Streaming receiver in a preallocated buffer of ``size`` bytes.

    :meth:`push` bytes in, then while :meth:`next` is true, the frame's
    ``type``, ``sequence`` and payload (``buf[offset:offset + length]``) are
    attributes, valid until the next call: no allocation. (The host's
    ``feed``, which returns frame objects, is in ``serial_frames``.)"""

    def __init__(self, size=256):
        self.buf = bytearray(size)
        self.held = 0  # bytes in buf
        self.start = 0  # the first unread one
        self.type = 0
        self.sequence = 0
        self.offset = 0
        self.length = 0
        self.stats = ParserStats()

    def push(self, data, begin=0, end=None):
        """Copy ``data[begin:end]`` in, as much as fits; returns how many
        bytes were taken (call :meth:`next` until false, then push the rest)."""
        buf = self.buf
        if self.start:  # compact: the unread bytes to the front
            held = self.held - self.start
            start = self.start
            for i in range(held):
                buf[i] = buf[start + i]
            self.held = held
            self.start = 0
        end = len(data) if end is None else end
        n = end - begin
        room = len(buf) - self.held
        if n > room:
            n = room
        held = self.held
        for i in range(n):
            buf[held + i] = data[begin + i]
        self.held = held + n
        return n

    def _reject(self, why):
        self.stats.last_rejection = why

    def next(self):
        """Find the next valid frame in what was pushed; false when none is whole yet."""
        buf = self.buf
        stats = self.stats
        held = self.held
        while True:
            s = self.start
            while s + 1 < held and not (buf[s] == 0xA5 and buf[s + 1] == 0x5A):
                s += 1
            if s + 1 >= held and not (s < held and buf[s] == 0xA5):
                s = held  # no sync, nor the first half of one at the end
            stats.garbage_bytes += s - self.start
            self.start = s
            if held - s < PAYLOAD_AT:
                return False
            length = buf[s + 5]
            if length > MAX_PAYLOAD:
                stats.bad_length += 1
                self._reject("length above 64")
                self.start = s + 1
                continue
            end = s + PAYLOAD_AT + length + 2
            if held < end:
                return False
            if get_u16(buf, end - 2) != crc16_ccitt(buf, 0xFFFF, s + 2, end - 2):
                stats.bad_crc += 1
                self._reject("bad CRC")
                self.start = s + 1
                continue
            frame_type = buf[s + 2]
            self.start = end
            if frame_type not in PAYLOAD_SIZES or PAYLOAD_SIZES[frame_type] != length:
                stats.unknown_type += 1
                self._reject("unknown type or payload size")
                continue
            stats.frames += 1
            self.type = frame_type
            self.sequence = get_u16(buf, s + 3)
            self.offset = s + PAYLOAD_AT
            self.length = length
            return True
