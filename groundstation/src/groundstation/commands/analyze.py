"""``groundstation analyze FRAME1 FRAME2 FRAME3``: the safe avoidance side from three frames;
``groundstation calibrate``: the reference template fitted to one's own camera;
``groundstation calibrate-camera``: the camera's intrinsics and distortion from checkerboard views."""

from __future__ import annotations

import sys

# Literal copies of groundstation.vision's DETECTORS, METHODS and TEMPLATE_NAMES (a test keeps
# them equal): the vision package loads OpenCV, which other subcommands should not wait for.
DETECTORS = ("sift", "surf", "orb", "akaze")
METHODS = ("fused", "free-space", "paper", "baseline")
TEMPLATE_NAMES = ("geometric", "table3")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "analyze",
        help="decide the safe avoidance side from the three frames of an approach",
        description=(
            "From the three frames captured at 150, 135 and 120 cm, estimate the depth of the "
            "tracked points, map the free space and pick the corridor the drone fits through "
            "(free-space, default), or classify the obstacle and free regions as the first paper "
            "does (paper), or use the second paper's baseline; print the safe side, the lateral "
            "offset (m, positive left), the target pixel and its bearing (degrees, positive left)."
        ),
    )
    p.add_argument("frames", nargs=3, metavar="FRAME", help="frames 1, 2 and 3 (PNG, JPEG, ...)")
    p.add_argument("--detector", choices=DETECTORS, default="sift",
                   help="keypoint detector (default sift; surf falls back to sift when absent)")
    p.add_argument("--method", choices=METHODS, default="fused",
                   help="fused: the paper's side vetoed by the free-space evidence (default); "
                        "free-space: depth map and corridor; paper: the first paper's region "
                        "classification; baseline: convex-hull growth")
    p.add_argument("--camera", default=None, metavar="pinhole|ardrone2|CAMERA.json",
                   help="camera model for undistortion (free-space; default: a pinhole of --hfov; "
                        "CAMERA.json from `groundstation calibrate-camera`)")
    p.add_argument("--lidar-cm", type=float, nargs=3, default=None, metavar=("L1", "L2", "L3"),
                   help="the LIDAR readings at the three frames (cm; default 150 135 120)")
    p.add_argument("--template", type=_template_arg, default="geometric", metavar="geometric|table3|FILE.json",
                   help="reference distance-ratio template (default geometric; FILE.json from "
                        "`groundstation calibrate`)")
    p.add_argument("--hfov", type=float, default=62.0, metavar="DEG",
                   help="horizontal field of view of the camera (default 62)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--points", action="store_true", help="with --json: include every point and its label")
    p.add_argument("--annotate", metavar="OUT.png", help="write an annotated picture of the decision")
    p.set_defaults(func=run)

    c = subparsers.add_parser(
        "calibrate",
        help="fit the distance-ratio template from frames of a textured board at known distances",
        description=(
            "Fit the reference template of `analyze` to your own camera. Point the drone at a flat, "
            "textured board that fills the view; at each distance Z (LIDAR, cm) capture a frame, "
            "then one 15 cm and one 30 cm nearer, as in flight. Give at least two distances around "
            "the 300 cm reference, e.g. --at 400 ... --at 300 ... --at 200 .... The fitted template "
            "is written as JSON for `analyze --template FILE.json`."
        ),
    )
    c.add_argument("--at", nargs=4, action="append", required=True, dest="sets",
                   metavar=("Z_CM", "FRAME_Z", "FRAME_Z-15", "FRAME_Z-30"),
                   help="a distance in cm and the three frames taken there (repeat for each distance)")
    c.add_argument("--detector", choices=DETECTORS, default="sift",
                   help="keypoint detector (default sift; use the one you fly with)")
    c.add_argument("--out", metavar="FILE.json", help="write the template here")
    c.add_argument("--name", default="calibrated", help="the template's name (default calibrated)")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=run_calibrate)

    k = subparsers.add_parser(
        "calibrate-camera",
        help="calibrate the camera's intrinsics and lens distortion from checkerboard pictures",
        description=(
            "Print a checkerboard, hold it in front of the drone's camera at 10 to 20 different "
            "poses (tilted, near the corners of the frame, filling a good part of it) and save a "
            "frame of each. The intrinsics and the radial/tangential distortion are fitted with "
            "OpenCV's calibrateCamera and written as JSON for `analyze --camera FILE.json` and "
            "the flight configuration."
        ),
    )
    k.add_argument("frames", nargs="+", metavar="FRAME", help="pictures of the checkerboard")
    k.add_argument("--pattern", default="9x6", metavar="COLSxROWS",
                   help="inner corners of the board (default 9x6, OpenCV's sample board)")
    k.add_argument("--square-mm", type=float, default=25.0, help="side of a square in mm (default 25)")
    k.add_argument("--out", required=True, metavar="CAMERA.json", help="write the camera file here")
    k.add_argument("--name", default="calibrated", help="the camera's name in the file")
    k.add_argument("--json", action="store_true", help="print one JSON object")
    k.set_defaults(func=run_calibrate_camera)


