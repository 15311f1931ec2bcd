"""``python -m hilrig.world``: list the scenario catalogue, render a scenario's frames.

    python -m hilrig.world list
    python -m hilrig.world render side-1-left-d60 --distance 150 --out frame.png [--all]
    python -m hilrig.world render my_case.json --distance 150 135 120 --out approach.png
    python -m hilrig.world render frontal-1 --pose 3.5 0 1 5 --out view.png
    python -m hilrig.world render frontal-1 --distance 150 135 120 --seed 3 --degraded --out real.png
    python -m hilrig.world timing [SCENARIO] [--frames 60]
    python -m hilrig.world write-catalogue

Errors a user can cause (a bad scenario file, a distance the LIDAR never reads) print one line
and exit with status 1.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import cv2
import numpy as np

EXIT_FAILURE = 1


def _depth_picture(depth: np.ndarray, max_m: float = 10.0) -> np.ndarray:
    """Depth as a colour picture: near is warm, far is cool, 0..max_m metres."""
    scaled = np.clip(depth / max_m, 0, 1)
    grey = (255 * (1.0 - scaled)).astype(np.uint8)
    return cv2.applyColorMap(grey, cv2.COLORMAP_TURBO)


def _label_picture(labels: np.ndarray, image: np.ndarray) -> np.ndarray:
    """Labels over a dimmed image: room grey, each box its own colour."""
    palette = np.array([[60, 60, 230], [60, 200, 60], [230, 120, 40], [40, 200, 230], [200, 60, 200],
                        [230, 230, 60], [120, 60, 160], [60, 160, 160]], np.uint8)
    out = (image.astype(np.float32) * 0.35).astype(np.uint8)
    boxes = labels >= 0
    out[boxes] = palette[labels[boxes] % len(palette)]
    return out


def _write(path: pathlib.Path, image: np.ndarray):
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise ValueError(f"--out: cannot write {path} (use a .png or .jpg name)")


ROLE_COLOURS = {"frontal": (40, 40, 220), "side": (220, 120, 40), "fixed": (60, 60, 160), "other": (120, 120, 120)}


def plan_picture(scenario, frames=(), px_per_m: int = 60) -> np.ndarray:
    """Top view of a scenario: the room, the boxes by role, the start, the goal line, the lanes
    of ``free_sides`` (green free, red blocked) and the positions of ``frames``. x points right."""
    from .scenario import LANE_MARGIN_M, LANE_WIDTH_M

    world = scenario.world
    length, width, _ = world.room.size
    margin = 20
    img = np.full((int(width * px_per_m) + 2 * margin, int(length * px_per_m) + 2 * margin, 3), 255, np.uint8)

    def to_px(x, y):
        return int(round(margin + x * px_per_m)), int(round(margin + (width / 2 - y) * px_per_m))

    cv2.rectangle(img, to_px(0, width / 2), to_px(length, -width / 2), (0, 0, 0), 2)
    xmin, xmax, ymin, ymax = scenario.frontal_box.footprint()
    for side, (y0, y1) in (("left", (ymax, ymax + LANE_WIDTH_M)), ("right", (ymin - LANE_WIDTH_M, ymin))):
        colour = (150, 230, 150) if side in scenario.free_sides else (150, 150, 240)
        cv2.rectangle(img, to_px(xmin - LANE_MARGIN_M, y1), to_px(xmax + LANE_MARGIN_M, y0), colour, -1)
        if side == scenario.preferred_side:
            cv2.putText(img, "preferred", to_px(xmin - LANE_MARGIN_M + 0.05, (y0 + y1) / 2 - 0.05),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    for box, role in zip(world.boxes, scenario.roles):
        corners = np.array([to_px(x, y) for x, y, z in box.corners()[::2]], np.int32)
        hull = cv2.convexHull(corners)
        cv2.fillConvexPoly(img, hull, ROLE_COLOURS.get(role, (120, 120, 120)))
    sx, sy = to_px(scenario.start.x, scenario.start.y)
    cv2.circle(img, (sx, sy), 6, (0, 0, 0), -1)
    gx, _ = to_px(scenario.goal, 0)
    cv2.line(img, (gx, margin), (gx, img.shape[0] - margin), (0, 160, 0), 2)
    for f in frames:
        cv2.circle(img, to_px(f.pose.x, f.pose.y), 4, (200, 0, 200), -1)
    cv2.putText(img, scenario.name, (margin + 5, margin + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1)
    return img


def cmd_list(args) -> int:
    from .scenario import catalogue

    cat = catalogue()
    width = max(len(n) for n in cat) if cat else 10
    for name, s in cat.items():
        sides = ["+".join(o.free_sides) or "none" for o in s.obstacles]
        preferred = [o.preferred_side or "either" for o in s.obstacles]
        print(f"{name:<{width}}  free: {' / '.join(sides):<10}  preferred: {' / '.join(preferred):<6}  {s.description}")
    return 0


def cmd_render(args) -> int:
    from .geometry import Camera, Pose
    from .renderer import lidar_distance, render
    from .scenario import approach_frames, load_scenario

    scenario = load_scenario(args.scenario)
    camera = Camera.degraded() if args.degraded else Camera()
    if args.pose is not None:
        pose = Pose(*args.pose)
        frame = render(scenario.world, pose, camera, light=args.light, noise_sigma=args.noise)
        frames = [frame]
        print(f"pose {pose}: lidar {lidar_distance(scenario.world, pose) * 100:.1f} cm")
    else:
        rng = np.random.default_rng(args.seed) if args.seed is not None else None
        frames = approach_frames(scenario, args.distance, rng=rng, degraded=args.degraded)
        for d, f in zip(args.distance, frames):
            p = f.pose
            print(f"{d:g} cm: pose x={p.x:.3f} y={p.y:.3f} z={p.z:.3f} yaw={p.yaw_deg:.2f} "
                  f"pitch={p.pitch_deg:.2f} roll={p.roll_deg:.2f}, lidar {f.lidar_m * 100:.2f} cm")
    out = pathlib.Path(args.out)
    if args.plan:
        _write(pathlib.Path(args.plan), plan_picture(scenario, frames))
        print(f"wrote {args.plan}")
    image = np.vstack([f.image for f in frames]) if len(frames) > 1 else frames[0].image
    _write(out, image)
    written = [out]
    if args.all:
        depth = np.vstack([_depth_picture(f.depth) for f in frames])
        labels = np.vstack([_label_picture(f.labels, f.image) for f in frames])
        for suffix, pic in (("depth", depth), ("labels", labels)):
            path = out.with_name(f"{out.stem}_{suffix}{out.suffix}")
            _write(path, pic)
            written.append(path)
        np.savez_compressed(out.with_suffix(".npz"), image=np.stack([f.image for f in frames]),
                            depth=np.stack([f.depth for f in frames]), labels=np.stack([f.labels for f in frames]))
        written.append(out.with_suffix(".npz"))
    print("wrote " + ", ".join(map(str, written)))
    return 0


def cmd_timing(args) -> int:
    """Median wall-clock and CPU time of the OpenGL render(), of the ray caster it replaced
    (raycast()), and of lidar_distance(), on a catalogue scene, in one run."""
    import os
    import time

    from .flaws import Motion
    from .geometry import Camera, Pose
    from .glrender import renderer
    from .renderer import lidar_distance, raycast, render
    from .scenario import load_scenario

    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    if args.frames < 1:
        raise ValueError(f"--frames: expected at least 1, got {args.frames}")
    scenario = load_scenario(args.scenario)
    world = scenario.world
    pose = Pose(scenario.frontal_box.footprint()[0] - 1.5, scenario.start.y, scenario.start.z)
    render(world, pose)  # the GL context, meshes and textures, once, as a simulator does at start-up
    raycast(world, pose)  # the ray caster's texture atlas
    rng = np.random.default_rng(0)
    degraded = Camera.degraded()
    moving = Motion(vx=0.3, pitch_rate_deg_s=5.0)
    cases = (
        ("GL, simulated drone (trilinear, no truth)", lambda: render(world, pose, anisotropy=1.0, truth=False)),
        ("GL, simulated drone --no-msaa", lambda: render(world, pose, anisotropy=1.0, msaa=False, truth=False)),
        ("GL, full (16x aniso, depth, labels)", lambda: render(world, pose)),
        ("GL, light 0.8 + noise 2.0", lambda: render(world, pose, light=0.8, noise_sigma=2.0, rng=rng)),
        ("GL, degraded camera, flying", lambda: render(world, pose, degraded, motion=moving, rng=rng)),
        ("ray caster (old), no noise", lambda: raycast(world, pose)),
        ("ray caster (old), light 0.8 + noise 2.0", lambda: raycast(world, pose, light=0.8, noise_sigma=2.0, rng=rng)),
    )
    rows = []
    for label, fn in cases:
        wall, cpu = [], []
        for _ in range(args.frames):
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall.append(time.perf_counter() - w0)
            # GL work happens in the renderer process: its CPU (llvmpipe's threads too) counts here
            extra = renderer().last_timings.get("cpu", 0.0) if label.startswith("GL") else 0.0
            cpu.append(time.process_time() - c0 + extra)
        rows.append((label, 1e3 * float(np.median(wall)), 1e3 * float(np.min(wall)), 1e3 * float(np.median(cpu))))
    n = 200
    w0 = time.perf_counter()
    for _ in range(n):
        lidar_distance(world, pose)
    lidar_us = 1e6 * (time.perf_counter() - w0) / n
    print(f"scenario {scenario.name}, pose {pose}, {args.frames} frames, OpenGL {renderer().info.get('renderer')}, "
          f"OpenCV threads {cv2.getNumThreads()}, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs "
          f"(CPU: this process's threads, plus the renderer process's for GL)")
    for label, med, best, cpu in rows:
        print(f"{label:<42} median {med:6.1f} ms ({1000 / med:5.1f} fps)  best {best:6.1f} ms  "
              f"CPU median {cpu:6.1f} ms")
    print(f"{'lidar_distance':<42} {lidar_us:6.0f} us a call")
    return 0


def cmd_write_catalogue(args) -> int:
    from .paper_cases import write_catalogue

    paths = write_catalogue(pathlib.Path(args.dir)) if args.dir else write_catalogue()
    print(f"wrote {len(paths)} scenarios into {paths[0].parent}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m hilrig.world",
                                     description="Rendered scenes of the test rig: scenarios and frames.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("list", help="list the scenario catalogue")
    p.set_defaults(func=cmd_list)
    p = sub.add_parser("render", help="render a scenario's frames at LIDAR distances, or from a pose")
    p.add_argument("scenario", help="catalogue name (see list) or a scenario JSON file")
    p.add_argument("--distance", type=float, nargs="+", default=[150.0], metavar="CM",
                   help="LIDAR reading(s) in cm at which to render (default 150)")
    p.add_argument("--pose", type=float, nargs="+", metavar="V",
                   help="render from X Y Z [YAW [PITCH [ROLL]]] instead (m, degrees)")
    p.add_argument("--seed", type=int, help="randomise the approach (pose, light, noise) with this seed")
    p.add_argument("--degraded", action="store_true",
                   help="with the AR.Drone 2.0 camera's flaws (distortion, vignetting, motion blur, rolling "
                        "shutter, auto-exposure, sensor noise; docs/scenarios.md)")
    p.add_argument("--light", type=float, default=1.0, help="light factor with --pose (default 1.0)")
    p.add_argument("--noise", type=float, default=0.0, help="noise sigma, grey levels, with --pose")
    p.add_argument("--out", default="frame.png", help="picture to write (frames stacked vertically)")
    p.add_argument("--plan", metavar="PNG", help="also write a top view of the scenario and the frames")
    p.add_argument("--all", action="store_true",
                   help="also write OUT_depth.png, OUT_labels.png and OUT.npz (image, depth, labels)")
    p.set_defaults(func=cmd_render)
    p = sub.add_parser("timing", help="measure render() (OpenGL) against raycast() (the old renderer), and "
                                      "lidar_distance()")
    p.add_argument("scenario", nargs="?", default="side-1-left-d60")
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--threads", type=int, help="OpenCV threads for the measurement (default: OpenCV's)")
    p.set_defaults(func=cmd_timing)
    p = sub.add_parser("write-catalogue", help="regenerate the paper's scenario files")
    p.add_argument("--dir", help="directory (default hil_tests/scenarios)")
    p.set_defaults(func=cmd_write_catalogue)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    if getattr(args, "pose", None) is not None and not 3 <= len(args.pose) <= 6:
        parser.error("--pose takes 3 to 6 numbers: X Y Z [YAW [PITCH [ROLL]]]")
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("hilrig.world: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError) as exc:
        print(f"hilrig.world {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
