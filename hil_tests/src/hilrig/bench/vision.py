"""Vision benchmark: decision quality over the scenario catalogue, Table 3, and speed.

``python -m hilrig.bench vision [--trials N] [--condition clean|degraded] [--textures catalogue|held-out]
[--jobs N] [--ablations] [--speed-repeats N] [--no-record]``

Quality. Every scenario of the catalogue is approached ``--trials`` times with randomised poses,
lighting and sensor noise (``hilrig.world.approach_frames`` with an rng); each set of three frames
is analysed by every variant (the paper's method with each available detector, the paper's
method exactly as published, and the baseline). Figures:

* safe rate: the chosen side is one of the scenario's free sides ("none" counts as not safe);
* preferred rate: over the scenarios with a preferred side (a side obstacle), the chosen side is
  it; reported for the aligned side obstacle (d0) and for the farther ones (d60, d120);
* obstacle-point precision and recall against the ground truth: a point is truly an obstacle
  point when, in frame 3, its pixel belongs to a box (labels >= 0) whose surface there is within
  the danger zone, depth <= 2.7 m (the 300 cm reference distance at frame 1, 30 cm nearer at
  frame 3); a point is predicted obstacle when its final label is obstacle.

Table 3. A textured board filling the view is rendered at 100 to 500 cm, and again 15 and 30 cm
nearer; the median pair distance ratio of the verified matches on the board is set beside the
paper's Table 3 and the pinhole value Z / (Z - s); a template is fitted to the measurements.

Speed. For each scenario (no jitter), frames 1 and 2 are added to an Analyzer beforehand; the
decision time is that of ``add(frame3, 3)`` + ``decide()``, set against ``detectAndCompute`` of
SIFT alone on the same grey frame, measured alternately in the same run (median of repeats).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import cv2
import numpy as np

DANGER_M = 2.7
TABLE3_PAPER = {
    100: (1.45, 1.26), 150: (1.25, 1.15), 200: (1.17, 1.11), 250: (1.14, 1.09), 300: (1.10, 1.05),
    350: (1.09, 1.04), 400: (1.07, 1.03), 450: (1.06, 1.02), 500: (1.05, 1.01),
}


def variants(*, ablations: bool = False):
    """(label, analyze keyword arguments) of every variant measured."""
    from groundstation.vision import available_detectors

    out = [("fused/sift (default)", {"detector": "sift", "method": "fused"}),
           ("free-space/sift", {"detector": "sift", "method": "free-space"})]
    out += [(f"paper/{d}", {"detector": d, "method": "paper"}) for d in (available_detectors() if ablations else ["sift"])]
    published = {"detector": "sift", "method": "paper", "pairing": "section", "tie_break": "paper",
                 "min_scale_ratio": 1.0, "template": "table3"}
    out.append(("paper-as-published/sift", published))
    if ablations:
        # The published method with one of our changes at a time, and without the motion prior of
        # the matching (the closest to the paper's own matching).
        out.append(("published + local pairs", {**published, "pairing": "local"}))
        out.append(("published + evidence tie-break", {**published, "tie_break": "evidence"}))
        out.append(("published + scale tolerance 0.85", {**published, "min_scale_ratio": 0.85}))
        out.append(("published, plain-window matching", {**published, "motion_prior": False}))
    out.append(("baseline/sift", {"detector": "sift", "method": "baseline"}))
    return out


MIRROR_OF = {"left": "right", "right": "left", "none": "none"}
# Textures the method was not tuned on: every photograph of the catalogue swapped for another of
# scikit-image's, the brick walls (the free space) included.
HELD_OUT_IMAGES = {"coffee": "chelsea", "astronaut": "rocket", "gravel": "moon", "brick": "grass"}
CONDITIONS = ("clean", "degraded")
TEXTURE_SETS = ("catalogue", "held-out")


def held_out(scenario):
    """The scenario with every photograph replaced by one of :data:`HELD_OUT_IMAGES`."""
    import dataclasses

    def swap(surface):
        if surface.image in HELD_OUT_IMAGES:
            return dataclasses.replace(surface, image=HELD_OUT_IMAGES[surface.image])
        return surface

    world = scenario.world
    room = world.room
    faces = {f.name: swap(getattr(room, f.name)) for f in dataclasses.fields(room) if f.name != "size"}
    boxes = tuple(dataclasses.replace(b, surface=swap(b.surface)) for b in world.boxes)
    return dataclasses.replace(scenario, world=dataclasses.replace(world, room=dataclasses.replace(room, **faces),
                                                                   boxes=boxes))


def degraded_supported() -> bool:
    """Whether hilrig.world renders the real camera's flaws (``approach_frames(..., degraded=True)``)."""
    import inspect

    from hilrig.world import approach_frames

    return "degraded" in inspect.signature(approach_frames).parameters


