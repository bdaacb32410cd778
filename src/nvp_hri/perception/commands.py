"""``nvp-hri scene``, ``nvp-hri record`` and ``nvp-hri calibrate``: the perception stage's commands.

Examples::

    nvp-hri scene --recording frames/ --frame 2 --png scene.png > scene.json   # Γ of one recorded frame
    nvp-hri scene --camera sim --seed 4 --config cell.toml                    # ... of the simulated cell

    nvp-hri record frames/ --camera sim --frames 5 --seed 3       # a recording folder (camera.json + PNGs)
    nvp-hri record frames/ --camera realsense --T-base-cam T.json --frames 30
    nvp-hri calibrate --sim --views 10 --config cell.toml         # the simulated cell, truth known
    nvp-hri calibrate --views-dir views/ --config cell.toml       # camera.json + rgb/*.png + tcp_poses.json

A calibration views folder is a recording folder (its camera.json gives K and distortion; its
T_base_cam is ignored) plus ``tcp_poses.json``: ``[[4x4 T_base_tcp], ...]`` in metres, one per frame,
in frame order, read from the robot when each image was taken.
"""

from __future__ import annotations

import json
import sys

from ..argtypes import int_in


def register(subparsers) -> None:
    sc = subparsers.add_parser("scene", help="one RGB-D frame -> Γ (JSON that target, plan and check read) "
                                             "and the annotated picture")
    sc.add_argument("--recording", default=None, metavar="DIR", help="a recording folder (nvp-hri record)")
    sc.add_argument("--frame", type=int_in(0, 10**9), default=0, help="which frame of the recording (from 0)")
    sc.add_argument("--camera", default=None, choices=["recording", "sim"],
                    help="recording (default with --recording) or sim: the simulated cell of --seed")
    sc.add_argument("--seed", type=int_in(0, 2**31 - 1), default=0, help="sim: the cell's layout")
    sc.add_argument("--segmenter", default=None, help="segmenter backend (default: the cell file's, or geometric)")
    sc.add_argument("--config", default=None, metavar="TOML",
                    help="cell file: its segmenter, [segmenter.options] and gripper width")
    sc.add_argument("--png", default=None, metavar="FILE", help="write the annotated picture here")
    sc.set_defaults(func=cmd_scene)

    rec = subparsers.add_parser("record", help="record RGB-D frames into a folder (camera.json + PNGs)")
    rec.add_argument("out", help="the folder to create (must not exist); written atomically")
    rec.add_argument("--camera", default="sim", choices=["sim", "realsense", "recording"])
    rec.add_argument("--frames", type=int, default=1)
    rec.add_argument("--seed", type=int, default=0, help="sim: the cell's layout")
    rec.add_argument("--source", default=None, help="recording: the folder to copy from")
    rec.add_argument("--bag", default=None, help="realsense: play this recording (.db3 or .bag) instead of a live camera")
    rec.add_argument("--T-base-cam", dest="T_base_cam", default=None,
                     help="realsense: the 4x4 camera->base JSON matrix (from nvp-hri calibrate)")
    rec.set_defaults(func=cmd_record)

    cal = subparsers.add_parser("calibrate", help="hand-eye calibration of T_base_cam from ChArUco views")
    src = cal.add_mutually_exclusive_group(required=True)
    src.add_argument("--sim", action="store_true", help="render the views in the simulated cell (truth known)")
    src.add_argument("--views-dir", default=None, help="a recording folder with tcp_poses.json")
    cal.add_argument("--views", type=int, default=10, help="--sim: how many views")
    cal.add_argument("--seed", type=int, default=0)
    cal.add_argument("--board", default="7x5,0.045,0.034,DICT_4X4_50",
                     help="squares_x x squares_y, square m, marker m, OpenCV dictionary")
    cal.add_argument("--method", default="park", help="tsai | park | horaud | andreff | daniilidis")
    cal.add_argument("--config", default=None, help="write [camera].T_base_cam into this TOML cell config")
    cal.set_defaults(func=cmd_calibrate)


def _board(text: str):
    from ..errors import ConfigError
    from .calibration import BoardSpec

    try:
        dims, square, marker, dictionary = text.split(",")
        sx, sy = (int(v) for v in dims.lower().split("x"))
        return BoardSpec(sx, sy, float(square), float(marker), dictionary.strip())
    except ValueError:
        raise ConfigError(f"--board: expected 'NxM,square,marker,DICT', got {text!r}") from None


