"""A run as a ROS 2 bag: an MCAP file in the ``ros2`` profile with CDR
messages of standard types (``replay LOG --mcap FILE``, ``simulate --mcap
FILE``; ``docs/rig.md``, "ROS 2 bags"). Written with ``mcap`` and
``mcap-ros2-support``; no ROS installation is needed, and ``ros2 bag play``,
``ros2 bag info`` and Foxglove open the file.

What goes where (:data:`TOPICS`): the run's signals
(:mod:`softarm_drake.viz.run_signals`, so the bag and the Rerun view agree)
on typed topics, and every message of the run's LCM log, one for one, on a
mirror topic per rig channel (``diagnostic_msgs/DiagnosticArray``, each of
the message's scalar fields a key/value, exactly as ``replay --csv`` writes
them), so nothing the rig said is lost to a type that has no field for it.

Time base: a message's ``header.stamp`` and its MCAP log time are on the
run clock (:mod:`~softarm_drake.viz.run_signals`); for a message of the LCM log its MCAP
publish time is when the log received it (the wall clock).
"""

from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path

import numpy as np

from softarm_drake.arm.params import CHANNELS
from softarm_drake.io import ros2_msgs
from softarm_drake.rig import messages as m
from softarm_drake.viz import run_signals as rs

CONFIGURATION = ("pea_length", "bend_x", "bend_y")
FRAME = "A"

#: topic -> (ROS 2 type, what it carries)
TOPICS = {
    "/softarm/log_header": ("std_msgs/String", "the run log's header (JSON), once at the start"),
    "/softarm/scenario": ("std_msgs/String", "the scenario as run (YAML), once at the start"),
    "/tf_static": ("tf2_msgs/TFMessage", "frame A to each rendered camera's optical frame"),
    "/softarm/target": ("geometry_msgs/PointStamped", "the controller's target, on the log grid"),
    "/softarm/tip/measured": (
        "geometry_msgs/PointStamped",
        "each camera frame the controller was shown, at its capture time (NaN: a lost frame)",
    ),
    "/softarm/tip/true": ("geometry_msgs/PointStamped", "the true tip (simulation or emulator only)"),
    "/softarm/pressure/command": (
        "sensor_msgs/JointState",
        "the set-points (effort, Pa; one joint per channel), from when they take effect; VENT as 0 Pa",
    ),
    "/softarm/pressure/chamber": ("sensor_msgs/JointState", "chamber pressure readings (effort, Pa)"),
    "/softarm/pressure/valve": ("sensor_msgs/JointState", "the valves' read-back (effort, Pa)"),
    "/softarm/configuration": (
        "sensor_msgs/JointState",
        "the arm's configuration (position: PEA length m, bend x and y rad; simulation or emulator only)",
    ),
    "/softarm/body_clearance": (
        "std_msgs/Float64",
        "least body-obstacle distance (m; negative: contact), where a scene is held",
    ),
    "/softarm/arm": ("visualization_msgs/MarkerArray", "the arm's body, at 10 Hz"),
    "/softarm/obstacles": ("visualization_msgs/MarkerArray", "the tracking scene's obstacles, once"),
    "/softarm/planned_path": ("visualization_msgs/MarkerArray", "the planned path (line strip), once"),
    "/rosout": ("rcl_interfaces/Log", "vents, faults, state changes and each trial's end"),
    "/softarm/camera/<name>/image": ("sensor_msgs/Image", "rendered frames (rgb8), with --mcap-images"),
    "/softarm/rig/valve_command": ("diagnostic_msgs/DiagnosticArray", "every valve_command_t, its fields"),
    "/softarm/rig/tip_measurement": ("diagnostic_msgs/DiagnosticArray", "every tip_measurement_t"),
    "/softarm/rig/status": ("diagnostic_msgs/DiagnosticArray", "every rig status_t (level: its state)"),
    "/softarm/controller/status": ("diagnostic_msgs/DiagnosticArray", "every controller status_t"),
    "/softarm/rig/emulator_truth": ("diagnostic_msgs/DiagnosticArray", "every emulator_truth_t"),
    "/softarm/rig/bench_scene": ("std_msgs/String", "every scene_t the rig declared (its YAML)"),
}
#: rig channel role -> mirror topic
MIRROR = {
    "command": "/softarm/rig/valve_command",
    "tip": "/softarm/rig/tip_measurement",
    "status": "/softarm/rig/status",
    "controller": "/softarm/controller/status",
    "truth": "/softarm/rig/emulator_truth",
}
LOG_LEVELS = {rs.INFO: 20, rs.WARN: 30, rs.ERROR: 40}
DIAGNOSTIC_LEVELS = {m.STATE_OK: 0, m.STATE_VENTED: 1, m.STATE_FAULT: 2}


