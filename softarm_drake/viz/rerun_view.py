"""A Rerun view of a run (``--rerun-view``; ``docs/rig.md``, "Rerun"): live
while a run goes on, saved as ``run.rrd``, and for a logged run afterwards.

One layout whatever feeds it (the live Diagram of ``simulate``, the rig
emulator, the camera node, or a finished run's signals,
:mod:`.run_signals`):

=============================  ===============================================
entity                         what
=============================  ===============================================
``world/arm``                  the arm's body (two capsules, the PBA, the tip ball), 10 Hz
``world/tip/measured``         the camera's tip (frame A)
``world/tip/true``             the true tip (simulation, emulator)
``world/target``               the controller's target
``world/obstacles/<k>``        a tracking scene's obstacles (static)
``world/path/planned``         the planned path (static)
``world/cameras/<name>``       each rendered camera: pose and pinhole (static);
                               its ``image`` and the ``detection`` drawn on it (camera node, emulator)
``plots/tip/measured|target|true``   x, y, z (m)
``plots/tip/error``            |measured - target| (m)
``plots/pressure/command|chamber|valve``  pea, b1..b4 (Pa)
``plots/controller/vented``    1 once the controller vented
``plots/body_clearance``       least body-obstacle distance (m)
``events``                     vents, faults, state changes, trial ends (text log)
=============================  ===============================================

**Timelines**: ``trial_time`` (each trial's own clock), ``run_time`` (the
trials end to end, as in the MCAP file) and ``trial`` (the trial's number).

**Live**: samples are sent in columns (``send_columns``) at most every
``flush_s`` (0.2 s) of wall time and with at most 5 % of it spent sending, so
a lockstep run pays little for its view (``benchmarks/bench_lab_tools.py``);
at the operator's pace (real time) that is a 5 Hz update.

**Served on localhost**: the recording's gRPC server binds 127.0.0.1; the
web viewer's page (the viewer's code, no data) comes from Rerun's own web
server, which has no bind option and listens on every interface. The
browser then connects to the data on 127.0.0.1, so only a browser on this
machine sees the run.
"""

from __future__ import annotations

import contextlib
import socket
import sys
import time
import uuid
from pathlib import Path

import numpy as np

from softarm_drake.arm.params import CHANNELS
from softarm_drake.viz import run_signals as rs

APPLICATION = "softarm_drake"
AXES = ("x", "y", "z")
FLUSH_S = 0.2
#: the largest share of the wall time a live view spends sending
BUDGET = 0.05
LEVELS = {rs.INFO: "INFO", rs.WARN: "WARN", rs.ERROR: "ERROR"}
#: series entity -> names of its scalars
SERIES = {
    "plots/tip/measured": AXES,
    "plots/tip/target": AXES,
    "plots/tip/true": AXES,
    "plots/tip/error": ("|measured - target|",),
    "plots/pressure/command": CHANNELS,
    "plots/pressure/chamber": CHANNELS,
    "plots/pressure/valve": CHANNELS,
    "plots/controller/vented": ("vented",),
    "plots/body_clearance": ("body clearance",),
}
#: a signal (a reader's key, a TrialSignals field) -> (its time series, its 3D points or None)
ENTITIES = {
    "measured": ("plots/tip/measured", "world/tip/measured"),
    "target": ("plots/tip/target", "world/target"),
    "true_tip": ("plots/tip/true", "world/tip/true"),
    "command": ("plots/pressure/command", None),
    "chamber": ("plots/pressure/chamber", None),
    "valve": ("plots/pressure/valve", None),
    "vented": ("plots/controller/vented", None),
    "body_clearance": ("plots/body_clearance", None),
}
POINTS = {
    "world/tip/measured": (0.9, 0.1, 0.1),
    "world/tip/true": (1.0, 0.85, 0.0),
    "world/target": (0.1, 0.7, 0.2),
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def require_rerun():
    """``rerun`` (the rerun-sdk package), or a clear InputError."""
    try:
        import rerun
    except ImportError as exc:  # pragma: no cover - a pinned dependency
        from softarm_drake.errors import InputError

        raise InputError(f"--rerun-view needs the rerun-sdk package ({exc})") from exc
    return rerun


def blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="arm (frame A)"),
                rrb.TextLogView(origin="events", name="events"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="plots/tip", name="tip vs target (m)"),
                rrb.TimeSeriesView(origin="plots/pressure", name="pressures (Pa)"),
                rrb.TimeSeriesView(origin="plots/controller", name="controller"),
            ),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline="run_time"),
        collapse_panels=False,
    )


