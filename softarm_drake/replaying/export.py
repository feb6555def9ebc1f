"""Each channel of a run log as a CSV file (``replay --csv``).

The message type of an event is recognised by its fingerprint (the first 8
bytes of every LCM message), so any channel of the package's types exports,
whatever its name. Columns come from the generated type's own description
(``__slots__``, ``__dimensions__``): a scalar field is one column, a fixed
array one column per element (``pressure_pa_0`` ...), and a message that
carries ``n`` samples (``status_t``, ``emulator_truth_t``) is one row per
sample, its scalar fields repeated. Every row starts with the log's receive
time. Other channels (the log header, foreign types) are listed, not
exported.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

from softarm_drake.rig import messages as m

TYPES = (m.valve_command_t, m.tip_measurement_t, m.status_t, m.emulator_truth_t)
BY_FINGERPRINT = {t._get_packed_fingerprint(): t for t in TYPES}


def _columns(kind) -> tuple[list[str], list[str]]:
    """(header, per-sample field names) of a type."""
    header, per_sample = ["log_utime"], []
    for name, dims in zip(kind.__slots__, kind.__dimensions__, strict=True):
        if dims is None:
            header.append(name)
        elif isinstance(dims[0], str):  # one entry per sample
            per_sample.append(name)
            header += [name] if len(dims) == 1 else [f"{name}_{j}" for j in range(dims[1])]
        else:
            header += [f"{name}_{j}" for j in range(dims[0])]
    return header, per_sample


def _rows(kind, msg, utime: int):
    scalars = [utime]
    for name, dims in zip(kind.__slots__, kind.__dimensions__, strict=True):
        if dims is None:
            scalars.append(getattr(msg, name))
        elif not isinstance(dims[0], str):
            scalars += list(getattr(msg, name))
    _, per_sample = _columns(kind)
    if not per_sample:
        return [scalars]
    rows = []
    for i in range(msg.n):
        row = list(scalars)
        for name in per_sample:
            v = getattr(msg, name)[i]
            row += list(v) if isinstance(v, (list, tuple)) else [v]
        rows.append(row)
    return rows


def export_csv(contents, out_dir: Path) -> dict:
    """Write ``<channel>.csv`` for every channel of ``contents`` (a
    :class:`~softarm_drake.rig.runlog.LogContents`) whose type is known;
    returns {channel: {"file", "rows"}} and the channels left out."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    writers, files, skipped = {}, {}, {}
    try:
        for event in contents.events:
            kind = BY_FINGERPRINT.get(event.data[:8])
            if kind is None:
                skipped[event.channel] = skipped.get(event.channel, 0) + 1
                continue
            msg = m.decode(kind, event.data)
            if msg is None:
                skipped[event.channel] = skipped.get(event.channel, 0) + 1
                continue
            if event.channel not in writers:
                name = re.sub(r"[^A-Za-z0-9_.-]", "_", event.channel) + ".csv"
                f = (out_dir / name).open("w", newline="")
                w = csv.writer(f)
                header, _ = _columns(kind)
                w.writerow(header)
                writers[event.channel] = (f, w)
                files[event.channel] = {"file": name, "type": kind.__name__, "rows": 0}
            _, w = writers[event.channel]
            rows = _rows(kind, msg, event.utime)
            w.writerows(rows)
            files[event.channel]["rows"] += len(rows)
    finally:
        for f, _ in writers.values():
            f.close()
    return {"channels": files, "not_exported": skipped}