def scalar_fields(msg) -> list[tuple[str, str]]:
    """(name, text) of a generated LCM message's scalar fields, in order
    (floats as ``repr``, which reads back exactly)."""
    out = []
    for name, dims in zip(msg.__slots__, msg.__dimensions__, strict=True):
        if dims is None:
            v = getattr(msg, name)
            out.append((name, repr(float(v)) if isinstance(v, float) else str(v)))
    return out


class _Writer:
    def __init__(self, f):
        from mcap_ros2.writer import Writer

        self.w = Writer(f)
        self.schemas: dict[str, object] = {}
        self.counts: dict[str, dict] = {}

    def write(self, topic: str, kind: str, msg: dict, log_ns: int, publish_ns: int | None = None) -> None:
        if kind not in self.schemas:
            name, text = ros2_msgs.schema(kind)
            self.schemas[kind] = self.w.register_msgdef(name, text)
        entry = self.counts.setdefault(topic, {"type": kind.replace("/", "/msg/"), "messages": 0})
        entry["messages"] += 1
        self.w.write_message(
            topic,
            self.schemas[kind],
            msg,
            log_time=int(log_ns),
            publish_time=int(publish_ns if publish_ns is not None else log_ns),
            sequence=entry["messages"] - 1,
        )


def _point(ns: int, p) -> dict:
    x, y, z = (float(v) for v in p)
    return {"header": ros2_msgs.header(ns, FRAME), "point": {"x": x, "y": y, "z": z}}


def _joints(ns: int, names, *, position=(), effort=()) -> dict:
    return {
        "header": ros2_msgs.header(ns, FRAME),
        "name": list(names),
        "position": [float(v) for v in position],
        "velocity": [],
        "effort": [float(v) for v in effort],
    }


def _quaternion(R) -> dict:
    from pydrake.math import RotationMatrix

    q = RotationMatrix(np.asarray(R, float)).ToQuaternion()
    return {"x": q.x(), "y": q.y(), "z": q.z(), "w": q.w()}


def _marker(
    ns: int, space: str, k: int, kind: int, *, pose=None, scale=(1, 1, 1), color=(1, 1, 1, 1), points=()
):
    p, R = pose if pose is not None else (np.zeros(3), np.eye(3))
    return {
        "header": ros2_msgs.header(ns, FRAME),
        "ns": space,
        "id": k,
        "type": kind,
        "action": 0,
        "pose": {"position": dict(zip("xyz", map(float, p), strict=True)), "orientation": _quaternion(R)},
        "scale": dict(zip("xyz", map(float, scale), strict=True)),
        "color": dict(zip("rgba", map(float, color), strict=True)),
        "lifetime": {"sec": 0, "nanosec": 0},
        "frame_locked": False,
        "points": [dict(zip("xyz", map(float, q), strict=True)) for q in points],
        "colors": [],
        "texture_resource": "",
        "texture": {"header": ros2_msgs.header(0), "format": "", "data": b""},
        "uv_coordinates": [],
        "text": "",
        "mesh_resource": "",
        "mesh_file": {"filename": "", "data": b""},
        "mesh_use_embedded_materials": False,
    }


CUBE, SPHERE, CYLINDER, LINE_STRIP, TRIANGLE_LIST = 1, 2, 3, 4, 11