class RerunSession:
    """One recording: saved to ``rrd_path`` as it goes, and (``serve``) served
    on localhost to Rerun's web viewer.

    Args:
        rrd_path: where the recording is written while the run goes on
            (:meth:`close` moves it into the run's outputs).
        serve: also host the recording (gRPC, 127.0.0.1) and the web viewer.
        grpc_port, web_port: ports (default: free ones).
        name: the recording's name (the command and scenario).
        layout: log the view's static layout (False: an empty conduit, :func:`serve_file`).
    """

    def __init__(
        self,
        rrd_path,
        *,
        serve: bool,
        grpc_port: int | None = None,
        web_port: int | None = None,
        name="",
        layout: bool = True,
    ):
        rr = require_rerun()
        self.rr = rr
        self.partial = Path(rrd_path)
        self.partial.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(APPLICATION, recording_id=str(uuid.uuid4()))
        sinks = [rr.FileSink(str(self.partial))]
        self.url = None
        self.viewer_url = None
        if serve:
            port = grpc_port or free_port()
            server = rr.GrpcServerSink("127.0.0.1", port)
            sinks.append(server)
            self.url = server.uri
        self.rec.set_sinks(*sinks, default_blueprint=blueprint())
        if serve:
            web = web_port or free_port()
            rr.serve_web_viewer(web_port=web, open_browser=False, connect_to=self.url)
            from urllib.parse import quote

            self.viewer_url = f"http://localhost:{web}/?url={quote(self.url, safe='')}"
            print(f"Rerun: the run is served to the web viewer at {self.viewer_url}", file=sys.stderr)
        self.counts: dict[str, int] = {}
        self.closed = False
        if not layout:  # a conduit for a saved recording (serve_file)
            return
        self.rec.send_recording_name(name or APPLICATION)
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for entity, names in SERIES.items():
            self.rec.log(entity, rr.SeriesLines(names=list(names)), static=True)
        for entity, color in POINTS.items():
            self.rec.log(entity, rr.Points3D(np.zeros((0, 3)), colors=[color], radii=[0.006]), static=True)

    # -- static content -------------------------------------------------------
    def scene(self, scene=None, planned=None, cameras=()) -> None:
        rr = self.rr
        if scene is not None:
            for k, part in enumerate(scene.parts()):
                self.rec.log(f"world/obstacles/{k}", _shape(rr, part), static=True)
        if planned is not None and len(planned):
            self.rec.log(
                "world/path/planned",
                rr.LineStrips3D([np.asarray(planned, float)], colors=[(0, 0, 0)], radii=[0.002]),
                static=True,
            )
        for c in cameras:
            self.rec.log(
                f"world/cameras/{c.name}",
                rr.Transform3D(translation=np.asarray(c.p_AC, float), mat3x3=np.asarray(c.R_AC, float)),
                static=True,
            )
            self.rec.log(
                f"world/cameras/{c.name}",
                rr.Pinhole(
                    image_from_camera=np.asarray(c.K, float),
                    resolution=[c.width, c.height],
                    image_plane_distance=0.1,
                ),
                static=True,
            )

    # -- samples --------------------------------------------------------------
    def _indexes(self, trial: int, start_s: float, t):
        t = np.asarray(t, float)
        return [
            self.rr.TimeColumn("trial_time", duration=t),
            self.rr.TimeColumn("run_time", duration=start_s + t),
            self.rr.TimeColumn("trial", sequence=np.full(len(t), int(trial))),
        ]

    def series(self, entity: str, trial: int, start_s: float, t, values) -> None:
        """Scalars (n, k) at trial times ``t`` (n,)."""
        if not len(t):
            return
        values = np.asarray(values, float).reshape(len(t), -1)
        self.rec.send_columns(
            entity, indexes=self._indexes(trial, start_s, t), columns=self.rr.Scalars.columns(scalars=values)
        )
        self.counts[entity] = self.counts.get(entity, 0) + len(t)

    def points(self, entity: str, trial: int, start_s: float, t, xyz) -> None:
        """One 3D point per time."""
        xyz = np.asarray(xyz, float).reshape(-1, 3)
        keep = np.all(np.isfinite(xyz), axis=1)
        if not keep.any():
            return
        t = np.asarray(t, float)[keep]
        self.rec.send_columns(
            entity,
            indexes=self._indexes(trial, start_s, t),
            columns=self.rr.Points3D.columns(positions=xyz[keep]),
        )
        self.counts[entity] = self.counts.get(entity, 0) + len(t)

    def arm(self, trial: int, start_s: float, t, configs, params) -> None:
        """The arm's body at each (t, configuration): PEA1 and PEA2 as capsules."""
        if not len(t):
            return
        q = np.asarray(configs, float).reshape(-1, 3)
        n = len(q)
        l, bx, by = q[:, 0], q[:, 1], q[:, 2]
        # PEA2's rotation takes +z to its direction: about (-by, bx, 0)/theta by theta (as pea2_rotation)
        theta = np.hypot(bx, by)
        safe = np.where(theta > 1e-12, theta, 1.0)
        s2 = np.sin(theta / 2)
        q2 = np.column_stack([-by / safe * s2, bx / safe * s2, np.zeros(n), np.cos(theta / 2)])
        quats = np.empty((2 * n, 4))
        quats[0::2] = [0.0, 0.0, 0.0, 1.0]
        quats[1::2] = q2
        trans = np.zeros((2 * n, 3))
        trans[1::2, 2] = l
        lengths = np.empty(2 * n)
        lengths[0::2] = l
        lengths[1::2] = np.maximum(l - params.tip_ball_radius_m, 0.0)
        rr = self.rr
        w = params.outer_width_m / 2
        self.rec.send_columns(
            "world/arm",
            indexes=self._indexes(trial, start_s, t),
            columns=rr.Capsules3D.columns(
                lengths=lengths,
                radii=[w] * (2 * n),
                translations=trans,
                quaternions=quats,
                colors=[(217, 217, 209)] * (2 * n),
            ).partition([2] * n),
        )
        self.counts["world/arm"] = self.counts.get("world/arm", 0) + n

    def _at(self, trial: int, start_s: float, t: float) -> None:
        """The recording's time cursor at trial time ``t`` (every timeline)."""
        self.rec.set_time("trial_time", duration=float(t))
        self.rec.set_time("run_time", duration=start_s + float(t))
        self.rec.set_time("trial", sequence=int(trial))

    def events(self, trial: int, start_s: float, events) -> None:
        for e in events:
            self._at(trial, start_s, e.t)
            self.rec.log("events", self.rr.TextLog(f"trial {trial}: {e.text}", level=LEVELS[e.level]))
            self.counts["events"] = self.counts.get("events", 0) + 1

    def image(self, name: str, trial: int, start_s: float, t: float, rgb, pixel=None) -> None:
        """A camera frame, and the detected ball (pixel (u, v), None: not found)."""
        rr = self.rr
        self._at(trial, start_s, t)
        base = f"world/cameras/{name}"
        self.rec.log(f"{base}/image", rr.Image(np.ascontiguousarray(rgb[..., :3])))
        pts = (
            np.zeros((0, 2)) if pixel is None or not np.all(np.isfinite(pixel)) else np.reshape(pixel, (1, 2))
        )
        self.rec.log(f"{base}/image/detection", rr.Points2D(pts, radii=[6.0], colors=[(255, 0, 255)]))
        self.counts[f"{base}/image"] = self.counts.get(f"{base}/image", 0) + 1

    # -- a finished run -------------------------------------------------------
    def run_signals(self, signals: rs.RunSignals, params) -> None:
        """Every trial of a finished run (:mod:`.run_signals`)."""
        for tr in signals.trials:
            log_trial(self, tr, params)

    def close(self, dest) -> dict:
        """Flush (a connected viewer keeps everything sent), finish the file,
        stop serving, and move the file to ``dest``; returns its summary entry."""
        dest = Path(dest)
        if not self.closed:
            self.rec.flush()
            self.rec.disconnect()
            self.partial.replace(dest)
            self.closed = True
        return {
            "file": dest.name,
            "served": self.viewer_url,
            "samples": dict(sorted(self.counts.items())),
        }

    def discard(self) -> None:
        with contextlib.suppress(Exception):
            self.rec.disconnect()
        with contextlib.suppress(FileNotFoundError):
            self.partial.unlink()
        self.closed = True


