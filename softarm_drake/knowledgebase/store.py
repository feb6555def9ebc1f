"""The experiential knowledge database file (``docs/knowledge.md``).

One file, memory-mapped::

    0       8 bytes   magic b"SOFTKDB1"
    8       uint32    length of the JSON header
    12      JSON      header (sorted keys, no timestamps), padded to 64 KiB
    65536   uint8     flag per grid point: 1 reachable (has data), 0 not
    aligned uint16    data[point, step, channel] in Pa (0 where not reachable)
    aligned uint16    measured[entry, step, channel] in Pa: entries learnt on an arm
                      (``knowledge add``), each described in the header's ``measured``

The header holds the grid (index origin, shape, spacing), channels, steps,
units, the build settings, the hash of the plant and controller parameters,
and the SHA-256 of flags + data; :class:`KnowledgeStore` refuses a file whose
checksum or layout does not match, and warns when its parameter hash differs
from the caller's. A lookup rounds the query to the grid: O(1).

**Measured entries** (``docs/knowledge.md``, "Learning from the arm"): a
completed run's learnt outputs at its target, with where they came from
(the run, its station, its trial). At lookup (:meth:`KnowledgeStore.outputs_for`)
a measured entry within :data:`SAME_TARGET_M` of the query is used as it is;
farther ones correct the model-built outputs by what they learnt (their
difference from the model at their own targets), weighted by
``exp(-(d / spacing)^2)`` and ignored beyond :data:`MEASURED_REACH` grid
spacings; without one the model-built entry is used.
"""

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.io.outputs import atomic_file

MAGIC = b"SOFTKDB1"
FORMAT_VERSION = 1
HEADER_BLOCK = 65536
ALIGN = 64

#: a measured entry this close to a query is used as it is (m)
SAME_TARGET_M = 1e-3
#: measured entries farther than this many grid spacings do not correct a lookup
MEASURED_REACH = 3.0

#: the paper's database [XU22 §3.2]: 67,200 points x 50 steps x 5 channels x 2 B
PAPER = {"points": 67200, "steps": 50, "channels": 5, "bytes": 67200 * 50 * 5 * 2}
PAPER["MiB"] = PAPER["bytes"] / 2**20


