"""Vision benchmark: decision quality over the scenario catalogue, Table 3, and speed.

``python -m hilrig.bench vision [--trials N] [--speed-repeats N] [--images clean|degraded|both] [--no-record]``

Quality. Every scenario of the catalogue is approached ``--trials`` times with randomised poses,
lighting and sensor noise (``hilrig.world.approach_frames`` with an rng); each set of three frames
is analysed by every variant (the paper's method with each available detector, the paper's
method exactly as published, and the baseline). ``--images`` chooses the pictures: clean renders,
degraded ones (``approach_frames(..., degraded=True)``: the AR.Drone 2.0 camera's lens distortion,
vignetting, motion blur, rolling shutter, auto-exposure and sensor noise; docs/simulator.md), or
both, one table each (default). Figures:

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


def variants():
    """(label, analyze keyword arguments) of every variant measured."""
    from groundstation.vision import available_detectors

    out = [(f"paper/{d}", {"detector": d}) for d in available_detectors()]
    out.append(("paper-as-published/sift", {"detector": "sift", "pairing": "section",
                                            "tie_break": "paper", "min_scale_ratio": 1.0,
                                            "template": "table3"}))
    # Ablations: the published method with one of our changes at a time, and without the motion
    # prior of the matching (the closest to the paper's own matching).
    published = {"detector": "sift", "pairing": "section", "tie_break": "paper", "min_scale_ratio": 1.0,
                 "template": "table3"}
    out.append(("published + local pairs", {**published, "pairing": "local"}))
    out.append(("published + evidence tie-break", {**published, "tie_break": "evidence"}))
    out.append(("published + scale tolerance 0.85", {**published, "min_scale_ratio": 0.85}))
    out.append(("published, plain-window matching", {**published, "motion_prior": False}))
    out.append(("baseline/sift", {"detector": "sift", "method": "baseline"}))
    return out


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


def quality(trials: int, progress=print, degraded: bool = False):
    from groundstation.vision import OBSTACLE, analyze
    from hilrig.world import approach_frames, catalogue

    cat = catalogue()
    vs = variants()
    stats = {label: {"n": 0, "safe": 0, "none": 0, "pref_d0": [0, 0], "pref_far": [0, 0],
                     "frontal_safe": [0, 0], "tp": 0, "fp": 0, "fn": 0, "per": {}} for label, _ in vs}
    t_start = time.monotonic()
    for si, (name, sc) in enumerate(cat.items()):
        for trial in range(trials):
            rng = np.random.default_rng(10007 * si + trial)
            frames = approach_frames(sc, rng=rng, degraded=degraded)
            for label, kw in vs:
                d = analyze(*[f.image for f in frames], **kw)
                st = stats[label]
                st["n"] += 1
                safe = d.side in sc.free_sides
                st["safe"] += safe
                st["none"] += d.side == "none"
                per = st["per"].setdefault(name, [0, 0, 0, sc.preferred_side is not None])
                per[0] += safe
                per[2] += 1
                if sc.preferred_side is not None:
                    key = "pref_d0" if name.endswith("-d0") else "pref_far"
                    st[key][0] += d.side == sc.preferred_side
                    st[key][1] += 1
                    per[1] += d.side == sc.preferred_side
                if sc.side is None:
                    st["frontal_safe"][0] += safe
                    st["frontal_safe"][1] += 1
                truth = truth_of(d.points, frames[2])
                pred = d.labels == OBSTACLE
                st["tp"] += int((truth & pred).sum())
                st["fp"] += int((~truth & pred).sum())
                st["fn"] += int((truth & ~pred).sum())
        progress(f"  {name}: {trials} approaches ({time.monotonic() - t_start:.0f} s)")
    return stats


def _rate(num, den):
    return f"{100.0 * num / den:.0f}% ({num}/{den})" if den else "-"


def quality_table(stats) -> str:
    lines = ["| variant | safe side | frontal-only safe | preferred, aligned (d0) | preferred, d60/d120 | "
             "no decision | obstacle precision | obstacle recall |",
             "|---|---|---|---|---|---|---|---|"]
    for label, st in stats.items():
        prec = st["tp"] / (st["tp"] + st["fp"]) if st["tp"] + st["fp"] else float("nan")
        rec = st["tp"] / (st["tp"] + st["fn"]) if st["tp"] + st["fn"] else float("nan")
        lines.append(f"| {label} | {_rate(st['safe'], st['n'])} | {_rate(*st['frontal_safe'])} | "
                     f"{_rate(*st['pref_d0'])} | {_rate(*st['pref_far'])} | {_rate(st['none'], st['n'])} | "
                     f"{prec:.2f} | {rec:.2f} |")
    return "\n".join(lines)


def per_scenario_table(stats, label) -> str:
    st = stats[label]
    lines = [f"| scenario ({label}) | safe | preferred |", "|---|---|---|"]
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
        rows.append((name, mo, mr, mp, d.details.get("tracks", 0), d.timings_ms))
        progress(f"  {name}: decision {mo:.1f} ms, SIFT alone {mr:.1f} ms, x{mp:.2f}")
    lines = ["| scenario | decision after frame 3 (ms) | SIFT detectAndCompute alone (ms) | ratio (median of pairs) | tracks | "
             "match 2->3 | classify | path |", "|---|---|---|---|---|---|---|---|"]
    for name, mo, mr, ratio, tracks, tm in rows:
        lines.append(f"| {name} | {mo:.1f} | {mr:.1f} | {ratio:.2f} | {tracks} | {tm.get('match23', 0):.1f} | "
                     f"{tm.get('classify', 0):.1f} | {tm.get('path', 0):.1f} |")
    ratios = [r[3] for r in rows]
    summary = (f"Median ratio {statistics.median(ratios):.2f}, worst {max(ratios):.2f} over {len(rows)} scenarios "
               f"(target <= 1.3); {repeats} back-to-back pairs each, median of the pair ratios; the stage "
               "columns are one decision's own timings (ms).")
    return "\n".join(lines), summary, statistics.median(ratios)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hilrig.bench vision", description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=3, help="randomised approaches per scenario (default 3)")
    parser.add_argument("--speed-repeats", type=int, default=7, help="timed repeats per scenario (default 7)")
    parser.add_argument("--skip", choices=("quality", "table3", "scale", "speed"), action="append", default=[],
                        help="leave a part out (repeatable)")
    parser.add_argument("--images", choices=("clean", "degraded", "both"), default="both",
                        help="pictures of the quality part: clean renders, the AR.Drone 2.0 camera's degraded "
                             "ones, or both (default)")
    parser.add_argument("--no-record", action="store_true", help="print only, do not write docs/benchmarks/vision.md")
    args = parser.parse_args(argv)
    if args.trials < 1 or args.speed_repeats < 1:
        print("vision bench: --trials and --speed-repeats must be >= 1", file=sys.stderr)
        return 2
    from groundstation.vision import surf_status

    parts = []
    surf_ok, surf_msg = surf_status()
    import os

    header = [f"OpenCV {cv2.__version__}. " + ("SURF available." if surf_ok else surf_msg + "."),
              f"Load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (shared machine: "
              "timings are noisy, the speed ratio is measured alternately in the same run)."]
    if "quality" not in args.skip:
        for degraded in {"clean": (False,), "degraded": (True,), "both": (False, True)}[args.images]:
            kind = "degraded (AR.Drone 2.0 camera flaws)" if degraded else "clean"
            print(f"quality, {kind} images: {args.trials} randomised approaches per scenario")
            stats = quality(args.trials, degraded=degraded)
            table = quality_table(stats)
            print(table)
            flaws = (" Degraded images: `approach_frames(..., degraded=True)`, the AR.Drone 2.0 front camera's "
                     "lens distortion, vignetting, motion blur and rolling shutter at 0.3 m/s with the wobble's "
                     "attitude rates, auto-exposure steps and sensor noise (docs/simulator.md)." if degraded else "")
            parts.append(f"## Decision quality over the catalogue, {kind} images\n\n"
                         f"{args.trials} randomised approaches per scenario (pose, light, noise: "
                         "`hilrig.world.DEFAULT_JITTER`), the same frames for every variant. "
                         f"Obstacle points: truth = a box pixel at depth <= {DANGER_M} m in frame 3.{flaws}\n\n"
                         + table + "\n\n" + per_scenario_table(stats, "paper/sift")
                         + "\n\n" + per_scenario_table(stats, "paper-as-published/sift"))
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