def _shape(rr, part):
    from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Sphere

    s, X = part.shape, part.X_AG
    p = X.translation()
    q = X.rotation().ToQuaternion()
    quat = [q.x(), q.y(), q.z(), q.w()]
    color = [(161, 82, 46)]
    if isinstance(s, Box):
        return rr.Boxes3D(
            half_sizes=[[s.width() / 2, s.depth() / 2, s.height() / 2]],
            centers=[p],
            quaternions=[quat],
            colors=color,
            fill_mode="solid",
        )
    if isinstance(s, Sphere):
        return rr.Ellipsoids3D(half_sizes=[[s.radius()] * 3], centers=[p], colors=color, fill_mode="solid")
    if isinstance(s, Ellipsoid):
        return rr.Ellipsoids3D(
            half_sizes=[[s.a(), s.b(), s.c()]],
            centers=[p],
            quaternions=[quat],
            colors=color,
            fill_mode="solid",
        )
    if isinstance(s, Cylinder):
        return rr.Cylinders3D(
            lengths=[s.length()],
            radii=[s.radius()],
            centers=[p],
            quaternions=[quat],
            colors=color,
            fill_mode="solid",
        )
    if isinstance(s, Capsule):  # Rerun's capsule starts at its origin along +z
        start = X.multiply([0.0, 0.0, -s.length() / 2])
        return rr.Capsules3D(
            lengths=[s.length()], radii=[s.radius()], translations=[start], quaternions=[quat], colors=color
        )
    from softarm_drake.planning.obstacles import hull_triangles

    v, tris = hull_triangles(part)
    return rr.Mesh3D(vertex_positions=v, triangle_indices=tris, vertex_colors=color * len(v))


