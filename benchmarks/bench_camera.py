"""The rendered camera and the tip tracker (``docs/camera.md``).

    .venv/bin/python benchmarks/bench_camera.py [--out out/bench_camera] [--skip-control-test]

Reported:

1. rendering per frame (one 640x480 colour image, Drake's VTK engine,
   headless) and detection + triangulation per frame set (two views), on
   the frames of a rendered control-test trial;
2. the real-time factor of the rendered 30-trial control test (and of the
   kinematic one, for comparison) and its tip error per axis;
3. calibration on Drake renders of boards with known truth: intrinsics from
   20 checkerboard views and from 25 ChArUco views, the pose in frame A
   from 3 ChArUco views at known poses, per built-in camera and seed;
4. ``locate`` on 200 OpenCV-drawn image pairs (noise, blur, a yellow
   distractor outside the workspace): tip error.

Not a test: times depend on the machine.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def frames_of_a_trial(duration_s=30.0):
    """Every frame set of one rendered trial (images as the tracker saw them)."""
    import dataclasses as dc

    from softarm_drake.config.scenario import load_scenario
    from softarm_drake.simulation.diagram import build_diagram
    from softarm_drake.simulation.trials import run_trials

    s = load_scenario(REPO / "diagrams" / "paper_control_test_rendered.yaml")
    s = dc.replace(s, task=dc.replace(s.task, trials=1, trial_duration_s=duration_s))
    ad = build_diagram(s)

    class Keep:
        frames = []

        def new_trial(self):
            pass

        def write(self, images):
            self.frames.append([im.copy() for im in images])

    sink = Keep()
    ad.station.camera.frame_sink = sink
    run_trials(ad, s)
    return sink.frames, ad.station.camera.cameras, s.camera.tracker


def bench_frames() -> dict:
    from softarm_drake.vision.locate import locate_tip

    frames, cams, tracker = frames_of_a_trial()
    t = []
    for images in frames:
        t0 = time.perf_counter()
        fix = locate_tip(images, cams, tracker, ball_radius_m=0.01)
        t.append(time.perf_counter() - t0)
        assert fix.valid
    t = np.array(t) * 1e3
    render = bench_render(cams)
    return {
        "frame_sets": len(frames),
        "detect_triangulate_ms": {"median": float(np.median(t)), "p95": float(np.percentile(t, 95))},
        "render_ms_per_image": render,
    }


def bench_render(cams) -> dict:
    """RgbdSensor colour renders of the arm at random configurations."""
    from pydrake.geometry import SceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from softarm_drake.arm.geometry import add_arm_geometry
    from softarm_drake.arm.params import ArmParams
    from softarm_drake.sensors.rendering import add_cameras

    b = DiagramBuilder()
    sg = b.AddSystem(SceneGraph())
    geom = add_arm_geometry(b, params=ArmParams(), scene_graph=sg)
    sensors = add_cameras(b, sg, cams)
    d = b.Build()
    ctx = d.CreateDefaultContext()
    rng = np.random.default_rng(0)
    t = []
    for _ in range(100):
        geom.GetInputPort("configuration").FixValue(
            geom.GetMyContextFromRoot(ctx), [0.3 + 0.1 * rng.random(), *rng.uniform(-0.3, 0.3, 2)]
        )
        for sensor in sensors:
            sc = sensor.GetMyContextFromRoot(ctx)
            t0 = time.perf_counter()
            sensor.color_image_output_port().Eval(sc)
            t.append(time.perf_counter() - t0)
    t = np.array(t[4:]) * 1e3
    return {
        "median": float(np.median(t)),
        "p95": float(np.percentile(t, 95)),
        "image": f"{cams[0].width}x{cams[0].height}",
    }


def bench_control_test() -> dict:
    from softarm_drake import simulate

    out = {}
    for name in ("paper_control_test_rendered", "paper_control_test"):
        folder = REPO / "out" / "bench_camera" / name
        code = simulate.main(["--scenario", name, "--out", str(folder), "--quiet"])
        s = json.loads((folder / "summary.json").read_text())
        last = s["trials"][-1]
        out[name] = {
            "exit": code,
            "realtime_factor": s["performance"]["realtime_factor"],
            "wall_s": s["performance"]["simulation_wall_time_s"],
            "tip_error_rms_mm": {k: v * 1e3 for k, v in s["camera"]["tip_error_rms_m"].items()},
            "tip_error_max_mm": {k: v * 1e3 for k, v in s["camera"]["tip_error_max_m"].items()},
            "trial30_reach_s": last["reach_time_s"],
            "tracker_frames": s["camera"].get("tracker_frames"),
        }
    return out


def bench_calibration() -> list:
    from softarm_drake.resources import builtin_camera_dir
    from softarm_drake.sensors.board_render import board_poses_in_view, render_board_views
    from softarm_drake.vision.boards import BoardSpec
    from softarm_drake.vision.calibration import calibrate_extrinsics_multi, calibrate_intrinsics
    from softarm_drake.vision.camera_file import load_calibration_dir

    rows = []
    for cal in load_calibration_dir(builtin_camera_dir()):
        for seed in range(3):
            for kind, views in (("checkerboard", 20), ("charuco", 25)):
                board = BoardSpec(kind, (9, 7), 0.03, 0.022)
                poses = board_poses_in_view(cal, board, views, seed=seed)
                r = calibrate_intrinsics(
                    {str(i): im for i, im in enumerate(render_board_views(cal, board, poses))}, board
                )
                charuco = BoardSpec("charuco", (9, 7), 0.03, 0.022)
                ext_poses = board_poses_in_view(cal, charuco, 3, seed=100 + seed)
                e = calibrate_extrinsics_multi(
                    render_board_views(cal, charuco, ext_poses), charuco, r.K, r.dist, ext_poses
                )
                dR = e.R_AC.T @ cal.R_AC
                rows.append(
                    {
                        "camera": cal.name,
                        "seed": seed,
                        "intrinsics_board": kind,
                        "rms_px": r.rms_px,
                        "focal_error_pct": float(
                            100 * max(abs(r.K[0, 0] / cal.fx - 1), abs(r.K[1, 1] / cal.fy - 1))
                        ),
                        "principal_point_error_px": float(np.hypot(r.K[0, 2] - cal.cx, r.K[1, 2] - cal.cy)),
                        "position_error_mm": float(1e3 * np.linalg.norm(e.p_AC - cal.p_AC)),
                        "rotation_error_deg": float(
                            np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
                        ),
                    }
                )
                print(rows[-1], flush=True)
    return rows


def bench_locate(n=200) -> dict:
    from softarm_drake.resources import builtin_camera_dir
    from softarm_drake.vision.camera_file import load_calibration_dir
    from softarm_drake.vision.locate import locate_tip
    from softarm_drake.vision.settings import TrackerParams
    from softarm_drake.vision.synthetic import scene_image

    cams = load_calibration_dir(builtin_camera_dir())
    rng = np.random.default_rng(0)
    errs, invalid = [], 0
    for k in range(n):
        tip = np.array([0.05, 0.05, 0.66]) + rng.uniform(-0.15, 0.15, 3)
        balls = [(tip, 0.01), (np.array([-0.36, -0.36, 0.70]), 0.01)]
        images = [scene_image(c, balls, seed=2 * k + j, noise=4.0, blur=1.2) for j, c in enumerate(cams)]
        fix = locate_tip(images, cams, TrackerParams(), ball_radius_m=0.01)
        if not fix.valid:
            invalid += 1
            continue
        errs.append(fix.tip_m - tip)
    e = np.abs(np.array(errs)) * 1e3
    return {
        "pairs": n,
        "invalid": invalid,
        "error_rms_mm": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "error_max_mm": e.max(axis=0).tolist(),
        "error_norm_max_mm": float(np.linalg.norm(np.array(errs), axis=1).max() * 1e3),
    }


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--out", type=Path, default=REPO / "out" / "bench_camera")
    p.add_argument("--skip-control-test", action="store_true")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"frames": bench_frames()}
    print(json.dumps(result["frames"], indent=1), flush=True)
    result["locate"] = bench_locate()
    print(json.dumps(result["locate"], indent=1), flush=True)
    result["calibration"] = bench_calibration()
    if not args.skip_control_test:
        result["control_test"] = bench_control_test()
        print(json.dumps(result["control_test"], indent=1), flush=True)
    (args.out / "bench_camera.json").write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out / 'bench_camera.json'}")


if __name__ == "__main__":
    main()