def _pattern_arg(value: str) -> tuple:
    parts = value.lower().split("x")
    try:
        cols, rows = (int(v) for v in parts)
    except ValueError:
        raise ValueError(f"pattern: expected COLSxROWS inner corners such as 9x6, got {value!r}") from None
    if cols < 2 or rows < 2:
        raise ValueError(f"pattern: {value!r} needs at least 2 inner corners each way")
    return cols, rows


def run_calibrate_camera(args) -> int:
    import json
    import pathlib

    from ..errors import VisionError
    from ..vision import read_frame
    from ..vision.camera import calibrate_camera, save_camera

    pattern = _pattern_arg(args.pattern)
    if not args.square_mm > 0:
        raise ValueError(f"square_mm: {args.square_mm!r} must be positive")
    if not args.out.lower().endswith(".json"):
        raise ValueError(f"out: {args.out} should end in .json")
    if not pathlib.Path(args.out).parent.is_dir():
        raise VisionError(f"{pathlib.Path(args.out).parent}: no such directory for the camera file")
    frames = [read_frame(path) for path in args.frames]
    progress = None if args.json else (lambda line: print(f"  {line}"))
    camera, used = calibrate_camera(frames, pattern=pattern, square_m=args.square_mm / 1000.0,
                                    names=args.frames, name=args.name, progress=progress)
    save_camera(camera, args.out)
    if args.json:
        print(json.dumps({**camera.as_dict(), "used": used, "out": args.out}))
        return 0
    k1, k2, p1, p2, k3 = camera.dist
    print(f"board found in {len(used)} of {len(frames)} frames; reprojection error {camera.rms_px:.3f} px")
    print(f"fx {camera.fx:.2f}  fy {camera.fy:.2f}  cx {camera.cx:.2f}  cy {camera.cy:.2f}  "
          f"({camera.width}x{camera.height})")
    print(f"k1 {k1:+.5f}  k2 {k2:+.5f}  p1 {p1:+.6f}  p2 {p2:+.6f}  k3 {k3:+.5f}")
    print(f"camera: {args.out} (use: groundstation analyze F1 F2 F3 --camera {args.out})")
    return 0


def _template_arg(value: str) -> str:
    import argparse

    if value in TEMPLATE_NAMES or value.lower().endswith(".json"):
        return value
    raise argparse.ArgumentTypeError(f"expected {', '.join(TEMPLATE_NAMES)} or a FILE.json from "
                                     f"`groundstation calibrate`, got {value!r}")


