"""Every run over LCM, recorded: the standard LCM log format (``lcm-logplayer``
and ``lcm.EventLog`` read it), and reading it back, damage and all.

:class:`RunLog` writes every message of the bus (what the process sends and
what it receives; on UDP multicast a process hears its own messages) with its
receive time. Its first event, on channel :data:`HEADER_CHANNEL`, is a JSON
document naming the package version, the process, the LCM URL and the whole
scenario (``yaml_dump_typed``), so a log can be replayed without the
scenario file (``python -m softarm_drake.replay``).

:func:`read_log` reads a log up to any damage (a truncated or corrupt tail)
and says where the damage starts.
"""

from __future__ import annotations

import dataclasses as dc
import json
import os
import time
from pathlib import Path

import lcm

from softarm_drake import __version__
from softarm_drake.errors import InputError

HEADER_CHANNEL = "SOFTARM_LOG_HEADER"
FORMAT = "softarm_drake run log 1"


def wall_utime() -> int:
    return time.time_ns() // 1000


class RunLog:
    """An LCM log of everything on ``bus`` (a :class:`~.transport.LcmBus`)
    from now on; the process's polls of the bus feed it.

    Args:
        bus: the process's bus.
        path: the log file (created; its directory must exist).
        header: what the first event records (merged with the version,
            the format and the start time).
    """

    def __init__(self, bus, path, header: dict):
        self.path = Path(path)
        self._log = lcm.EventLog(str(self.path), "w", overwrite=True)
        self.events = 0
        document = {
            "format": FORMAT,
            "package_version": __version__,
            "lcm_url": bus.url,
            "channel_suffix": bus.suffix,
            "started_wall_utime": wall_utime(),
            **header,
        }
        self._write(HEADER_CHANNEL, json.dumps(document).encode())
        bus.subscribe_all(self._write)

    def _write(self, channel: str, data: bytes) -> None:
        if self._log is not None:
            self._log.write_event(wall_utime(), channel, data)
            self.events += 1

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


def scenario_header(scenario, process: str, **extra) -> dict:
    """The header fields for a process running ``scenario`` (``extra``:
    more of them, e.g. the scenario file and the knowledge database used)."""
    from pydrake.common.yaml import yaml_dump_typed

    return {
        "process": process,
        "scenario_name": scenario.name,
        "scenario_yaml": yaml_dump_typed(scenario),
        **extra,
    }


@dc.dataclass
class Event:
    utime: int  # receive time (wall clock, µs since the epoch)
    channel: str
    data: bytes


@dc.dataclass
class LogContents:
    """A log's events (in file order), its header and where it was damaged."""

    path: Path
    header: dict
    events: list[Event]
    damage: str = ""  # '' = read to its end cleanly

    def channel(self, name: str) -> list[Event]:
        return [e for e in self.events if e.channel == name]


def read_log(path) -> LogContents:
    """Read an LCM log up to any damage (InputError if nothing is usable)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"LCM log not found: {path}")
    if os.path.getsize(path) == 0:
        raise InputError(f"{path}: empty file, not an LCM log")
    try:
        log = lcm.EventLog(str(path), "r")
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot open as an LCM log: {exc}") from exc
    events, damage = [], ""
    try:
        size = log.size()
        while True:
            offset = log.tell()
            try:
                e = log.read_next_event()
            except (OSError, ValueError) as exc:  # the reader refused the bytes at offset
                damage = f"damaged at byte {offset} of {size} (after {len(events)} events): {exc}"
                break
            if e is None:
                if offset < size:  # the reader stopped before the end: a cut or corrupt tail
                    damage = f"truncated or damaged at byte {offset} of {size} (after {len(events)} events)"
                break
            events.append(Event(int(e.timestamp), e.channel, bytes(e.data)))
    finally:
        log.close()
    header = {}
    if events and events[0].channel == HEADER_CHANNEL:
        try:
            header = json.loads(events[0].data)
        except (json.JSONDecodeError, UnicodeDecodeError):
            damage = damage or "damaged header"
    if not events:
        raise InputError(f"{path}: no usable LCM event: not an LCM log, or damaged from its first byte")
    return LogContents(path, header, events, damage)