def send(session: RerunSession, key: str, trial: int, start_s: float, t, values) -> None:
    """One signal of :data:`ENTITIES` (``key``) into its entities: the
    finite rows as a time series, each finite point in 3D."""
    series, points = ENTITIES[key]
    t = np.asarray(t, float)
    if not len(t):
        return
    v = np.asarray(values, float).reshape(len(t), -1)
    good = np.all(np.isfinite(v), axis=1)
    session.series(series, trial, start_s, t[good], v[good])
    if points:
        session.points(points, trial, start_s, t, v)


def log_trial(session: RerunSession, tr: rs.TrialSignals, params) -> None:
    """One finished trial's signals into ``session``."""
    k, s0 = tr.trial, tr.start_s
    for key in ENTITIES:
        series = getattr(tr, key, None)  # ``vented`` is only in a live Diagram's logs
        if series is not None:
            send(session, key, k, s0, series.t, series.values)
    err = _error(tr.measured, tr.target)
    session.series("plots/tip/error", k, s0, err.t, err.values)
    q = rs.body_configuration(tr, tr.measured)  # no truth: posed from the measured tip
    idx = rs.decimate(q.t)
    session.arm(k, s0, q.t[idx], q.values[idx], params)
    session.events(k, s0, tr.events)


def _error(tip: rs.Series, target: rs.Series) -> rs.Series:
    """|tip - target| at the tip's times (the target held from its last sample)."""
    if not len(tip.t) or not len(target.t):
        return rs.Series.empty(1)
    j = np.clip(np.searchsorted(target.t, tip.t, side="right") - 1, 0, len(target.t) - 1)
    e = np.linalg.norm(tip.values - target.values[j], axis=1)
    return rs.Series.of(tip.t, e, 1).finite()


