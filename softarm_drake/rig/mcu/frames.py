"""The framed serial protocol between the host and the valve MCU, written
once for both sides: the host (``softarm_drake.rig.bridge``, the
serial bridge) and the reference MCU program (``main.py`` beside this file)
import it. It runs unchanged under MicroPython and CPython, so it uses only
``struct`` and plain classes (no dataclasses, no annotations).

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
    0x81  MCU -> host  PRESSURES      uint32 MCU clock (us), 5 x float32 readings (Pa)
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
HEADER = struct.Struct("<BHB")  # type, sequence, length
CRC = struct.Struct("<H")
MAX_PAYLOAD = 64

SET_PRESSURES = 0x01
VENT = 0x02
HEARTBEAT = 0x03
PRESSURES = 0x81
MCU_STATUS = 0x82

#: payload layout per type (None: no payload)
PAYLOADS = {
    SET_PRESSURES: struct.Struct("<5f"),
    VENT: None,
    HEARTBEAT: struct.Struct("<I"),
    PRESSURES: struct.Struct("<I5f"),
    MCU_STATUS: struct.Struct("<BH"),
}
NAMES = {
    SET_PRESSURES: "SET_PRESSURES",
    VENT: "VENT",
    HEARTBEAT: "HEARTBEAT",
    PRESSURES: "PRESSURES",
    MCU_STATUS: "MCU_STATUS",
}

MCU_OK = 0
MCU_VENTED = 1


def crc16_ccitt(data, crc=0xFFFF):
    """CRC-16/CCITT-FALSE (check value of b'123456789': 0x29B1)."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def encode(frame_type, sequence, values=()):
    """One frame of ``frame_type`` with ``values`` packed per :data:`PAYLOADS`."""
    layout = PAYLOADS[frame_type]
    payload = b"" if layout is None else layout.pack(*values)
    body = HEADER.pack(frame_type, sequence & 0xFFFF, len(payload)) + payload
    return SYNC + body + CRC.pack(crc16_ccitt(body))


class Frame:
    """A valid frame: its type, sequence and unpacked payload values."""

    def __init__(self, frame_type, sequence, values):
        self.type = frame_type
        self.sequence = sequence
        self.values = values

    def __repr__(self):
        return f"Frame({NAMES.get(self.type, hex(self.type))}, {self.sequence}, {self.values!r})"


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
            if len(buf) - start < 2 + HEADER.size:
                break
            ftype, seq, length = HEADER.unpack_from(buf, start + 2)
            if length > MAX_PAYLOAD:
                self.stats.bad_length += 1
                start += 1
                continue
            end = start + 2 + HEADER.size + length + 2
            if len(buf) < end:
                break
            body = buf[start + 2 : end - 2]
            if CRC.unpack_from(buf, end - 2)[0] != crc16_ccitt(body):
                self.stats.bad_crc += 1
                start += 1
                continue
            layout = PAYLOADS.get(ftype, False)
            size = 0 if layout is None else (layout.size if layout else -1)
            if layout is False or size != length:
                self.stats.unknown_type += 1
                start = end
                continue
            values = () if layout is None else layout.unpack(body[HEADER.size :])
            start = end
            self.stats.frames += 1
            out.append(Frame(ftype, seq, values))
        self._buf = buf[start:]
        return out
