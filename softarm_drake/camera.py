"""The tip camera (``docs/camera.md``): calibrate cameras, locate the tip in
images, serve tip measurements to the rig from cameras or videos.

python -m softarm_drake.camera calibrate --name NAME --out CALDIR [--images DIR] [--extrinsics IMAGE
        --board-pose FILE]... --board checkerboard|charuco --squares 9x7 --square-m 0.03 [--marker-m 0.022]
python -m softarm_drake.camera locate --calibration CALDIR IMAGE [IMAGE...] [--json FILE] [--out DIR]
python -m softarm_drake.camera serve --calibration CALDIR (--device N ... | --video FILE ...) [--trial N]
python -m softarm_drake.camera render-board --calibration CALDIR --name NAME --views 20 --out DIR
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from softarm_drake import cli
from softarm_drake.errors import EXIT_NO_SOLUTION, EXIT_OK, InputError
from softarm_drake.io.outputs import atomic_output_dir, atomic_write_file, to_jsonable, write_json

EXAMPLES = """\
  # intrinsics from board images, then the pose in frame A from one ChArUco view at a known pose
  python -m softarm_drake.camera calibrate --name cam_x --images shots/cam_x --board charuco \\
      --squares 9x7 --square-m 0.03 --marker-m 0.022 --extrinsics rig/cam_x.png --board-pose rig/board.yaml \\
      --out my_cameras
  python -m softarm_drake.camera locate --calibration my_cameras cam_x=l.png cam_y=r.png --json tip.json
  python -m softarm_drake.camera serve --calibration my_cameras --device 0 --device 1   # beside serial_bridge
  python -m softarm_drake.camera serve --calibration CAL --video cam_x.mkv --video cam_y.mkv --trial 1
  python -m softarm_drake.camera render-board --calibration diagrams/cameras/stereo_640x480 --name cam_x \\
      --board checkerboard --squares 9x7 --square-m 0.03 --views 20 --out out/board_views