def arm_markers(ns: int, config, params) -> list[dict]:
    """The arm's body as markers: PEA1 and PEA2 cylinders, the PBA and the tip ball."""
    from softarm_drake.arm import kinematics
    from softarm_drake.arm.geometry import pea2_rotation

    l, bx, by = (float(v) for v in config)
    w = params.outer_width_m
    d = kinematics.pea2_direction(np.array([bx, by]))
    pba = np.array([0.0, 0.0, l])
    R2 = pea2_rotation([bx, by]).matrix()
    grey, blue, yellow = (0.85, 0.85, 0.82, 1.0), (0.2, 0.45, 0.85, 1.0), (1.0, 0.85, 0.0, 1.0)
    r = params.tip_ball_radius_m
    return [
        _marker(ns, "arm", 0, CYLINDER, pose=([0, 0, l / 2], np.eye(3)), scale=(w, w, l), color=grey),
        _marker(ns, "arm", 1, CYLINDER, pose=(pba + d * (l - r) / 2, R2), scale=(w, w, l - r), color=grey),
        _marker(ns, "arm", 2, SPHERE, pose=(pba, np.eye(3)), scale=[2 * params.pba_radius_m] * 3, color=blue),
        _marker(ns, "arm", 3, SPHERE, pose=(pba + l * d, np.eye(3)), scale=[2 * r] * 3, color=yellow),
    ]


def obstacle_markers(ns: int, scene) -> list[dict]:
    """Each convex part of each obstacle as a marker (meshes as their hulls' triangles)."""
    from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Sphere

    brown = (0.63, 0.32, 0.18, 1.0)
    out = []
    for part in scene.parts():
        X = part.X_AG
        pose = (X.translation(), X.rotation().matrix())
        s = part.shape
        k = len(out)
        if isinstance(s, Box):
            out.append(
                _marker(
                    ns, "obstacles", k, CUBE, pose=pose, scale=(s.width(), s.depth(), s.height()), color=brown
                )
            )
        elif isinstance(s, Sphere):
            out.append(
                _marker(ns, "obstacles", k, SPHERE, pose=pose, scale=[2 * s.radius()] * 3, color=brown)
            )
        elif isinstance(s, Ellipsoid):
            out.append(
                _marker(
                    ns,
                    "obstacles",
                    k,
                    SPHERE,
                    pose=pose,
                    scale=(2 * s.a(), 2 * s.b(), 2 * s.c()),
                    color=brown,
                )
            )
        elif isinstance(s, (Cylinder, Capsule)):
            d = 2 * s.radius()
            out.append(
                _marker(ns, "obstacles", k, CYLINDER, pose=pose, scale=(d, d, s.length()), color=brown)
            )
            if isinstance(s, Capsule):
                for sign in (-1, 1):
                    p = X.multiply([0.0, 0.0, sign * s.length() / 2])
                    out.append(
                        _marker(
                            ns, "obstacles", len(out), SPHERE, pose=(p, np.eye(3)), scale=[d] * 3, color=brown
                        )
                    )
        else:  # a convex mesh: its hull's triangles, in A
            from softarm_drake.planning.obstacles import hull_triangles

            v, tris = hull_triangles(part)
            out.append(_marker(ns, "obstacles", k, TRIANGLE_LIST, color=brown, points=v[tris.ravel()]))
    return out


def _diagnostic(ns: int, name: str, level: int, message: str, values) -> dict:
    return {
        "header": ros2_msgs.header(ns, FRAME),
        "status": [
            {
                "level": level,
                "name": name,
                "message": message,
                "hardware_id": "softarm",
                "values": [{"key": k, "value": v} for k, v in values],
            }
        ],
    }


