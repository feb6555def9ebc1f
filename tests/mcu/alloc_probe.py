"""Run under MicroPython from the MCU program's folder (tests/test_bridge.py):
how many heap bytes the MCU program's per-frame path allocates.

    micropython -X heapsize=65536 alloc_probe.py FRAMES

The host's stream (SET_PRESSURES at changing set-points, HEARTBEATs, line
noise, frames split across reads) is fed to ``main.Mcu`` through an
in-memory port, one 10 ms "tick" at a time: receive, PRESSURES, MCU_STATUS,
housekeeping, as the main loop does. After a warm-up, the collector is off
and ``gc.mem_alloc()`` is read before and after FRAMES ticks. Prints
``allocated <bytes> ticks <n> frames <n> sent <n> free <bytes>``.
"""

import gc
import struct
import sys

sys.path.insert(0, ".")  # the MCU program's folder (the working directory)
import frames  # noqa: E402
import main  # noqa: E402


class Port:
    """The host's bytes, one prepared chunk per read; what the MCU writes is counted."""

    def __init__(self, chunks):
        self.chunks = chunks
        self.k = 0
        self.sent = 0

    def readinto(self, buf):
        chunk = self.chunks[self.k]
        self.k = (self.k + 1) % len(self.chunks)  # round and round: a stream of any length
        for i in range(len(chunk)):
            buf[i] = chunk[i]
        return len(chunk)

    def write(self, buf):
        self.sent += 1


def frame(frame_type, sequence, values):
    buf = bytearray(frames.frame_size(frame_type))
    frames.begin(buf, frame_type, sequence)
    fmt = frames.PAYLOADS[frame_type]
    if fmt is not None:
        struct.pack_into(fmt, buf, frames.PAYLOAD_AT, *values)
    frames.seal(buf, frame_type)
    return bytes(buf)


def stream(n):
    """n reads' worth of the host's bytes (a whole cycle when n is a multiple
    of 70): one SET_PRESSURES each (a heartbeat every tenth), some split in
    two, some with noise before them."""
    chunks = []
    carry = b""
    for k in range(n):
        data = frame(frames.SET_PRESSURES, k, [1000.0 + 37.25 * k, 2e3, 0.0, 1.5e4, 0.0])
        if k % 10 == 0:
            data += frame(frames.HEARTBEAT, k, [k])
        if k % 7 == 3:
            data = b"\x00\x13\xa5" + data  # line noise, a false sync among it
        data = carry + data
        carry = b""
        if k % 5 == 2:  # the rest comes with the next read
            carry = data[20:]
            data = data[:20]
        chunks.append(data)
    return chunks


def run(ticks):
    warm = 210
    port = Port(stream(210))
    mcu = main.Mcu(port)
    now = main.ticks_ms()

    def tick():
        mcu.receive(now)
        mcu.report_pressures()
        mcu.report_status()
        mcu.housekeeping(now)

    for _ in range(warm):
        tick()
    gc.collect()
    gc.disable()
    before = gc.mem_alloc()
    for _ in range(ticks):
        tick()
    allocated = gc.mem_alloc() - before
    gc.enable()
    print(
        "allocated", allocated, "ticks", ticks, "frames", mcu.frames, "sent", port.sent, "free", gc.mem_free()
    )
    assert mcu.state == frames.MCU_OK and mcu.parser.stats.dropped == 0, "a probe frame was not accepted"


run(int(sys.argv[1]) if len(sys.argv) > 1 else 2000)
