"""The framed serial protocol between the host and the valve MCU.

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
    0x81  MCU -> host  PRESSURES      uint32 MCU clock (µs), 5 x float32 readings (Pa)
    0x82  MCU -> host  MCU_STATUS     uint8 state (0 ok, 1 vented), uint16 bad frames seen

A receiver scans for the sync bytes, reads the header, waits for the whole
frame and checks the CRC. A frame with a bad CRC, a length above 64, an
unknown type or a payload of the wrong size is *counted and dropped* (never
acted on); the scan then restarts one byte after the rejected sync, so a
corrupt byte costs at most the frames it touches. The MCU side is expected
to vent when no valid frame arrives for 500 ms (the bridge sends a heartbeat
every 100 ms).
"""

import dataclasses as dc
import struct

SYNC = b"\xa5\x5a"
HEADER = struct.Struct("<BHB")  # type, sequence, length
MAX_PAYLOAD = 64

SET_PRESSURES, VENT, HEARTBEAT = 0x01, 0x02, 0x03
PRESSURES, MCU_STATUS = 0x81, 0x82

#: payload layout per type (None: no payload)
PAYLOADS = {
    SET_PRESSURES: struct.Struct("<5f"),
    VENT: None,
    HEARTBEAT: struct.Struct("<I"),
    PRESSURES: struct.Struct("<I5f"),
    MCU_STATUS: struct.Struct("<BH"),
}


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (check value of b'123456789': 0x29B1)."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def encode(frame_type: int, sequence: int, values=()) -> bytes:
    """One frame of ``frame_type`` with ``values`` packed per :data:`PAYLOADS`."""
    layout = PAYLOADS[frame_type]
    payload = b"" if layout is None else layout.pack(*values)
    body = HEADER.pack(frame_type, sequence & 0xFFFF, len(payload)) + payload
    return SYNC + body + struct.pack("<H", crc16_ccitt(body))


@dc.dataclass
class Frame:
    type: int
    sequence: int
    values: tuple


@dc.dataclass
class ParserStats:
    frames: int = 0
    bad_crc: int = 0
    bad_length: int = 0
    unknown_type: int = 0
    garbage_bytes: int = 0

    @property
    def dropped(self) -> int:
        return self.bad_crc + self.bad_length + self.unknown_type


class FrameParser:
    """Streaming receiver: ``feed(bytes)`` returns the valid frames in them."""

    def __init__(self):
        self._buf = bytearray()
        self.stats = ParserStats()

    def feed(self, data: bytes) -> list[Frame]:
        self._buf += data
        out = []
        while True:
            i = self._buf.find(SYNC)
            if i < 0:
                keep = 1 if self._buf.endswith(SYNC[:1]) else 0
                self.stats.garbage_bytes += len(self._buf) - keep
                del self._buf[: len(self._buf) - keep]
                return out
            if i:
                self.stats.garbage_bytes += i
                del self._buf[:i]
            if len(self._buf) < 2 + HEADER.size:
                return out
            ftype, seq, length = HEADER.unpack_from(self._buf, 2)
            if length > MAX_PAYLOAD:
                self.stats.bad_length += 1
                del self._buf[:1]
                continue
            end = 2 + HEADER.size + length + 2
            if len(self._buf) < end:
                return out
            body = bytes(self._buf[2 : end - 2])
            (crc,) = struct.unpack_from("<H", self._buf, end - 2)
            if crc != crc16_ccitt(body):
                self.stats.bad_crc += 1
                del self._buf[:1]
                continue
            layout = PAYLOADS.get(ftype, False)
            size = 0 if layout is None else (layout.size if layout else -1)
            if layout is False or size != length:
                self.stats.unknown_type += 1
                del self._buf[:end]
                continue
            values = () if layout is None else layout.unpack(body[HEADER.size :])
            del self._buf[:end]
            self.stats.frames += 1
            out.append(Frame(ftype, seq, values))