def run_calibrate(args) -> int:
    import json

    from ..vision import calibrate_from_frames, read_frame, resolve_detector, save_template

    import pathlib

    from ..errors import VisionError

    if args.out and not args.out.lower().endswith(".json"):
        raise ValueError(f"out: {args.out} should end in .json")
    if args.out and not pathlib.Path(args.out).parent.is_dir():
        # Checked before the (slow) measurements, not after.
        raise VisionError(f"{pathlib.Path(args.out).parent}: no such directory for the template")
    distances = []
    for z, *_ in args.sets:
        try:
            distances.append(float(z))
        except ValueError:
            raise ValueError(f"at: the distance {z!r} is not a number of cm") from None
    sets = [(z, *(read_frame(path) for path in paths)) for z, (_, *paths) in zip(distances, args.sets)]
    used, note = resolve_detector(args.detector)
    if note and not args.json:
        print(f"note: {note}", file=sys.stderr)
    progress = None if args.json else (lambda line: print(f"  {line}"))
    template, measured = calibrate_from_frames(sets, detector=used, name=args.name, progress=progress)
    if args.out:
        save_template(template, args.out)
    fit = {str(s): {"a": round(a, 3), "b": round(b, 3)} for s, (a, b) in template.model.items()}
    reference = {str(s): round(template.reference(s), 4) for s in (15, 30)}
    if args.json:
        print(json.dumps({"name": template.name, "detector": used, "notes": [note] if note else [],
                          "measured": {str(s): [[z, round(r, 4)] for z, r in v] for s, v in measured.items()},
                          "model": fit, "reference_300cm": reference, "out": args.out}))
        return 0
    for s in (15, 30):
        a, b = template.model[s]
        print(f"{s} cm: dR(Z) = 1 + {a:.2f} / (Z - {b:.2f})   (pinhole: 1 + {s} / (Z - {s}))")
    print(f"reference at 300 cm: {reference['15']:.4f} (15 cm), {reference['30']:.4f} (30 cm); "
          f"pinhole {300 / 285:.4f}, {300 / 270:.4f}")
    if args.out:
        print(f"template: {args.out} (use: groundstation analyze F1 F2 F3 --template {args.out})")
    return 0


def run(args) -> int:
    from ..vision import analyze, read_frame, write_annotation

    if args.method not in ("paper", "fused") and args.template != "geometric":
        raise ValueError(f"template: --template applies to --method paper or fused, not {args.method}")
    if args.method not in ("free-space", "fused") and (args.camera is not None or args.lidar_cm is not None):
        raise ValueError(f"camera: --camera and --lidar-cm apply to --method free-space or fused, not {args.method}")
    frames = [read_frame(path) for path in args.frames]
    options = {"hfov_deg": args.hfov}
    if args.method in ("paper", "fused"):
        options["template"] = args.template
    if args.method in ("free-space", "fused"):
        options["camera"] = args.camera
        options["lidar_cm"] = args.lidar_cm
    decision = analyze(*frames, detector=args.detector, method=args.method, **options)
    if args.annotate:
        write_annotation(args.annotate, frames[2], decision)
    if args.json:
        print(decision.to_json(points=args.points))
    else:
        for note in decision.notes:
            print(f"note: {note}", file=sys.stderr)
        if decision.side == "none":
            print(f"side: none ({decision.reason})")
        else:
            x, y = decision.target_px
            print(f"side: {decision.side}")
            if decision.lateral_offset_m is not None:
                print(f"lateral offset: {decision.lateral_offset_m:+.2f} m (positive = left)")
            print(f"bearing: {decision.bearing_deg:+.1f} deg (positive = left)")
            print(f"target: ({x:.0f}, {y:.0f}) px")
            print(f"confidence: {decision.confidence:.2f}")
            print(f"reason: {decision.reason}")
        c = decision.counts()
        print(f"points: {c['obstacle']} obstacle, {c['free']} free, {c['unknown']} unknown; "
              f"decision {decision.timings_ms.get('after_frame3', 0):.0f} ms after frame 3 "
              f"({decision.method}, {decision.detector})")
        if args.annotate:
            print(f"annotated: {args.annotate}")
    return 0