def cmd_scene(args) -> int:
    import time

    from ..errors import ConfigError
    from ..files import check_output_file
    from ..registry import build_with_options, resolve_backend
    from .cameras import build_camera
    from .scene_builder import build_scene
    from .segmentation import SEGMENTERS, SegmenterConfig

    camera_name = args.camera or ("recording" if args.recording else None)
    if camera_name is None:
        raise ConfigError("nothing to look at: give --recording DIR (or --camera sim)")
    if camera_name == "recording" and not args.recording:
        raise ConfigError("--recording: the recording folder to read (with --camera recording)")
    if camera_name == "sim" and args.recording:
        raise ConfigError("--recording and --camera sim: choose one")
    if args.png:
        check_output_file(args.png, "--png")
    gripper, options, name, source = 0.085, {}, "geometric", "--segmenter"
    if args.config:
        from ..config import load_cell

        cell = load_cell(args.config)
        gripper, options = cell.envelope.gripper_max_width, cell.options.get("segmenter", {})
        name, source = cell.backends.segmenter, f"{cell.source}: segmenter.options"
    segmenter = build_with_options(resolve_backend(SEGMENTERS, "segmenter", args.segmenter or name), options,
                                   source, SegmenterConfig)
    camera = build_camera("sim", seed=args.seed) if camera_name == "sim" else build_camera("recording",
                                                                                            folder=args.recording)
    with camera:
        if camera_name == "recording" and args.frame >= len(camera):
            raise ConfigError(f"--frame {args.frame}: {args.recording} has {len(camera)} frames (0..{len(camera) - 1})")
        for _ in range(args.frame + 1):
            frame = camera.read()
    t0 = time.perf_counter()
    masks = segmenter.segment(frame)
    seg_ms = (time.perf_counter() - t0) * 1000
    scene = build_scene(frame, masks, gripper, getattr(segmenter, "table_height", None))
    out = scene.to_dict() | {"segmenter": args.segmenter or name, "segmentation_ms": round(seg_ms, 1)}
    if args.png:
        from ..feedback.draw import draw_interaction

        draw_interaction(frame, scene).save(args.png, format="PNG")  # whatever the name ends in
        out["picture"] = str(args.png)
    print(json.dumps(out, indent=2))
    n = len(scene.objects)
    grasp = sum(o.graspable for o in scene.objects)
    print(f"{n} object{'s' * (n != 1)} ({grasp} graspable, {n - grasp} obstacle{'s' * (n - grasp != 1)}) "
          f"in {seg_ms:.0f} ms", file=sys.stderr)
    return 0


def cmd_record(args) -> int:
    from ..errors import ConfigError
    from .cameras import build_camera
    from .cameras.recording import RecordingWriter

    if args.frames < 1:
        raise ConfigError("--frames: at least 1")
    if args.seed < 0:
        raise ConfigError(f"--seed: expected an integer >= 0, got {args.seed}")
    if args.camera == "sim":
        camera = build_camera("sim", seed=args.seed)
    elif args.camera == "recording":
        if not args.source:
            raise ConfigError("--source: the recording folder to read (with --camera recording)")
        camera = build_camera("recording", folder=args.source)
    else:
        from ..geometry import rigid_transform_from_json

        if not args.T_base_cam:
            raise ConfigError("--T-base-cam: the realsense camera needs its calibrated pose (nvp-hri calibrate)")
        camera = build_camera("realsense", T_base_cam=rigid_transform_from_json(args.T_base_cam), bag=args.bag)
    with camera, RecordingWriter(args.out) as writer:
        for _ in range(args.frames):
            writer.add(camera.read())
    print(json.dumps({"recording": str(args.out), "frames": args.frames}))
    return 0


def cmd_calibrate(args) -> int:
    import numpy as np

    from ..errors import ConfigError, InputFileError, PerceptionError
    from .calibration import board_pose, calibrate_eye_to_hand, write_camera_config

    if args.seed < 0:
        raise ConfigError(f"--seed: expected an integer >= 0, got {args.seed}")
    spec = _board(args.board)
    robot, board, truth = [], [], None
    if args.sim:
        from scipy.spatial.transform import Rotation

        from ..geometry import make_transform
        from ..sim.board import simulated_views
        from ..sim.cell import CellConfig, SimCell

        cfg = CellConfig(image_width=1280, image_height=960)
        T_tcp_board = make_transform(Rotation.from_euler("xyz", [180, 0, 90], degrees=True).as_matrix(),
                                     [0.03, -0.12, 0.04])
        with SimCell(cfg, args.seed) as cell:
            views = simulated_views(cell, spec, T_tcp_board, args.views, np.random.default_rng(args.seed),
                                    centre=(0.72, -0.22, 0.33), tilt_deg=35.0)
        K, dist, truth = cfg.intrinsics, None, cfg.T_base_cam
        frames = [(T, rgb) for T, rgb in views]
    else:
        from pathlib import Path

        from .cameras.recording import RecordingCamera

        poses_path = Path(args.views_dir) / "tcp_poses.json"
        try:
            poses = np.asarray(json.loads(poses_path.read_text()), dtype=float)
        except (OSError, ValueError, RecursionError, OverflowError) as exc:
            raise InputFileError(f"{poses_path}: expected a JSON list of 4x4 T_base_tcp matrices "
                                 f"({str(exc)[:120]})") from None
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise InputFileError(f"{poses_path}: expected a list of 4x4 matrices, got shape {poses.shape}")
        with RecordingCamera(args.views_dir) as cam:
            if len(cam) != len(poses):
                raise InputFileError(f"{poses_path}: {len(poses)} poses for {len(cam)} frames")
            frames = [(T, cam.read().rgb) for T in poses]
            K, dist = cam.info.intrinsics, cam.info.distortion
    for T_base_tcp, rgb in frames:
        T_cam_board = board_pose(rgb, K, dist, spec)
        if T_cam_board is not None:
            robot.append(T_base_tcp)
            board.append(T_cam_board)
    print(f"board found in {len(robot)} of {len(frames)} views", file=sys.stderr)
    if len(robot) < 3:
        raise PerceptionError(f"the board was found in only {len(robot)} views; need at least 3")
    result = calibrate_eye_to_hand(robot, board, args.method)
    out = result.to_dict()
    if truth is not None:
        d = np.linalg.inv(truth) @ result.T_base_cam
        out["error_vs_truth"] = {"mm": round(float(np.linalg.norm(d[:3, 3]) * 1000), 3),
                                 "deg": round(float(np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1)))), 4)}
    if args.config:
        write_camera_config(args.config, result.T_base_cam,
                            {"calibration_residual_mm": round(result.residual_mm, 3),
                             "calibration_residual_deg": round(result.residual_deg, 4),
                             "calibration_views": result.views})
        out["config"] = str(args.config)
    print(json.dumps(out, indent=2))
    return 0
