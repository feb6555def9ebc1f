"""Writing command outputs: all-or-nothing directories and strict JSON.

Commands write into a temporary sibling of the output directory and rename
it into place when everything succeeded, so an error or Ctrl-C never leaves a
half-written result (``docs/architecture.md``). A process killed without a
word (SIGKILL, a crash, the power) cannot clean up after itself: its
temporary siblings carry its process id and host, and the next write of
the same output on that host removes those of a process that is no longer
running (:func:`sweep_stale`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import secrets
import shutil
import socket
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np


def to_jsonable(value):
    """numpy -> Python; NaN/inf -> None (JSON has neither); a fixed pose
    (Drake's schema ``Transform``) -> translation and roll-pitch-yaw degrees."""
    if hasattr(value, "GetDeterministicValue"):  # pydrake.common.schema.Transform
        from pydrake.math import RollPitchYaw

        X = value.GetDeterministicValue()
        return {
            "translation": to_jsonable(X.translation()),
            "rpy_deg": to_jsonable(np.degrees(RollPitchYaw(X.rotation()).vector())),
        }
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def write_json(path: Path, data) -> None:
    path.write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")


def _running(pid: int) -> bool:
    """Is process ``pid`` still running (on this machine)?"""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's: running
        return True
    return True


def _host() -> str:
    """This machine as temporary siblings name it: its host name with
    anything but letters and digits as ``_``."""
    return re.sub(r"[^A-Za-z0-9]", "_", socket.gethostname())


def _writer() -> str:
    """This process as its temporary siblings name it: ``PID@HOST``. A
    directory several machines write to (a lab's network share) holds other
    hosts' writers, whose process ids mean nothing here."""
    return f"{os.getpid()}@{_host()}"


def _stale_name(name: str) -> re.Pattern:
    """The siblings a writer of ``name`` leaves while it works, named for it
    (:func:`_writer`): ``.NAME.tmp-PID@HOST-XXXX`` (being written),
    ``.NAME.old-PID@HOST`` (the result before, moved aside for an instant)
    and ``.NAME.trash-PID@HOST`` (the result before, being deleted). An
    ``old`` without a host is an earlier version's, of this host."""
    return re.compile(rf"\.{re.escape(name)}\.(tmp|old|trash)-(\d+)(?:@([A-Za-z0-9_]+))?(-[^/]*)?")


def sweep_stale(out: str | os.PathLike, *, quiet: bool = False) -> list:
    """Clean up after writers of ``out`` that were killed without a word:
    what a process of this host no longer running left beside ``out`` is
    removed, except the result before that it had moved aside in the
    instant between its two renames (``.NAME.old-PID@HOST``), which stands
    again as ``out`` where ``out`` is missing. Each is reported on stderr
    (``quiet``: not). A writer still running, another host's and anything
    else beside ``out`` are left alone. Returns [(path, what was done)]."""
    out = Path(out)
    if not out.parent.is_dir():
        return []
    pattern, done, host = _stale_name(out.name), [], _host()
    for path in sorted(out.parent.iterdir(), key=lambda p: p.name):
        m = pattern.fullmatch(path.name)
        if m is None or m.group(3) not in (None, host) or _running(int(m.group(2))):
            continue
        if m.group(3) is None and m.group(1) != "old":  # only an ``old`` may predate the host's name
            continue
        kind, pid = m.group(1), m.group(2)
        if kind == "old" and not out.exists() and not out.is_symlink():
            os.replace(path, out)
            done.append((path, "restored"))
            what = f"restored {out} from {path.name} (the result before it, left aside by process {pid})"
        else:
            _remove(path)
            done.append((path, "removed"))
            what = f"removed {path} (left half-way by process {pid}, which is no longer running)"
        if not quiet:
            print(f"note: {what}", file=sys.stderr)
    return done


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_output_dir(out: str | os.PathLike):
    """Yield a temporary directory; on success it replaces ``out``. What a
    killed writer of ``out`` left is cleaned up first (:func:`sweep_stale`)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(out)
    writer = _writer()
    tmp = Path(tempfile.mkdtemp(prefix=stale_prefix(out), dir=out.parent))
    os.chmod(tmp, 0o755)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        old = out.with_name(f".{out.name}.old-{writer}")
        os.replace(out, old)
        os.replace(tmp, out)
        # renamed before it is deleted: a kill in the middle of a long delete
        # leaves a ``trash`` sibling, never an ``old`` one that would stand again
        trash = out.with_name(f".{out.name}.trash-{writer}")
        os.replace(old, trash)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(tmp, out)


def stale_prefix(out: str | os.PathLike, what: str = "") -> str:
    """The name prefix of a temporary sibling of ``out`` that this process
    works in (``what``: what it holds, for a reader of the directory), which
    :func:`sweep_stale` removes once this process is no longer running."""
    return f".{Path(out).name}.tmp-{_writer()}-{what + '-' if what else ''}"


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "wb"):
    """Yield a file open for writing (``mode``: ``"wb"`` or ``"w"``) that
    replaces ``path`` when the block succeeds, with the permissions
    ``open`` would give it (the umask's, not ``mkstemp``'s private 0600: a
    result is meant to be shared), and is removed if it fails; what a killed
    writer of ``path`` left is cleaned up first (:func:`sweep_stale`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(path)
    while True:  # created as ``open`` would (0666 less the umask): mkstemp's is 0600
        tmp = path.with_name(stale_prefix(path) + secrets.token_hex(4))
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
    try:
        with os.fdopen(fd, mode) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_file(path: str | os.PathLike, data: bytes | str) -> None:
    """Write a single file via a temporary file and rename (:func:`atomic_file`)."""
    with atomic_file(path, "wb" if isinstance(data, bytes) else "w") as f:
        f.write(data)


class BackgroundWriter:
    """Writes, one at a time, on a thread of its own, so that a loop that
    must keep time (a run's step, the rig waiting for its next command) only
    hands over what to write. The latest wins: :meth:`submit` while a write
    runs replaces the one waiting, if any. A write that raises is reported
    once on stderr (naming ``what``) and does not stop the loop; the next
    write is tried as usual. :meth:`close` waits for the running write and
    then the waiting one (a run that fails keeps its latest checkpoint).

    Written by hand: ``concurrent.futures`` would queue every submission
    (a slow disk would fall further and further behind) where a checkpoint
    only needs the latest."""

    def __init__(self, what: str):
        self._what = what
        self._cv = threading.Condition()
        self._pending = None
        self._closed = False
        self._failed = ""
        self._thread = threading.Thread(target=self._loop, name=f"writer: {what}", daemon=True)
        self._thread.start()

    def submit(self, write) -> None:
        """Run ``write()`` when the writer is free (replacing a waiting one)."""
        with self._cv:
            if not self._closed:
                self._pending = write
                self._cv.notify()

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._closed:
                    self._cv.wait()
                if self._pending is None:  # closed, nothing waiting
                    return
                write, self._pending = self._pending, None
            try:
                write()
            except Exception as exc:  # noqa: BLE001 (reported; the loop goes on)
                if not self._failed:
                    self._failed = f"{type(exc).__name__}: {exc}"
                    print(f"warning: {self._what} failed ({self._failed}); the run goes on", file=sys.stderr)

    def close(self) -> str:
        """Wait for the running write, then the waiting one; later
        submissions are ignored. Returns the first failure ('' = none)."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join()
        return self._failed