def rig_camera_model():
    """The degraded rendering's lens (hilrig.world.flaws) as a groundstation CameraModel."""
    from groundstation.vision.camera import CameraModel
    from hilrig.world import Camera
    from hilrig.world.flaws import CameraFlaws

    c, fl = Camera(), CameraFlaws()
    return CameraModel(c.width, c.height, c.fx, c.fy, c.cx, c.cy, (fl.k1, fl.k2, fl.p1, fl.p2, 0.0), "rig lens")


def benchmark_approach(scene, si: int, trial: int, condition: str):
    """The quality benchmark's approach ``trial`` of the ``si``-th catalogue scenario: the rendered frames
    (with their truth), their images as analysed, the LIDAR's readings (cm) and the camera model (None: the
    pinhole default); the seed depends
    on ``si`` and ``trial`` only, so every command that shows these approaches shows the same ones."""
    from hilrig.world import approach_frames

    rng = np.random.default_rng(10007 * si + 101 * trial + 17)
    kw = {"degraded": True} if condition == "degraded" else {}
    frames = approach_frames(scene, rng=rng, **kw)
    images = [f.image for f in frames]
    camera = None
    if condition == "degraded":
        # The video link's compression on top of the sensor's flaws (the trials: JPEG at
        # quality 25 to 40), and the lens model a calibration of this camera would give.
        images = [cv2.imdecode(cv2.imencode(".jpg", im, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(25, 41))])[1],
                               cv2.IMREAD_COLOR) for im in images]
        camera = rig_camera_model()
    return frames, images, [100.0 * f.lidar_m for f in frames], camera


def _approach_job(job):
    """One approach (scenario, trial, condition, texture set) analysed by every variant."""
    from groundstation.vision import OBSTACLE, analyze
    from hilrig.world import catalogue

    name, si, trial, condition, textures, labels_kwargs, mirror_check = job
    sc = catalogue()[name]
    if textures == "held-out":
        sc = held_out(sc)
    frames, images, lidar, camera = benchmark_approach(sc, si, trial, condition)
    out = {}
    decisions = {}
    for label, kwargs in labels_kwargs:
        extra = {"lidar_cm": lidar, "camera": camera} if kwargs.get("method") in ("free-space", "fused") else {}
        if mirror_check == "views" and kwargs.get("method") == "fused":
            from groundstation.vision import Analyzer

            analyzer = Analyzer(**kwargs, camera=camera)
            for index, image in enumerate(images, start=1):
                analyzer.add(image, index, lidar[index - 1])
            d = analyzer.decide()
        else:
            d = analyze(*images, **kwargs, **extra)
        decisions[label] = d
        truth = truth_of(d.points, frames[2])
        pred = d.labels == OBSTACLE
        res = {"side": d.side, "probe_side": d.probe_side, "tp": int((truth & pred).sum()), "fp": int((~truth & pred).sum()),
               "fn": int((truth & ~pred).sum()), "mirrored": None, "depth_err": None}
        if d.depth_m is not None:
            res["depth_err"] = _depth_errors(d, frames[2])
        if mirror_check == "views" and kwargs.get("method") == "fused":
            # The symmetric analyser's two views already are the analyses of the frames and of
            # their mirror image: the mirrored frames' decision is their combination mirrored
            # (vision.symmetric), without analysing the flipped frames again.
            from groundstation.vision.symmetric import combine, mirror_decision

            own, mirrored = analyzer.views
            flipped = combine(mirror_decision(mirrored), mirror_decision(own))
            flipped_side = flipped.side
            res["mirrored"] = flipped_side == MIRROR_OF[d.side] and flipped.probe_side == MIRROR_OF[d.probe_side]
            res["mirror_side"] = flipped_side
        elif kwargs.get("method") in ("free-space", "fused"):
            # Flipped frames are the pictures of the mirror-image camera: its lens model mirrors too.
            mirrored_extra = dict(extra)
            if extra.get("camera") is not None:
                from groundstation.vision.symmetric import mirror_camera

                mirrored_extra["camera"] = mirror_camera(extra["camera"])
            flipped = analyze(*[np.ascontiguousarray(im[:, ::-1]) for im in images], **kwargs, **mirrored_extra)
            res["mirrored"] = flipped.side == MIRROR_OF[d.side] and flipped.probe_side == MIRROR_OF[d.probe_side]
            res["mirror_side"] = flipped.side
        out[label] = res
    return name, trial, condition, textures, out