class LiveView:
    """Streams a run to a :class:`RerunSession` while it goes on, from the
    Diagram's own logs: every ``update(root)`` (from :meth:`tick`, the
    Diagram's observer, every 0.1 s of simulated time; the emulator calls
    it itself) takes the samples logged since the last one and sends them
    at most every ``flush_s`` of wall time, so the view adds no work to the
    Diagram's steps and shows exactly what the run logs (``trajectory.csv``'s
    values).

    ``reader(root) -> dict`` returns the trial's logs so far: ``t`` (n,),
    and any of ``measured`` (n, 3; NaN: no valid frame), ``target``,
    ``true_tip``, ``command`` (n, 5), ``chamber``, ``valve``,
    ``configuration`` (n, 3), ``vented`` (n,), ``body_clearance`` (n,).
    """

    #: the observer's period (simulated s): how often :meth:`tick` looks for new samples
    TICK_S = 0.1

    def __init__(self, session: RerunSession, reader, params, *, flush_s: float = FLUSH_S):
        self.session, self.reader, self.params, self.flush_s = session, reader, params, flush_s
        self.root = None
        self.trial, self.start_s, self.sent, self.last_arm_t = 0, 0.0, 0, -np.inf
        self.last_flush = -np.inf
        self.cost = 0.0  # the last send's wall time
        self.vented = False

    def begin_trial(self, trial: int, start_s: float, root=None) -> None:
        """A trial starts (``root``: the Simulator's root Context, for :meth:`tick`)."""
        self.trial, self.start_s, self.sent, self.last_arm_t = trial, start_s, 0, -np.inf
        self.vented = False
        self.root = root

    @property
    def observer(self):
        """``build_diagram(observer=...)``: :meth:`tick` every :attr:`TICK_S`."""
        return (self.TICK_S, self.tick)

    def tick(self) -> None:
        """From the Diagram's observer (a periodic publish event): :meth:`update`."""
        if self.root is not None and self.reader is not None:
            self.update(self.root)

    def update(self, root) -> None:
        """Send what was logged since the last send, once ``flush_s`` has
        passed and at most :data:`BUDGET` of the wall time goes into sending
        (a send costs about the same whatever it holds, so a fast lockstep
        run sends less often, a real-time one every ``flush_s``)."""
        now = time.perf_counter()
        if now - self.last_flush < max(self.flush_s, self.cost / BUDGET):
            return
        self.last_flush = now
        self.push(self.reader(root))
        self.cost = time.perf_counter() - now

    def push(self, logs: dict) -> None:
        """Send the rows of ``logs`` (a reader's dict) not sent yet."""
        t = np.asarray(logs["t"], float)
        new = slice(self.sent, len(t))
        if new.start >= len(t):
            return
        tn = t[new]
        s = self.session
        for key in ENTITIES:
            v = np.asarray(logs.get(key, ()), float)
            if len(v) >= len(t):
                send(s, key, self.trial, self.start_s, tn, v.reshape(len(v), -1)[new])
        if "measured" in logs and "target" in logs:
            m = np.asarray(logs["measured"], float)[new]
            g = np.asarray(logs["target"], float)[new]
            e = np.linalg.norm(m - g, axis=1)
            good = np.isfinite(e)
            s.series("plots/tip/error", self.trial, self.start_s, tn[good], e[good])
        if "vented" in logs:
            v = np.asarray(logs["vented"], float).reshape(-1)[new]
            if not self.vented and np.any(v > 0.5):
                self.vented = True
                i = int(np.argmax(v > 0.5))
                s.events(self.trial, self.start_s, [rs.Event(float(tn[i]), rs.ERROR, "controller vented")])
        q = logs.get("configuration")
        if q is None and "measured" in logs:
            qs = rs.posed_from_tip(rs.Series.of(tn, np.asarray(logs["measured"], float)[new], 3))
        elif q is not None:
            qs = rs.Series.of(tn, np.asarray(q, float).reshape(-1, 3)[new], 3).finite()
        else:
            qs = rs.Series.empty(3)
        idx = rs.decimate(qs.t, after=self.last_arm_t)
        if len(idx):
            s.arm(self.trial, self.start_s, qs.t[idx], qs.values[idx], self.params)
            self.last_arm_t = float(qs.t[idx[-1]]) + 1.0 / rs.ARM_RATE_HZ
        self.sent = len(t)

    def finish_trial(self, root) -> None:
        """Send the trial's last rows (called once it has ended)."""
        self.push(self.reader(root))

    def end_trial(self, result) -> None:
        """The trial's outcome (its ``TrialResult``) as events."""
        self.session.events(self.trial, self.start_s, rs.from_run_trial(result, self.start_s).events)


def diagram_reader(ad):
    """A :class:`LiveView` reader of the arm Diagram's logs (``ad``: an
    :class:`~softarm_drake.simulation.diagram.ArmDiagram`), with the
    simulated station's ground truth where the station has it."""
    from softarm_drake.simulation.trials import read_log

    truth = getattr(ad.station, "ground_truth", None)

    def read(root) -> dict:
        t, measured = read_log(ad.loggers["measured_tip_log"], root)
        out = {"t": t, "measured": measured}
        out["target"] = read_log(ad.loggers["target_log"], root)[1]
        out["command"] = read_log(ad.loggers["command_log"], root)[1]
        out["vented"] = read_log(ad.loggers["status_log"], root)[1][:, :1]
        if truth is not None:
            g = truth(root)
            out["true_tip"] = g["true_tip"]
            out["configuration"] = g["configuration"]
            out["chamber"] = g["chamber_pressure"]
            out["valve"] = g["valve_pressure"]
            if np.any(np.isfinite(g["body_clearance"])):
                out["body_clearance"] = g["body_clearance"]
        n = min(len(v) for v in out.values())
        return {k: v[:n] for k, v in out.items()}

    return read