def data_offset(n_points: int) -> int:
    return HEADER_BLOCK + ((n_points + ALIGN - 1) // ALIGN) * ALIGN


def measured_offset(n_points: int, data_shape) -> int:
    end = data_offset(n_points) + math.prod(data_shape) * 2
    return ((end + ALIGN - 1) // ALIGN) * ALIGN


def write_store(path: Path, header: dict, flags: np.ndarray, data: np.ndarray, measured=None) -> None:
    """Write the file atomically (temporary file, then rename). ``measured``:
    (m, steps, channels) outputs of the measured entries the header's
    ``measured`` list describes (None: none)."""
    flags = np.ascontiguousarray(flags, dtype=np.uint8)
    data = np.ascontiguousarray(data, dtype=np.uint16)
    n = len(flags)
    entries = list(header.get("measured", []))
    if measured is None:
        measured = np.zeros((0, *data.shape[1:]), dtype=np.uint16)
    measured = np.ascontiguousarray(measured, dtype=np.uint16)
    if len(measured) != len(entries) or measured.shape[1:] != data.shape[1:]:
        raise ValueError("measured entries and their outputs do not match")
    digest = hashlib.sha256()
    digest.update(flags.tobytes())
    digest.update(data.tobytes())
    if len(measured):
        digest.update(measured.tobytes())
    header = dict(
        header,
        format_version=FORMAT_VERSION,
        data_sha256=digest.hexdigest(),
        flags_offset=HEADER_BLOCK,
        data_offset=data_offset(n),
        data_shape=list(data.shape),
        dtype="uint16",
        units="Pa",
        measured=entries,
        measured_offset=measured_offset(n, data.shape),
    )
    blob = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    if len(blob) + 12 > HEADER_BLOCK:
        raise ValueError("knowledge header too large")
    with atomic_file(path) as f:
        f.write(MAGIC)
        f.write(np.uint32(len(blob)).tobytes())
        f.write(blob)
        f.write(b" " * (HEADER_BLOCK - 12 - len(blob)))
        f.write(flags.tobytes())
        f.write(b"\0" * (data_offset(n) - HEADER_BLOCK - n))
        f.write(data.tobytes())
        if len(measured):
            f.write(b"\0" * (measured_offset(n, data.shape) - data_offset(n) - data.nbytes))
            f.write(measured.tobytes())


class KnowledgeStore:
    """A read-only, memory-mapped knowledge database."""

    def __init__(self, path, *, verify: bool = True):
        path = Path(path)
        if not path.is_file():
            raise InputError(
                f"knowledge database not found: {path} "
                f"(build it with: python -m softarm_drake.knowledge build --out {path})"
            )
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(12)
            if len(head) < 12 or head[:8] != MAGIC:
                raise InputError(f"{path}: not a softarm knowledge database (bad magic bytes)")
            n = int(np.frombuffer(head[8:12], dtype=np.uint32)[0])
            if n + 12 > HEADER_BLOCK or n > size:
                raise InputError(f"{path}: corrupt header length")
            try:
                self.header = json.loads(f.read(n))
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise InputError(f"{path}: corrupt header: {exc}") from exc
        h = self.header
        if h.get("format_version") != FORMAT_VERSION:
            raise InputError(
                f"{path}: format version {h.get('format_version')} (this software reads {FORMAT_VERSION})"
            )
        try:
            self.shape = tuple(int(v) for v in h["grid"]["shape"])
            self.lo = np.array(h["grid"]["origin_index"], dtype=np.int64)
            self.spacing = float(h["grid"]["spacing_m"])
            self._lo = tuple(int(v) for v in self.lo)
            data_shape = tuple(h["data_shape"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{path}: header misses {exc}") from exc
        n_points = math.prod(self.shape)
        entries = h.get("measured", [])
        expected = h["data_offset"] + math.prod(data_shape) * 2
        if entries:
            expected = h["measured_offset"] + len(entries) * math.prod(data_shape[1:]) * 2
        if data_shape[0] != n_points or size != expected:
            raise InputError(f"{path}: truncated or corrupt (size {size} B, expected {expected} B)")
        self.path = path
        self.flags = np.memmap(path, dtype=np.uint8, mode="r", offset=h["flags_offset"], shape=(n_points,))
        self.data = np.memmap(path, dtype=np.uint16, mode="r", offset=h["data_offset"], shape=data_shape)
        self._flag_view = self.flags.view(np.ndarray)  # plain-array indexing is 5x faster than memmap's
        self.measured_entries = list(entries)
        self.measured = np.zeros((0, *data_shape[1:]), dtype=np.uint16)
        if entries:
            self.measured = np.asarray(
                np.memmap(
                    path,
                    dtype=np.uint16,
                    mode="r",
                    offset=h["measured_offset"],
                    shape=(len(entries), *data_shape[1:]),
                )
            )
        self.measured_targets = np.array([e["target_m"] for e in entries], dtype=float).reshape(-1, 3)
        if verify:
            digest = hashlib.sha256()
            digest.update(np.asarray(self.flags).tobytes())
            digest.update(np.asarray(self.data).tobytes())
            if entries:
                digest.update(self.measured.tobytes())
            if digest.hexdigest() != h["data_sha256"]:
                raise InputError(f"{path}: checksum mismatch: the data are corrupt")

    # --- lookup ---------------------------------------------------------------
    def point_of(self, index3) -> np.ndarray:
        return np.round((np.asarray(index3) + self.lo) * self.spacing, 12)

    def nearest(self, query) -> tuple[np.ndarray, int, bool]:
        """Nearest grid point (O(1): rounding, no search): (point m, flat index, reachable)."""
        try:
            qx, qy, qz = (float(v) for v in query)
        except (TypeError, ValueError):
            raise InputError(f"query must be 3 finite numbers (m), got {query!r}") from None
        q = (qx, qy, qz)
        if not all(math.isfinite(v) for v in q):
            raise InputError(f"query must be 3 finite numbers (m), got {query!r}")
        s, half = self.spacing, self.spacing / 2 + 1e-12
        idx = []
        for v, lo, n in zip(q, self._lo, self.shape, strict=True):
            i = round(v / s) - lo
            if not (-half <= v - lo * s and v - (lo + n - 1) * s <= half):
                lo_m, hi_m = self.point_of(np.zeros(3)), self.point_of(np.array(self.shape) - 1)
                raise InputError(
                    f"query {list(q)} m is outside the database grid "
                    f"[{lo_m.round(4).tolist()} .. {hi_m.round(4).tolist()}] m"
                )
            idx.append(min(max(i, 0), n - 1))
        flat = (idx[0] * self.shape[1] + idx[1]) * self.shape[2] + idx[2]
        point = np.array([round((i + lo) * s, 12) for i, lo in zip(idx, self._lo, strict=True)])
        return point, flat, bool(self._flag_view[flat])

    def nearest_reachable(self, query) -> tuple[np.ndarray, int]:
        """The nearest grid point that has data: the nearest point if it does,
        else the closest one with data in its 5x5x5 neighbourhood (O(1))."""
        point, flat, ok = self.nearest(query)
        if ok:
            return point, flat
        idx = np.array(np.unravel_index(flat, self.shape))
        q = np.asarray(query, dtype=float)
        best = None
        for d in np.array(np.meshgrid(*[range(-2, 3)] * 3, indexing="ij")).reshape(3, -1).T:
            j = idx + d
            if np.any(j < 0) or np.any(j >= self.shape):
                continue
            f = int(np.ravel_multi_index(tuple(j), self.shape))
            if self.flags[f]:
                dist = np.linalg.norm(self.point_of(j) - q)
                if best is None or dist < best[0]:
                    best = (dist, f, j)
        if best is None:
            raise InputError(f"no reachable knowledge point near {q.tolist()} m")
        return self.point_of(best[2]), best[1]

    def outputs(self, flat: int) -> np.ndarray:
        """(steps, channels) stored controller outputs of a point, Pa (float)."""
        return np.asarray(self.data[flat], dtype=float)

    def outputs_for(self, target) -> tuple[np.ndarray, np.ndarray, dict]:
        """(steps, channels) outputs to seed a run at ``target``, the
        knowledge point they stand for, and where they came from:
        ``{"source": "measured" | "model + measured" | "model", "entries": [...]}``
        (the module docstring's rule)."""
        point, flat = self.nearest_reachable(target)
        model = self.outputs(flat)
        q = np.asarray(target, dtype=float)
        if not len(self.measured_targets):
            return model, point, {"source": "model", "entries": []}
        d = np.linalg.norm(self.measured_targets - q, axis=1)
        i = int(np.argmin(d))
        if d[i] <= SAME_TARGET_M:
            return (
                self.measured[i].astype(float),
                self.measured_targets[i],
                {
                    "source": "measured",
                    "entries": [
                        {"index": i, "distance_m": float(d[i]), "weight": 1.0, **self.measured_entries[i]}
                    ],
                },
            )
        near = np.flatnonzero(d <= MEASURED_REACH * self.spacing)
        if not len(near):
            return model, point, {"source": "model", "entries": []}
        w = np.exp(-((d[near] / self.spacing) ** 2))
        deltas = []
        for j in near:
            _, f = self.nearest_reachable(self.measured_targets[j])
            deltas.append(self.measured[j].astype(float) - self.outputs(f))
        correction = np.tensordot(w, np.array(deltas), axes=1) / max(1.0, float(w.sum()))
        used = [
            {"index": int(j), "distance_m": float(d[j]), "weight": float(wj), **self.measured_entries[j]}
            for j, wj in zip(near, w, strict=True)
        ]
        return np.clip(model + correction, 0.0, None), point, {"source": "model + measured", "entries": used}

    def info(self) -> dict:
        h = self.header
        size = self.path.stat().st_size
        data_bytes = math.prod(h["data_shape"]) * 2
        return {
            "file": str(self.path),
            "grid_shape": list(self.shape),
            "spacing_m": self.spacing,
            "grid_min_m": self.point_of(np.zeros(3)).round(6).tolist(),
            "grid_max_m": self.point_of(np.array(self.shape) - 1).round(6).tolist(),
            "points_total": int(len(self.flags)),
            "points_reachable": int(np.count_nonzero(self.flags)),
            "steps": h["data_shape"][1],
            "channels": h["channels"],
            "file_bytes": size,
            "file_MiB": size / 2**20,
            "data_bytes": data_bytes,
            "data_MiB": data_bytes / 2**20,
            "params_hash": h["params_hash"],
            "build": h["build"],
            "measured_entries": self.measured_entries,
            "paper": PAPER,
        }