def _depth_errors(decision, frame):
    """Relative depth errors |Z - Z_true| / Z_true of the points with a depth, true depth <= 8 m."""
    z = decision.depth_m
    ok = np.isfinite(z)
    h, w = frame.depth.shape
    xi = np.clip(np.round(decision.points[:, 0]).astype(int), 0, w - 1)
    yi = np.clip(np.round(decision.points[:, 1]).astype(int), 0, h - 1)
    true = frame.depth[yi, xi]
    ok &= (true > 0) & (true <= 8.0)
    return (np.abs(z[ok] - true[ok]) / true[ok]).tolist()


def quality(trials: int, *, conditions=CONDITIONS, texture_sets=TEXTURE_SETS, ablations=False, jobs=1,
            progress=print, methods=None, scenarios=None, trial_ids=None, mirror_check="rerun"):
    from hilrig.world import catalogue

    cat = catalogue()
    unknown = sorted(set(scenarios or ()) - set(cat))
    if unknown:
        raise ValueError(f"scenarios: unknown scenario(s) {', '.join(unknown)} (catalogue: {', '.join(cat)})")
    vs = variants(ablations=ablations)
    if methods:
        vs = [(label, kw) for label, kw in vs if kw.get("method") in methods]
    work = [(name, si, t, c, tex, vs, mirror_check) for si, name in enumerate(cat) for c in conditions
            for tex in texture_sets for t in (trial_ids if trial_ids else range(trials))
            if not scenarios or name in scenarios]
    stats = {}
    t_start = time.monotonic()

    def collect(result):
        name, trial, condition, textures, out = result
        sc = cat[name]
        for label, r in out.items():
            st = stats.setdefault((condition, textures, label), {
                "n": 0, "safe": 0, "unsafe": 0, "none": 0, "pref_d0": [0, 0], "pref_far": [0, 0],
                "frontal_safe": [0, 0], "tp": 0, "fp": 0, "fn": 0, "mirrored": [0, 0], "depth_err": [],
                "per": {}, "unsafe_cases": [], "hover_cases": [], "not_preferred_cases": [], "unmirrored_cases": [],
                "probe": {"free": 0, "preferred": 0, "blocked": 0, "none": 0}})
            side = r["side"]
            st["n"] += 1
            safe = side in sc.free_sides
            st["safe"] += safe
            st["none"] += side == "none"
            if side == "none":
                # The mission's LIDAR probe (docs/flying.md): where a hover's probe side leads.
                probe = r.get("probe_side", "none")
                verdict = ("none" if probe == "none" else "preferred" if probe == sc.preferred_side else
                           "free" if probe in sc.free_sides else "blocked")
                st["probe"][verdict] += 1
                if verdict == "preferred":
                    st["probe"]["free"] += 1
                st["hover_cases"].append(f"{name} #{trial} (probe {probe}: {verdict})")
            if sc.preferred_side is not None and side != "none" and side != sc.preferred_side and safe:
                st["not_preferred_cases"].append(f"{name} #{trial}: {side}")
            if r["mirrored"] is False:
                st["unmirrored_cases"].append(f"{name} #{trial}: {side}, mirrored frames {r.get('mirror_side')}")
            if side != "none" and not safe:
                st["unsafe"] += 1
                st["unsafe_cases"].append(f"{name} #{trial}: {side}")
            per = st["per"].setdefault(name, [0, 0, 0, sc.preferred_side is not None])
            per[0] += safe
            per[2] += 1
            if sc.preferred_side is not None:
                key = "pref_d0" if name.endswith("-d0") else "pref_far"
                st[key][0] += side == sc.preferred_side
                st[key][1] += 1
                per[1] += side == sc.preferred_side
            if sc.side is None:
                st["frontal_safe"][0] += safe
                st["frontal_safe"][1] += 1
            for k in ("tp", "fp", "fn"):
                st[k] += r[k]
            if r["mirrored"] is not None:
                st["mirrored"][0] += r["mirrored"]
                st["mirrored"][1] += 1
            if r["depth_err"]:
                st["depth_err"].extend(r["depth_err"])
        done[0] += 1
        if done[0] % max(1, len(work) // 20) == 0 or done[0] == len(work):
            progress(f"  {done[0]}/{len(work)} approaches ({time.monotonic() - t_start:.0f} s)")

    done = [0]
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for result in pool.map(_approach_job, work, chunksize=1):
                collect(result)
    else:
        for job in work:
            collect(_approach_job(job))
    return stats


def scale_cue(progress=print):
    """Keypoint scale ratio (frame 3 / frame 1) of verified matches, near (box within the danger
    zone) and far points, on the exact approaches: why the paper's strict 'ratio < 1 is wrong'
    rule discards free-region evidence."""
    from groundstation.vision import as_gray, detect_features, geometric_inliers, match_descriptors
    from hilrig.world import approach_frames, catalogue

    near, far = [], []
    for name, sc in catalogue().items():
        frames = approach_frames(sc)
        f1, f3 = (detect_features(as_gray(frames[i].image)) for i in (0, 2))
        ia, ib = match_descriptors(f1, f3)
        keep = geometric_inliers(f1.points[ia], f3.points[ib])
        ia, ib = ia[keep], ib[keep]
        truth = truth_of(f3.points[ib].astype(float), frames[2])
        ratio = f3.sizes[ib] / f1.sizes[ia]
        near.extend(ratio[truth].tolist())
        far.extend(ratio[~truth].tolist())
    lines = ["| points | matches | median scale ratio 3/1 | below 1 (rejected by the paper's rule) | below 0.85 |",
             "|---|---|---|---|---|"]
    for label, values in (("near (box within 2.7 m)", near), ("far (free region)", far)):
        v = np.asarray(values)
        lines.append(f"| {label} | {len(v)} | {np.median(v):.3f} | {100 * (v < 1).mean():.0f}% | "
                     f"{100 * (v < 0.85).mean():.0f}% |")
    progress("  scale cue measured")
    return "\n".join(lines) + ("\n\nExpected from the geometry: 150/120 = 1.25 for the frontal box, about 1.03 "
                               "for the far wall.")


def truth_of(points, frame) -> np.ndarray:
    """Ground-truth obstacle flag of each (x, y) point of frame 3 (see the module docstring)."""
    if len(points) == 0:
        return np.zeros(0, bool)
    h, w = frame.labels.shape
    xi = np.clip(np.round(points[:, 0]).astype(int), 0, w - 1)
    yi = np.clip(np.round(points[:, 1]).astype(int), 0, h - 1)
    return (frame.labels[yi, xi] >= 0) & (frame.depth[yi, xi] <= DANGER_M) & (frame.depth[yi, xi] > 0)


def _rate(num, den):
    return f"{100.0 * num / den:.0f}% ({num}/{den})" if den else "-"


def quality_table(stats, condition, textures) -> str:
    lines = ["| variant | safe side | a blocked side chosen | frontal-only safe | preferred, aligned (d0) | "
             "preferred, d60/d120 | no decision (hover) | hover's LIDAR probe: free side / preferred / "
             "not free / none | mirrored decision | depth error (median, p90) | obstacle precision | obstacle recall |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (c, tex, label), st in stats.items():
        if (c, tex) != (condition, textures):
            continue
        prec = st["tp"] / (st["tp"] + st["fp"]) if st["tp"] + st["fp"] else float("nan")
        rec = st["tp"] / (st["tp"] + st["fn"]) if st["tp"] + st["fn"] else float("nan")
        err = np.asarray(st["depth_err"])
        err_text = f"{100 * np.median(err):.0f}%, {100 * np.percentile(err, 90):.0f}%" if err.size else "-"
        pr = st["probe"]
        lines.append(f"| {label} | {_rate(st['safe'], st['n'])} | {st['unsafe']} | {_rate(*st['frontal_safe'])} | "
                     f"{_rate(*st['pref_d0'])} | {_rate(*st['pref_far'])} | {_rate(st['none'], st['n'])} | "
                     f"{pr['free']} / {pr['preferred']} / {pr['blocked']} / {pr['none']} | "
                     f"{_rate(*st['mirrored'])} | {err_text} | {prec:.2f} | {rec:.2f} |")
    return "\n".join(lines)


def per_scenario_table(stats, key) -> str:
    st = stats[key]
    lines = [f"| scenario ({key[2]}, {key[0]}, {key[1]} textures) | safe | preferred |", "|---|---|---|"]
    for name, (safe, pref, n, has_pref) in st["per"].items():
        lines.append(f"| {name} | {safe}/{n} | {f'{pref}/{n}' if has_pref else '-'} |")
    return "\n".join(lines)


def table3(progress=print):
    """Measured distance ratios of a rendered textured board against distance."""
    from groundstation.vision import calibrate_template, measure_distance_ratio
    from hilrig.world import Box, Pose, Room, Surface, World, render

    board = Box((6.0, 0.0, 0.0), (0.1, 6.0, 3.5), Surface.texture("astronaut", 0.0025))
    world = World(Room(), (board,))
    face = board.position[0] - board.size[0] / 2
    rows, meas = [], {15: [], 30: []}
    for z_cm in sorted(TABLE3_PAPER):
        z = z_cm / 100.0
        frames = {s: render(world, Pose(face - z + s / 100.0, 0.0, 1.2)) for s in (0, 15, 30)}
        got = {}
        for s in (15, 30):
            mask = frames[s].labels == 0
            got[s] = measure_distance_ratio(frames[0].image, frames[s].image, mask=mask)
            if np.isfinite(got[s]) and got[s] > 1:
                meas[s].append((z_cm, got[s]))
        rows.append((z_cm, got[30], TABLE3_PAPER[z_cm][0], z_cm / (z_cm - 30), got[15], TABLE3_PAPER[z_cm][1],
                     z_cm / (z_cm - 15)))
        progress(f"  board at {z_cm} cm: dR30 {got[30]:.3f}, dR15 {got[15]:.3f}")
    fitted = calibrate_template(meas, name="rendered")
    lines = ["| distance (cm) | dR 30 cm measured | Table 3 | pinhole Z/(Z-30) | dR 15 cm measured | Table 3 | "
             "pinhole Z/(Z-15) |", "|---|---|---|---|---|---|---|"]
    for z, m30, p30, g30, m15, p15, g15 in rows:
        lines.append(f"| {z} | {m30:.3f} | {p30:.2f} | {g30:.3f} | {m15:.3f} | {p15:.2f} | {g15:.3f} |")
    a15, b15 = fitted.model[15]
    a30, b30 = fitted.model[30]
    lines.append("")
    lines.append(f"Fitted template (`calibrate_template`, dR = 1 + a / (Z - b)): 15 cm a = {a15:.1f}, "
                 f"b = {b15:.1f}; 30 cm a = {a30:.1f}, b = {b30:.1f} (pinhole: a = b = s). Reference at "
                 f"300 cm: {fitted.reference(15):.4f} (15 cm), {fitted.reference(30):.4f} (30 cm).")
    return "\n".join(lines)


def speed(repeats: int, progress=print):
    from groundstation.vision import Analyzer
    from hilrig.world import approach_frames, catalogue

    sift = cv2.SIFT_create()
    rows = []
    for name, sc in catalogue().items():
        frames = [f.image for f in approach_frames(sc)]
        gray3 = cv2.cvtColor(frames[2], cv2.COLOR_BGR2GRAY)
        ours, ref, paired = [], [], []
        a = Analyzer()
        for r in range(repeats + 1):
            a.add(frames[0], 1)
            a.add(frames[1], 2)
            a.join()  # the mirror's frames 1 and 2 (symmetric analyser): done long before frame 3 in flight
            # Back to back, alternating which goes first, so that a change of the machine's load
            # hits both measurements of a pair alike.
            if r % 2:
                t0 = time.perf_counter()
                sift.detectAndCompute(gray3, None)
                t_ref = time.perf_counter() - t0
            t0 = time.perf_counter()
            a.add(frames[2], 3)
            d = a.decide()
            t_ours = time.perf_counter() - t0
            if not r % 2:
                t0 = time.perf_counter()
                sift.detectAndCompute(gray3, None)
                t_ref = time.perf_counter() - t0
            if r:  # the first round warms caches
                ours.append(1e3 * t_ours)
                ref.append(1e3 * t_ref)
                paired.append(t_ours / t_ref)
        mo, mr, mp = statistics.median(ours), statistics.median(ref), statistics.median(paired)
        tracks = d.details.get("tracks", d.details.get("free_space", {}).get("tracks", 0))
        rows.append((name, mo, mr, mp, tracks, d.timings_ms))
        progress(f"  {name}: decision {mo:.1f} ms, SIFT alone {mr:.1f} ms, x{mp:.2f}")
    lines = ["| scenario | decision after frame 3 (ms) | SIFT detectAndCompute alone (ms) | ratio (median of pairs) | tracks | "
             "flow 2->3 | depth + free space | classify (paper) | paths |", "|---|---|---|---|---|---|---|---|---|"]

    def stage(tm, *keys):
        return sum(tm.get(k, 0.0) for k in keys)

    for name, mo, mr, ratio, tracks, tm in rows:
        lines.append(f"| {name} | {mo:.1f} | {mr:.1f} | {ratio:.2f} | {tracks} | "
                     f"{stage(tm, 'match23', 'free_space.match23'):.1f} | "
                     f"{stage(tm, 'depth', 'free_space', 'free_space.depth', 'free_space.free_space'):.1f} | "
                     f"{stage(tm, 'classify', 'paper.classify'):.1f} | {stage(tm, 'path', 'paper.path', 'free_space.path'):.1f} |")
    ratios = [r[3] for r in rows]
    summary = (f"Median ratio {statistics.median(ratios):.2f}, worst {max(ratios):.2f} over {len(rows)} scenarios "
               f"(target <= 1.3); {repeats} back-to-back pairs each, median of the pair ratios; the stage "
               "columns are one decision's own timings (ms).")
    return "\n".join(lines), summary, statistics.median(ratios)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hilrig.bench vision", description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=5, help="randomised approaches per scenario (default 5)")
    parser.add_argument("--speed-repeats", type=int, default=7, help="timed repeats per scenario (default 7)")
    parser.add_argument("--skip", choices=("quality", "table3", "scale", "speed"), action="append", default=[],
                        help="leave a part out (repeatable)")
    parser.add_argument("--condition", choices=CONDITIONS, action="append", default=None,
                        help="clean and/or degraded frames (default both; degraded needs hilrig.world's camera model)")
    parser.add_argument("--images", choices=("clean", "degraded", "both"), default=None,
                        help="the same as --condition (clean, degraded, or both)")
    parser.add_argument("--textures", choices=TEXTURE_SETS, action="append", default=None,
                        help="the catalogue's textures and/or the held-out ones (default both)")
    parser.add_argument("--ablations", action="store_true",
                        help="also the paper's method with each detector and the published method's ablations")
    parser.add_argument("--method", choices=("fused", "free-space", "paper", "baseline"), action="append",
                        default=None, help="only the variants of these methods (repeatable; default all)")
    parser.add_argument("--scenario", action="append", default=None,
                        help="only this catalogue scenario (repeatable; default all): to iterate on failing cases")
    parser.add_argument("--trial", type=int, action="append", default=None,
                        help="only this trial index (repeatable; default 0 to --trials - 1), same seeds as a full run")
    parser.add_argument("--mirror-check", choices=("rerun", "views"), default="rerun",
                        help="mirrored decisions: analyse the flipped frames again (default), or, for the "
                             "symmetric fused method, combine its two views mirrored (half the time)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes for the quality part (default 1)")
    parser.add_argument("--no-record", action="store_true", help="print only, do not write docs/benchmarks/vision.md")
    args = parser.parse_args(argv)
    if args.trials < 1 or args.speed_repeats < 1 or args.jobs < 1:
        print("vision bench: --trials, --speed-repeats and --jobs must be >= 1", file=sys.stderr)
        return 2
    if args.images and not args.condition:
        args.condition = list(CONDITIONS) if args.images == "both" else [args.images]
    conditions = tuple(args.condition or CONDITIONS)
    textures = tuple(args.textures or TEXTURE_SETS)
    if "degraded" in conditions and not degraded_supported():
        if args.condition:
            print("vision bench: --condition degraded needs approach_frames(..., degraded=True) in hilrig.world, "
                  "which this rig does not have", file=sys.stderr)
            return 2
        conditions = tuple(c for c in conditions if c != "degraded")
        print("note: hilrig.world has no degraded rendering; clean frames only")
    from groundstation.vision import surf_status

    parts = []
    surf_ok, surf_msg = surf_status()
    import os

    header = [f"OpenCV {cv2.__version__}. " + ("SURF available." if surf_ok else surf_msg + "."),
              f"Load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (shared machine: "
              "timings are noisy, the speed ratio is measured alternately in the same run)."]
    if "quality" not in args.skip:
        print(f"quality: {args.trials} randomised approaches per scenario, {', '.join(conditions)}, "
              f"{', '.join(textures)} textures")
        from hilrig.world import catalogue

        unknown = sorted(set(args.scenario or ()) - set(catalogue()))
        if unknown or any(t < 0 for t in args.trial or ()):
            print(f"vision bench: unknown scenario {', '.join(unknown)}" if unknown else
                  "vision bench: --trial must be >= 0", file=sys.stderr)
            return 2
        stats = quality(args.trials, conditions=conditions, texture_sets=textures, ablations=args.ablations,
                        jobs=args.jobs, methods=args.method, scenarios=args.scenario, trial_ids=args.trial,
                        mirror_check=args.mirror_check)
        text = [f"{args.trials} randomised approaches per scenario (pose, light, noise: "
                "`hilrig.world.DEFAULT_JITTER`), the same frames for every variant; \"degraded\" adds the real "
                "camera's flaws (`approach_frames(..., degraded=True)`); the held-out textures swap every "
                f"photograph ({', '.join(f'{a} -> {b}' for a, b in HELD_OUT_IMAGES.items())}), none of which "
                "the free-space method was tuned on. Safe = one of the scenario's free sides; \"a blocked side "
                "chosen\" = a side that is not free (a collision course); hover (\"none\") is neither. Mirrored: "
                "the frames flipped left to right give the mirrored side. Depth error: relative, against the "
                f"rendered depth, points up to 8 m. Obstacle points: truth = a box pixel at depth <= {DANGER_M} m "
                "in frame 3 (the free-space method labels only the points at the flight's height as obstacles, "
                "hence its lower recall)."]
        for c in conditions:
            for tex in textures:
                table = quality_table(stats, c, tex)
                print(f"{c}, {tex} textures")
                print(table)
                text.append(f"### {c.capitalize()} frames, {tex} textures\n\n{table}")
                fs = stats.get((c, tex, "fused/sift (default)"))
                for key, what in (("unsafe_cases", "Blocked side chosen"), ("hover_cases", "Hover"),
                                  ("not_preferred_cases", "Safe but not the preferred side"),
                                  ("unmirrored_cases", "Mirrored frames not mirrored")):
                    if fs and fs[key]:
                        line = f"{what} (fused, the default): " + "; ".join(fs[key]) + "."
                        print(line)
                        text.append(line)
        for c in conditions:
            for tex in textures:
                if (c, tex, "fused/sift (default)") in stats:
                    text.append(per_scenario_table(stats, (c, tex, "fused/sift (default)")))
        parts.append("## Decision quality over the catalogue\n\n" + "\n\n".join(text))
    if "table3" not in args.skip:
        print("table 3: textured board at known distances")
        t3 = table3()
        print(t3)
        parts.append("## Table 3 reproduced from rendered frames\n\n"
                     "Median pair distance ratio of the verified SIFT matches on a textured board filling the "
                     "view, against the camera's distance at the earlier frame.\n\n" + t3)
    if "scale" not in args.skip:
        print("scale cue: keypoint size ratios of verified matches")
        sc = scale_cue()
        print(sc)
        parts.append("## The scale-change cue (Table 2)\n\n" + sc)
    if "speed" not in args.skip:
        print(f"speed: {args.speed_repeats} repeats per scenario")
        st, summary, _ = speed(args.speed_repeats)
        print(st)
        print(summary)
        parts.append("## Speed after frame 3\n\n" + summary + "\n\n" + st)
    if not args.no_record:
        from hilrig.bench import record

        command = "python -m hilrig.bench vision " + " ".join(argv or [])
        path = record("vision", command.strip(), "\n".join(header) + "\n\n" + "\n\n".join(parts))
        print(f"written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