def write_bag(
    path,
    *,
    scenario,
    signals: rs.RunSignals,
    contents=None,
    suffix: str = "",
    scene=None,
    planned=None,
    cameras=(),
    images=(),
) -> dict:
    """Write the run as an MCAP file at ``path`` (replaced only once written
    whole); returns {file, topics: {topic: {type, messages}}, time_base}.

    Args:
        scenario: the scenario the run ran (the arm, the channels).
        signals: the run's signals (from the run, and the LCM log if any).
        contents: the run's LCM log (:class:`~softarm_drake.rig.runlog.LogContents`), if any.
        suffix: the log's channel suffix.
        scene, planned: a tracking run's scene and planned path (n, 3).
        cameras: :class:`~softarm_drake.vision.camera_file.CameraCalibration` s, for ``/tf_static``.
        images: (trial, capture time s, camera name, RGB uint8 array) to write as ``sensor_msgs/Image``.
    """
    from pydrake.common.yaml import yaml_dump_typed

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial")
    t0 = signals.t0_ns
    try:
        with partial.open("wb") as f:
            w = _Writer(f)
            if contents is not None and contents.header:
                import json

                w.write("/softarm/log_header", "std_msgs/String", {"data": json.dumps(contents.header)}, t0)
            w.write("/softarm/scenario", "std_msgs/String", {"data": yaml_dump_typed(scenario)}, t0)
            if cameras:
                tfs = [
                    {
                        "header": ros2_msgs.header(t0, FRAME),
                        "child_frame_id": f"{c.name}_optical",
                        "transform": {
                            "translation": dict(zip("xyz", map(float, c.p_AC), strict=True)),
                            "rotation": _quaternion(c.R_AC),
                        },
                    }
                    for c in cameras
                ]
                w.write("/tf_static", "tf2_msgs/TFMessage", {"transforms": tfs}, t0)
            if scene is not None:
                w.write(
                    "/softarm/obstacles",
                    "visualization_msgs/MarkerArray",
                    {"markers": obstacle_markers(t0, scene)},
                    t0,
                )
            if planned is not None and len(planned):
                line = _marker(
                    t0, "planned_path", 0, LINE_STRIP, scale=(0.002, 0, 0), color=(0, 0, 0, 1), points=planned
                )
                w.write("/softarm/planned_path", "visualization_msgs/MarkerArray", {"markers": [line]}, t0)
            for tr in signals.trials:
                _write_trial(w, signals, tr, scenario)
            if contents is not None:
                _write_mirrors(w, signals, contents, scenario, suffix)
            for trial, t_s, name, rgb in images:
                ns = signals.ns(trial, t_s)
                rgb = np.ascontiguousarray(rgb[..., :3], dtype=np.uint8)
                h, wd = rgb.shape[:2]
                w.write(
                    f"/softarm/camera/{name}/image",
                    "sensor_msgs/Image",
                    {
                        "header": ros2_msgs.header(ns, f"{name}_optical"),
                        "height": h,
                        "width": wd,
                        "encoding": "rgb8",
                        "is_bigendian": 0,
                        "step": 3 * wd,
                        "data": rgb.tobytes(),
                    },
                    ns,
                )
            w.w.finish()
        os.replace(partial, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            partial.unlink()
    return {
        "file": str(path),
        "profile": "ros2",
        "time_base": "header.stamp and log time: the run clock (trials end to end from the run's start); "
        "publish time of LCM messages: when the log received them",
        "run_start_ns": t0,
        "topics": dict(sorted(w.counts.items())),
    }


def _write_trial(w: _Writer, signals: rs.RunSignals, tr: rs.TrialSignals, scenario) -> None:
    k = tr.trial

    def ns(t):
        return signals.ns(k, t)

    for t, p in zip(tr.target.t, tr.target.values, strict=True):
        w.write("/softarm/target", "geometry_msgs/PointStamped", _point(ns(t), p), ns(t))
    for t, p in zip(tr.tip.t, tr.tip.values, strict=True):
        w.write("/softarm/tip/measured", "geometry_msgs/PointStamped", _point(ns(t), p), ns(t))
    for t, p in zip(tr.true_tip.t, tr.true_tip.values, strict=True):
        w.write("/softarm/tip/true", "geometry_msgs/PointStamped", _point(ns(t), p), ns(t))
    for topic, series in (
        ("/softarm/pressure/command", tr.command),
        ("/softarm/pressure/chamber", tr.chamber),
        ("/softarm/pressure/valve", tr.valve),
    ):
        for t, p in zip(series.t, series.values, strict=True):
            w.write(topic, "sensor_msgs/JointState", _joints(ns(t), CHANNELS, effort=p), ns(t))
    for t, q in zip(tr.configuration.t, tr.configuration.values, strict=True):
        w.write(
            "/softarm/configuration",
            "sensor_msgs/JointState",
            _joints(ns(t), CONFIGURATION, position=q),
            ns(t),
        )
    for t, d in zip(tr.body_clearance.t, tr.body_clearance.values, strict=True):
        w.write("/softarm/body_clearance", "std_msgs/Float64", {"data": float(d[0])}, ns(t))
    for t, q in arm_samples(tr):
        w.write(
            "/softarm/arm",
            "visualization_msgs/MarkerArray",
            {"markers": arm_markers(ns(t), q, scenario.arm)},
            ns(t),
        )
    for e in tr.events:
        w.write(
            "/rosout",
            "rcl_interfaces/Log",
            {
                "stamp": ros2_msgs.stamp(ns(e.t)),
                "level": LOG_LEVELS[e.level],
                "name": "softarm",
                "msg": e.text,
                "file": "",
                "function": "",
                "line": 0,
            },
            ns(e.t),
        )


def arm_samples(tr: rs.TrialSignals, rate_hz: float = rs.ARM_RATE_HZ):
    """(t, configuration) at ``rate_hz``: the true configuration where the
    run has it, else posed from the measured frames (the arm's kinematics)."""
    q = rs.body_configuration(tr, tr.tip)
    return [(float(q.t[i]), q.values[i]) for i in rs.decimate(q.t, rate_hz)]


def _write_mirrors(w: _Writer, signals: rs.RunSignals, contents, scenario, suffix: str) -> None:
    """Every rig-channel message, one for one, as a DiagnosticArray of its scalar fields."""
    last = None  # the trial of the latest message on a trial clock
    for _, event, role, msg in rs.lcm_messages(contents, scenario, suffix):
        if msg.trial >= 1:
            last = int(msg.trial)
            ns = signals.ns(last, msg.utime * 1e-6)  # END_TRIAL: utime = the trial's length
        else:  # on no trial's clock (a SHUTDOWN, a status between trials): after the latest trial
            ns = signals.ns(last, math.inf) if last is not None else signals.t0_ns
        if role in ("status", "controller"):
            level = DIAGNOSTIC_LEVELS.get(msg.state, 2)
            text = rs.STATE_NAMES.get(msg.state, str(msg.state)) + (f": {msg.reason}" if msg.reason else "")
        elif role == "command":
            level, text = (1 if msg.mode == m.MODE_VENT else 0), rs.MODE_NAMES.get(msg.mode, str(msg.mode))
        elif role == "tip":
            level, text = (0 if msg.valid else 1), "valid" if msg.valid else "lost"
        else:
            level, text = 0, f"{msg.n} samples"
        values = [*scalar_fields(msg), ("log_receive_utime", str(event.utime))]
        w.write(
            MIRROR[role],
            "diagnostic_msgs/DiagnosticArray",
            _diagnostic(ns, role, level, text, values),
            ns,
            event.utime * 1000,
        )
    scene_channel = scenario.rig.channels.bench_scene + suffix
    for event in contents.events:
        if event.channel == scene_channel:
            msg = m.decode(m.scene_t, event.data)
            if msg is not None:
                w.write("/softarm/rig/bench_scene", "std_msgs/String", {"data": msg.yaml}, event.utime * 1000)


def run_cameras(scenario) -> list:
    """The rendered cameras of ``scenario`` (for ``/tf_static``; none for other cameras)."""
    if scenario.camera.kind != "rendered":
        return []
    from softarm_drake.vision.setup import scenario_cameras

    try:
        return scenario_cameras(scenario.camera)
    except Exception as exc:  # the calibration is not here (a replay elsewhere): no frames, say so
        import sys

        print(f"warning: the MCAP file has no camera frames in /tf_static: {exc}", file=sys.stderr)
        return []


class BagFrames:
    """A tracker frame sink keeping every frame set for ``--mcap-images``:
    ``frames`` is [(trial, capture time, camera name, RGB)]."""

    def __init__(self, names):
        self.names, self.trial, self.frames = list(names), 0, []

    def new_trial(self) -> None:
        self.trial += 1

    def write(self, images, record=None) -> None:
        t = record.t if record is not None else float("nan")
        for name, img in zip(self.names, images, strict=True):
            self.frames.append((max(self.trial, 1), t, name, np.array(img[..., :3], dtype=np.uint8)))