"""

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _add_board(p) -> None:
    p.add_argument("--board", choices=("checkerboard", "charuco"), default="charuco", help="board kind")
    p.add_argument("--squares", default="9x7", help="squares along x and y, COLSxROWS (default 9x7)")
    p.add_argument("--square-m", type=float, default=0.03, help="square side in metres (default 0.03)")
    p.add_argument(
        "--marker-m", type=float, default=0.022, help="ChArUco marker side, metres (default 0.022)"
    )
    p.add_argument(
        "--dictionary", default="DICT_5X5_100", help="ChArUco ArUco dictionary (default DICT_5X5_100)"
    )


def _add_tracker_scenario(p) -> None:
    cli.add_scenario(
        p, "paper_control_test", help="scenario whose camera.tracker settings (colour, workspace) apply"
    )


def build_parser():
    p = cli.parser("camera", __doc__.split("\n")[0], EXAMPLES)
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("calibrate", help="intrinsics (cv2.calibrateCamera) and pose in frame A (solvePnP)")
    c.add_argument("--name", required=True, help="camera name (the file is CALDIR/NAME.yaml)")
    c.add_argument("--images", type=Path, help="folder of board images for the intrinsics")
    c.add_argument(
        "--extrinsics",
        type=Path,
        action="append",
        default=[],
        metavar="IMAGE",
        help="ChArUco image at a known pose",
    )
    c.add_argument(
        "--board-pose",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="YAML with X_AB: {translation, rpy_deg}, the board's pose in frame A (one per --extrinsics)",
    )
    k3 = c.add_mutually_exclusive_group()
    k3.add_argument(
        "--fit-k3", action="store_true", help="always fit k3 (default: kept when it lowers the RMS by > 5 %%)"
    )
    k3.add_argument("--fix-k3", action="store_true", help="never fit k3")
    _add_board(c)
    c.add_argument("--out", type=Path, required=True, help="calibration directory (created or updated)")
    c.add_argument("--quiet", action="store_true")
    lo = sub.add_parser("locate", help="the tip in frame A from one synchronous image set")
    lo.add_argument("--calibration", type=Path, required=True, help="calibration directory")
    lo.add_argument(
        "images", nargs="+", metavar="IMAGE", help="one per camera, in file-name order, or NAME=IMAGE"
    )
    lo.add_argument("--json", type=Path, metavar="FILE", help="write the result as JSON")
    lo.add_argument("--out", type=Path, metavar="DIR", help="write the images with the detection drawn")
    _add_tracker_scenario(lo)
    s = sub.add_parser("serve", help="track the tip in camera or video frames and publish it over LCM")
    s.add_argument("--calibration", type=Path, required=True, help="calibration directory")
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--device", action="append", metavar="N", help="camera device index (one per camera)")
    g.add_argument("--video", type=Path, action="append", metavar="FILE", help="video file (one per camera)")
    s.add_argument(
        "--trial", type=int, help="start this trial at the first frame (default: follow the controller)"
    )
    s.add_argument(
        "--rate", type=float, help="frames per second (devices; default: the scenario's camera rate)"
    )
    s.add_argument("--frames", type=int, help="stop after this many frame sets")
    s.add_argument(
        "--as-fast-as-possible", action="store_true", help="videos: do not pace at the file's frame rate"
    )
    _add_tracker_scenario(s)
    cli.add_lcm_url(s)
    cli.add_lab_tools(s, mcap=False)
    cli.add_outputs(s, "out/camera_serve")
    r = sub.add_parser(
        "render-board", help="Drake renders of a board seen by a calibrated camera (known truth)"
    )
    r.add_argument("--calibration", type=Path, required=True, help="calibration directory of the camera")
    r.add_argument("--name", required=True, help="the camera")
    r.add_argument("--views", type=int, default=20, help="random board poses (default 20)")
    r.add_argument("--seed", type=int, default=0)
    _add_board(r)
    cli.add_outputs(r, "out/board_views")
    return p


def _board(args):
    from softarm_drake.vision.boards import BoardSpec, parse_squares

    board = BoardSpec(args.board, parse_squares(args.squares), args.square_m, args.marker_m, args.dictionary)
    board.check()
    return board


def read_image(path: Path):
    """An RGB uint8 image (InputError if unreadable)."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(f"image not found: {path}")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"cannot read image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_pose(path: Path, key: str = "X_AB"):
    """A RigidTransform from ``{key: {translation: [...], rpy_deg: [...]}}``."""
    import math

    import numpy as np
    from pydrake.math import RigidTransform, RollPitchYaw

    from softarm_drake.io.yamlfile import read_yaml_mapping

    raw = read_yaml_mapping(path, "board pose")
    pose = raw.get(key)
    if not isinstance(pose, dict) or set(pose) != {"translation", "rpy_deg"}:
        raise InputError(f"{path}: needs {key}: {{translation: [x, y, z], rpy_deg: [roll, pitch, yaw]}}")
    for field in ("translation", "rpy_deg"):
        v = pose[field]
        if not (
            isinstance(v, list)
            and len(v) == 3
            and all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)
        ):
            raise InputError(f"{path}: {key}.{field} must be 3 finite numbers, got {v!r}")
    return RigidTransform(RollPitchYaw(np.radians(pose["rpy_deg"])), pose["translation"])


