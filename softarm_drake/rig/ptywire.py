"""A serial line on one machine, with a tap: two pseudo-terminals joined by
a thread that sees every frame (POSIX only). For trying the serial bridge
against the reference MCU program without hardware, and for the tests and
benchmarks that do::

    wire = PtyWire(); wire.start()
    # python softarm_drake/rig/mcu/main.py --port <wire.mcu>
    # python -m softarm_drake.serial_bridge --port <wire.host>
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty

import numpy as np

from softarm_drake.rig import serial_frames as fr


def _write_all(fd: int, data: bytes, halt: threading.Event) -> None:
    """A non-blocking pty may take part of a write: pass the rest on when it
    can, until the wire is closed. A reader that stopped reading (a killed
    bridge, a stopped MCU program) fills the pty's buffer; the wire then waits
    for it, as a UART's sender would, but never past :meth:`PtyWire.close`
    (which would otherwise wait on this thread for ever)."""
    while data and not halt.is_set():
        try:
            data = data[os.write(fd, data) :]
        except BlockingIOError:
            select.select([], [fd], [], 0.01)


class PtyWire(threading.Thread):
    """Two pseudo-terminals joined back to back: the host (the bridge) opens
    :attr:`host`, the MCU program :attr:`mcu`. The wire copies the bytes both
    ways, parses and timestamps every frame the host sends
    (:attr:`to_mcu`), keeps every frame the MCU sends (:attr:`from_mcu`), and
    corrupts every ``corrupt_every``-th PRESSURES frame (a payload bit: the
    CRC catches it). Start it, then the two ends; :meth:`close` when done."""

    def __init__(self, corrupt_every: int = 0):
        super().__init__(daemon=True)
        self._host_master, host_slave = os.openpty()
        self._mcu_master, mcu_slave = os.openpty()
        for fd in (host_slave, mcu_slave):
            tty.setraw(fd)
        self.host, self.mcu = os.ttyname(host_slave), os.ttyname(mcu_slave)
        self._slaves = (host_slave, mcu_slave)  # kept open so the ptys stay up
        self.corrupt_every = corrupt_every
        self.to_mcu: list[tuple[float, fr.Frame]] = []
        self.from_mcu: list[fr.Frame] = []
        self.corrupted = 0
        self._down, self._up = fr.FrameParser(), fr.FrameParser()
        self._halt = threading.Event()

    def run(self):
        masters = (self._host_master, self._mcu_master)
        for fd in masters:
            os.set_blocking(fd, False)
        while not self._halt.is_set():
            ready, _, _ = select.select(masters, [], [], 0.01)
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except (BlockingIOError, OSError):
                    continue
                if fd == self._host_master:
                    now = time.monotonic()
                    self.to_mcu += [(now, f) for f in self._down.feed(data)]
                    _write_all(self._mcu_master, data, self._halt)
                else:
                    _write_all(self._host_master, self._tamper(data), self._halt)

    def _tamper(self, data: bytes) -> bytes:
        """Pass the MCU's bytes on, frame by frame, corrupting some."""
        out = b""
        for f in self._up.feed(data):
            self.from_mcu.append(f)
            frame = bytearray(fr.encode(f.type, f.sequence, f.values))
            if self.corrupt_every and f.type == fr.PRESSURES and f.sequence % self.corrupt_every == 3:
                frame[8] ^= 0x40
                self.corrupted += 1
            out += bytes(frame)
        return out

    def commands(self):
        """What the host commanded, heartbeats and HELLOs left out: [(time, 'vent' | pressures)]."""
        return [
            (t, "vent" if f.type == fr.VENT else tuple(f.values))
            for t, f in self.to_mcu
            if f.type in (fr.VENT, fr.SET_PRESSURES)
        ]

    def last_mcu_state(self):
        states = [f.values[0] for f in self.from_mcu if f.type == fr.MCU_STATUS]
        return states[-1] if states else None

    def last_readings(self):
        readings = [f.values[1:] for f in self.from_mcu if f.type == fr.PRESSURES]
        return np.array(readings[-1]) if readings else None

    def close(self):
        self._halt.set()
        self.join()
        for fd in (self._host_master, self._mcu_master, *self._slaves):
            os.close(fd)