def serve_file(rrd, *, grpc_port=None, web_port=None) -> RerunSession:
    """Serve a saved recording (``.rrd``) to the web viewer on localhost."""
    import tempfile

    work = Path(tempfile.mkdtemp(prefix="softarm-rerun-")) / "served.rrd"
    session = RerunSession(work, serve=True, grpc_port=grpc_port, web_port=web_port, layout=False)
    session.rec.log_file_from_path(str(rrd))
    session.rec.flush()
    return session


class RerunFrames:
    """A tracker frame sink (``new_trial``, ``write(images, record)``) that
    logs each camera's frame and the ball it found to a :class:`LiveView`'s
    session, on the view's current trial."""

    def __init__(self, view: LiveView, names):
        self.view, self.names = view, list(names)

    def new_trial(self) -> None:  # the view knows the trial
        pass

    def write(self, images, record=None) -> None:
        t = record.t if record is not None else np.nan
        views = {v.get("camera"): v for v in (record.views if record is not None else [])}
        for name, img in zip(self.names, images, strict=True):
            pixel = views.get(name, {}).get("pixel")
            self.view.session.image(name, self.view.trial, self.view.start_s, t, img, pixel)


def read_rrd(path) -> dict:
    """A saved recording read back with Rerun's own reader
    (``rerun.chunk.RrdReader``): {entity: {column: array}} of its temporal
    rows in file order (time columns as int64: ns for durations, the number
    for sequences; a component column holds each row's batch), and
    ``{entity: {"static": {component: batch}}}`` for what was logged static."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    out: dict[str, dict] = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        entity = out.setdefault(chunk.entity_path, {})
        static = chunk.is_static
        for name, col in zip(batch.schema.names, batch.columns, strict=True):
            if name.startswith("rerun.controls"):
                continue
            if pa.types.is_duration(col.type) or pa.types.is_timestamp(col.type):
                values = list(col.cast(pa.int64()).to_numpy(zero_copy_only=False))
            else:
                values = col.to_pylist()
            if static:
                entity.setdefault("static", {})[name] = values[-1]
            else:
                entity.setdefault(name, []).extend(values)
    return {
        e: {k: (v if k == "static" else np.asarray(v) if ":" not in k else v) for k, v in cols.items()}
        for e, cols in out.items()
    }


class NodeFrames:
    """A camera node's ``frame_sink``: each frame set's images, the ball
    found in each, and the triangulated tip, into a :class:`RerunSession`
    (the node's trial clock; ``run_time`` restarts with each trial there)."""

    def __init__(self, session: RerunSession, names):
        self.session, self.names = session, list(names)

    def __call__(self, trial: int, t: float, images, fix) -> None:
        views = {v.get("camera"): v for v in fix.views}
        for name, img in zip(self.names, images, strict=True):
            self.session.image(name, trial, 0.0, t, img, views.get(name, {}).get("pixel"))
        tip = np.asarray(fix.tip_m, float).reshape(1, 3) if fix.valid else np.full((1, 3), np.nan)
        self.session.points("world/tip/measured", trial, 0.0, [t], tip)
        if fix.valid:
            self.session.series("plots/tip/measured", trial, 0.0, [t], tip)
        else:
            self.session.events(trial, 0.0, [rs.Event(t, rs.WARN, f"frame lost: {fix.cause}")])


def emulator_reader(emulator):
    """A :class:`LiveView` reader of the rig emulator's Diagram: its
    station's ground truth, the commands it applies and the camera's tip."""
    from softarm_drake.simulation.trials import read_log

    diagram = emulator.diagram

    def read(root) -> dict:
        g = emulator.station.ground_truth(root)
        out = {
            "t": g.t,
            "true_tip": g["true_tip"],
            "configuration": g["configuration"],
            "chamber": g["chamber_pressure"],
            "valve": g["valve_pressure"],
            "command": read_log(diagram.GetSubsystemByName("command_log"), root)[1],
            "measured": read_log(diagram.GetSubsystemByName("measured_tip_log"), root)[1],
        }
        if np.any(np.isfinite(g["body_clearance"])):
            out["body_clearance"] = g["body_clearance"]
        n = min(len(v) for v in out.values())
        return {k: v[:n] for k, v in out.items()}

    return read