def cmd_calibrate(args) -> int:
    from softarm_drake.vision.camera_file import write_camera_file
    from softarm_drake.vision.camera_fit import calibrate_camera

    board = _board(args)
    if not args.images and not args.extrinsics:
        raise InputError("give --images (intrinsics), --extrinsics with --board-pose (pose), or both")
    if len(args.extrinsics) != len(args.board_pose):
        raise InputError(
            f"--extrinsics and --board-pose come in pairs: got {len(args.extrinsics)} image(s) and "
            f"{len(args.board_pose)} pose file(s)"
        )
    if args.extrinsics and board.kind != "charuco":
        raise InputError(
            "--extrinsics needs a ChArUco board (--board charuco): a checkerboard's corner order "
            "is ambiguous by a half turn"
        )
    poses = [read_pose(p) for p in args.board_pose]  # every input checked before any work
    ext_images = [read_image(p) for p in args.extrinsics]
    images = None
    if args.images:
        if not args.images.is_dir():
            raise InputError(f"--images folder not found: {args.images}")
        files = sorted(p for p in args.images.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise InputError(f"--images {args.images} holds no images ({', '.join(IMAGE_SUFFIXES)})")
        images = {p.name: read_image(p) for p in files}
    fit = calibrate_camera(
        args.name,
        args.out,
        board,
        images,
        ext_images,
        args.extrinsics,
        poses,
        True if args.fit_k3 else False if args.fix_k3 else "auto",
    )
    cal, report, residuals = fit.calibration, fit.report, fit.residuals_px
    existing_path = args.out / f"{args.name}.yaml"
    if not fit.pose_calibrated:
        print(
            f"warning: {args.name}'s pose in frame A is not calibrated (X_AC is the identity); "
            "run calibrate again with --extrinsics and --board-pose",
            file=sys.stderr,
        )
    args.out.mkdir(parents=True, exist_ok=True)
    # the camera file is written last: a failure before leaves the directory as it was
    from softarm_drake.vision.plots import plot_calibration_report

    png = args.out / f"{args.name}_calibration.png"
    plot_calibration_report(png, report, residuals)
    report["plot"] = png.name
    atomic_write_file(args.out / f"{args.name}.fit.json", json.dumps(to_jsonable(report), indent=2) + "\n")
    tmp = args.out / f".{args.name}.yaml.tmp"
    write_camera_file(tmp, cal)
    tmp.replace(existing_path)
    intr_txt = (
        f"intrinsics RMS {report['intrinsics']['reprojection_rms_px']:.3f} px over "
        f"{len(report['intrinsics']['used'])} images"
        if "reprojection_rms_px" in report["intrinsics"] and not report["intrinsics"].get("kept")
        else "intrinsics kept"
    )
    ext_txt = (
        f"pose RMS {report['extrinsics']['reprojection_rms_px']:.3f} px"
        if report["extrinsics"] and "reprojection_rms_px" in report["extrinsics"]
        else "pose " + ("kept" if report["extrinsics"] else "not calibrated")
    )
    if not args.quiet:
        for image, row in report["intrinsics"].get("per_image", {}).items():
            if "skipped" in row:
                print(f"  {image}: skipped: {row['skipped']}", file=sys.stderr)
            else:
                print(
                    f"  {image}: {row['detector']}, {row['corners']} corners, {row['rms_px']:.3f} px",
                    file=sys.stderr,
                )
        if "k3" in report["intrinsics"]:
            k3 = report["intrinsics"]["k3"]
            print(f"  k3 {'fitted' if k3['fitted'] else 'fixed at 0'}: {k3['why']}", file=sys.stderr)
    print(f"wrote {existing_path}: {intr_txt}; {ext_txt}; report {args.name}.fit.json, {png.name}")
    return EXIT_OK


def _scenario(args):
    from softarm_drake.config.scenario import load_scenario

    return load_scenario(cli.resolve_file("scenario", args.scenario), cli.scenario_text(args))


def _assign_images(values: list[str], cams) -> list[Path]:
    """Image paths in camera order, from positional values (file order) or NAME=IMAGE."""
    names = [c.name for c in cams]
    named = [v for v in values if "=" in v]
    if named and len(named) != len(values):
        raise InputError("give every image as NAME=IMAGE, or none (then in the camera files' order)")
    if len(values) != len(cams):
        raise InputError(f"{len(values)} image(s) for {len(cams)} camera(s) ({', '.join(names)})")
    if not named:
        return [Path(v) for v in values]
    by_name = {}
    for v in named:
        name, path = v.split("=", 1)
        if name not in names:
            raise InputError(f"unknown camera {name!r} (cameras: {', '.join(names)})")
        if name in by_name:
            raise InputError(f"camera {name} given twice")
        by_name[name] = Path(path)
    return [by_name[n] for n in names]


def cmd_locate(args) -> int:
    from softarm_drake.vision.camera_file import load_calibration_dir
    from softarm_drake.vision.drawing import draw_detection
    from softarm_drake.vision.locate import locate_tip

    cams = load_calibration_dir(args.calibration, min_cameras=2)
    paths = _assign_images(args.images, cams)
    images = [read_image(p) for p in paths]
    scenario = _scenario(args)
    fix = locate_tip(images, cams, scenario.camera.tracker, ball_radius_m=scenario.arm.tip_ball_radius_m)
    result = fix.to_json()
    result["images"] = [str(p) for p in paths]
    if args.json:
        atomic_write_file(args.json, json.dumps(to_jsonable(result), indent=2) + "\n")
    if args.out:
        import cv2

        with atomic_output_dir(args.out) as out:
            for cal, img, balls, view, p in zip(cams, images, fix.balls, fix.views, paths, strict=True):
                drawn = draw_detection(img, balls, view, cal, fix.tip_m if fix.valid else None)
                cv2.imwrite(
                    str(out / f"{cal.name}_{p.stem}_detection.png"), cv2.cvtColor(drawn, cv2.COLOR_RGB2BGR)
                )
            write_json(out / "locate.json", result)
    if fix.valid:
        x, y, z = fix.tip_m
        errs = ", ".join(
            f"{v['camera']} {v['reprojection_error_px']:.2f} px" for v in fix.views if v["pixel"]
        )
        print(f"tip in frame A: x {x:.4f} y {y:.4f} z {z:.4f} m (reprojection: {errs})")
        return EXIT_OK
    counts = ", ".join(f"{v['camera']} {v['candidates']}" for v in fix.views)
    print(f"no tip: {fix.cause} (candidates per camera: {counts})", file=sys.stderr)
    return EXIT_NO_SOLUTION


def cmd_serve(args) -> int:
    from softarm_drake.rig.camera_node import CameraNode, FrameSources, serve_frames
    from softarm_drake.rig.config import with_lcm_url
    from softarm_drake.rig.transport import LcmBus
    from softarm_drake.vision.camera_file import load_calibration_dir

    cams = load_calibration_dir(args.calibration, min_cameras=2)
    if args.trial is not None and args.trial < 1:
        raise InputError(f"--trial must be >= 1, got {args.trial}")
    if args.frames is not None and args.frames < 1:
        raise InputError(f"--frames must be >= 1, got {args.frames}")
    if args.rate is not None and not (args.rate > 0) and args.video is None:
        raise InputError(f"--rate must be > 0, got {args.rate}")
    if args.video is not None and args.rate is not None:
        raise InputError("--rate applies to --device; a video plays at its own frame rate")
    sources = args.device if args.device is not None else args.video
    if len(sources) != len(cams):
        raise InputError(
            f"{len(sources)} source(s) for {len(cams)} camera(s) ({', '.join(c.name for c in cams)})"
        )
    scenario = _scenario(args)
    rig = scenario.rig if args.lcm_url is None else with_lcm_url(scenario.rig, args.lcm_url)
    for d in args.device or []:
        if not str(d).isdigit():
            raise InputError(f"--device must be a device index (0, 1, ...), got {d!r}")
    frames = FrameSources(sources, kind="device" if args.device is not None else "video")
    period = 1.0 / frames.fps if frames.fps else 1.0 / (args.rate or 1.0 / scenario.camera.period_s)
    t_start = time.perf_counter()
    cli.check_lab_tools(args)
    run = {"stopped": "end of the video" if frames.kind == "video" else "", "node": None, "rerun": None}
    try:
        run["node"] = node = CameraNode(
            cameras=cams,
            tracker=scenario.camera.tracker,
            ball_radius_m=scenario.arm.tip_ball_radius_m,
            rig=rig,
            bus=LcmBus(rig.lcm),
            trial=args.trial,
        )
        run["rerun"] = session = cli.start_rerun(args, f"camera node: {', '.join(c.name for c in cams)}")
        if session is not None:
            from softarm_drake.viz.rerun_view import NodeFrames

            session.scene(None, None, cams)
            node.frame_sink = NodeFrames(session, [c.name for c in cams])
        print(
            f"serving {len(cams)} camera(s) at {1 / period:g} fps on {rig.lcm.lcm_url} "
            f"({'trial ' + str(args.trial) if args.trial else 'following the controller'})",
            file=sys.stderr,
        )
        with cli.progress(
            total=args.frames or frames.frames, unit="frame", desc="camera", quiet=args.quiet
        ) as bar:
            why = serve_frames(
                node,
                frames,
                period,
                max_frames=args.frames,
                video_clock=frames.kind == "video" and args.trial is not None,
                paced=not args.as_fast_as_possible or frames.kind == "device",
                on_frame=lambda: bar.update(1),
            )
            run["stopped"] = why or run["stopped"]
    except (KeyboardInterrupt, cli.Terminated) as exc:
        run["stopped"] = (
            "interrupted (Ctrl-C)" if isinstance(exc, KeyboardInterrupt) else f"terminated ({exc})"
        )
        _write_served(
            args, cams, sources, frames, period, rig, run, t_start
        )  # what it did, then the exit code
        raise
    finally:
        frames.close()
    _write_served(args, cams, sources, frames, period, rig, run, t_start)
    node = run["node"]
    print(
        f"published {node.counters.frames_published} frames ({node.counters.frames_valid} valid); "
        f"stopped: {run['stopped']}; wrote {args.out}/serve.json, serve.png"
    )
    return EXIT_OK


def _write_served(args, cams, sources, frames, period, rig, run, t_start) -> None:
    """``serve.json`` and ``serve.png``: what the node did, however it stopped."""
    from softarm_drake.vision.plots import plot_served

    node = run["node"]
    if node is None:
        return
    summary = {
        "calibration": str(args.calibration),
        "cameras": [c.name for c in cams],
        "sources": [str(s) for s in sources],
        "kind": frames.kind,
        "fps": 1 / period,
        "lcm_url": rig.lcm.lcm_url,
        "stopped": run["stopped"],
        "wall_time_s": time.perf_counter() - t_start,
        **node.summary(),
        "published": node.published,
        "plots": ["serve.png"],
    }
    with atomic_output_dir(args.out) as out:
        plot_served(out / "serve.png", node.published)
        summary["rerun_view"] = run["rerun"].close(out / "run.rrd") if run["rerun"] is not None else None
        write_json(out / "serve.json", summary)


def cmd_render_board(args) -> int:
    import cv2

    from softarm_drake.sensors.board_render import board_poses_in_view, render_board_views
    from softarm_drake.vision.camera_file import load_calibration_dir

    board = _board(args)
    cams = {c.name: c for c in load_calibration_dir(args.calibration)}
    if args.name not in cams:
        raise InputError(f"no camera {args.name!r} in {args.calibration} (cameras: {', '.join(cams)})")
    if args.views < 1:
        raise InputError(f"--views must be >= 1, got {args.views}")
    cal = cams[args.name]
    poses = board_poses_in_view(cal, board, args.views, seed=args.seed)
    images = render_board_views(cal, board, poses)
    from pydrake.math import RollPitchYaw

    with atomic_output_dir(args.out) as out:
        entries = []
        for k, (img, X) in enumerate(zip(images, poses, strict=True)):
            name = f"view_{k:03d}.png"
            cv2.imwrite(str(out / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            pose = {
                "translation": [float(v) for v in X.translation()],
                "rpy_deg": [
                    float(v) for v in (RollPitchYaw(X.rotation()).vector() * 180 / 3.141592653589793)
                ],
            }
            import yaml

            (out / f"view_{k:03d}_pose.yaml").write_text(
                yaml.safe_dump({"X_AB": pose}, default_flow_style=None)
            )
            entries.append({"image": name, "X_AB": pose})
        write_json(out / "views.json", {"camera": cal.name, "board": args.board, "views": entries})
    print(f"wrote {len(images)} views of the board to {args.out}/ (poses in view_NNN_pose.yaml)")
    return EXIT_OK


@cli.command(build_parser)
def main(args) -> int:
    return {
        "calibrate": cmd_calibrate,
        "locate": cmd_locate,
        "serve": cmd_serve,
        "render-board": cmd_render_board,
    }[args.command](args)


if __name__ == "__main__":
    cli.run(main)
