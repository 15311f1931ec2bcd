"""Same decisions before and after a speed change of the vision: a fingerprint of every decision.

``python -m hilrig.bench vision-same --record FILE [--trials N] [--condition clean|degraded]
[--textures catalogue|held-out] [--scenario NAME]`` analyses the approaches of the quality
benchmark (``hilrig.bench.vision``: the same seeds, the degraded frames JPEG-compressed and
undistorted with the rig's lens) with the default Analyzer (fused, symmetric) and writes, for
each, the fingerprint of the decision and of both views (the frames' and the mirror's): side,
confidence, bearing, target, lateral offset, reason, every point, label, section, depth and its
sigma, and every number of ``details``. ``--against FILE`` analyses the same approaches and
compares: strings and integers exactly, floats to ``--tolerance`` (default 1e-6); it prints the
approaches that differ and where, and exits 1 if any does. The timings are left out (they are
the only thing a speed change may change).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import numpy as np

TOLERANCE = 1e-6


def plain(value):
    """``value`` as JSON-able Python: arrays and NumPy scalars to lists and numbers, NaN to None."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return None if math.isnan(v) else v
    return value


def fingerprint(decision) -> dict:
    """Everything a decision says except its timings (JSON-able)."""
    return plain({"side": decision.side, "confidence": decision.confidence, "bearing_deg": decision.bearing_deg,
                  "target_px": decision.target_px, "lateral_offset_m": decision.lateral_offset_m,
                  "reason": decision.reason, "method": decision.method, "notes": decision.notes,
                  "points": decision.points, "labels": decision.labels, "sections": decision.sections,
                  "depth_m": decision.depth_m, "depth_sigma_m": decision.depth_sigma_m,
                  "details": decision.details})


def differences(before, after, *, tolerance: float = TOLERANCE, path: str = "") -> list:
    """Where two fingerprints differ: a list of "path: before != after" strings."""
    if isinstance(before, dict) and isinstance(after, dict):
        out = []
        for key in sorted(set(before) | set(after)):
            if key not in before or key not in after:
                out.append(f"{path}/{key}: {'missing before' if key not in before else 'missing after'}")
            else:
                out += differences(before[key], after[key], tolerance=tolerance, path=f"{path}/{key}")
        return out
    if isinstance(before, list) and isinstance(after, list):
        if len(before) != len(after):
            return [f"{path}: {len(before)} items != {len(after)}"]
        out = []
        for i, (b, a) in enumerate(zip(before, after)):
            out += differences(b, a, tolerance=tolerance, path=f"{path}[{i}]")
            if len(out) > 5:
                break
        return out
    numeric = (int, float)
    if isinstance(before, numeric) and isinstance(after, numeric) and not isinstance(before, bool) \
            and not isinstance(after, bool) and (isinstance(before, float) or isinstance(after, float)):
        if math.isinf(before) or math.isinf(after):
            return [] if before == after else [f"{path}: {before!r} != {after!r}"]
        return [] if abs(before - after) <= tolerance else [f"{path}: {before!r} != {after!r}"]
    return [] if before == after else [f"{path}: {before!r} != {after!r}"]


def approaches(*, trials: int, conditions, textures, scenarios=None, only=None):
    """(key, images, lidar_cm, camera) of the quality benchmark's approaches, in its order;
    ``only``: just the approaches of these keys (as "frontal-3 catalogue degraded #0")."""
    from hilrig.bench.vision import benchmark_approach, held_out
    from hilrig.world import catalogue

    cat = catalogue()
    for si, (name, sc) in enumerate(cat.items()):
        if scenarios and name not in scenarios:
            continue
        for tex in textures:
            scene = held_out(sc) if tex == "held-out" else sc
            for condition in conditions:
                for trial in range(trials):
                    key = f"{name} {tex} {condition} #{trial}"
                    if only is not None and key not in only:
                        continue
                    _, images, lidar_cm, camera = benchmark_approach(scene, si, trial, condition)
                    yield key, images, lidar_cm, camera


def analyse(images, lidar_cm, camera) -> dict:
    """Fingerprints of the default Analyzer's decision on one approach and of its two views."""
    from groundstation.vision import Analyzer

    analyzer = Analyzer(camera=camera)
    for index, image in enumerate(images, start=1):
        analyzer.add(image, index, lidar_cm[index - 1])
    decision = analyzer.decide()
    out = {"decision": fingerprint(decision)}
    if analyzer.views is not None:
        out["own"], out["mirror"] = (fingerprint(v) for v in analyzer.views)
    return out


def main(argv=None) -> int:
    from hilrig.bench.vision import CONDITIONS, TEXTURE_SETS

    parser = argparse.ArgumentParser(prog="python -m hilrig.bench vision-same", description=__doc__.split("\n")[0])
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--record", type=pathlib.Path, help="write the fingerprints to this JSON file")
    what.add_argument("--against", type=pathlib.Path, help="compare with the fingerprints of this JSON file")
    parser.add_argument("--trials", type=int, default=2, help="approaches per scenario and cell (default 2)")
    parser.add_argument("--condition", choices=CONDITIONS, action="append", default=None,
                        help="clean and/or degraded (default both)")
    parser.add_argument("--textures", choices=TEXTURE_SETS, action="append", default=None,
                        help="catalogue and/or held-out textures (default catalogue)")
    parser.add_argument("--scenario", action="append", default=None, help="only this scenario (repeatable)")
    parser.add_argument("--tolerance", type=float, default=TOLERANCE, help="largest float difference (default 1e-6)")
    args = parser.parse_args(argv)
    if args.trials < 1 or not args.tolerance >= 0:
        print("vision-same: --trials must be >= 1 and --tolerance >= 0", file=sys.stderr)
        return 2
    reference = None
    if args.against is not None:
        try:
            reference = json.loads(args.against.read_text())
        except (OSError, ValueError) as e:
            print(f"vision-same: cannot read {args.against}: {e}", file=sys.stderr)
            return 2
        if not isinstance(reference, dict) or not isinstance(reference.get("approaches"), dict):
            print(f"vision-same: {args.against} is not a file written by --record", file=sys.stderr)
            return 2
    elif not args.record.parent.is_dir():
        print(f"vision-same: --record: no directory {args.record.parent}", file=sys.stderr)
        return 2
    from hilrig.world import catalogue

    unknown = sorted(set(args.scenario or ()) - set(catalogue()))
    if unknown:
        print(f"vision-same: unknown scenario {', '.join(unknown)}", file=sys.stderr)
        return 2
    results, differing, missing = {}, [], []
    for key, images, lidar_cm, camera in approaches(trials=args.trials, conditions=tuple(args.condition or CONDITIONS),
                                                    textures=tuple(args.textures or ("catalogue",)),
                                                    scenarios=args.scenario):
        results[key] = analyse(images, lidar_cm, camera)
        if reference is None:
            print(f"  {key}: {results[key]['decision']['side']}", flush=True)
            continue
        before = reference["approaches"].get(key)
        if before is None:
            missing.append(key)
            print(f"  {key}: not in {args.against}", flush=True)
            continue
        diff = differences(before, results[key], tolerance=args.tolerance)
        if diff:
            differing.append(key)
        print(f"  {key}: {results[key]['decision']['side']}, " +
              ("the same" if not diff else "DIFFERS: " + "; ".join(diff[:4])), flush=True)
    if reference is None:
        args.record.write_text(json.dumps({"approaches": results}))
        print(f"{len(results)} approaches recorded in {args.record}")
        return 0
    same = len(results) - len(differing) - len(missing)
    print(f"{same} of {len(results)} approaches give the same decision and views as {args.against} "
          f"(floats within {args.tolerance:g}); {len(differing)} differ, {len(missing)} not recorded there")
    return 1 if differing or missing else 0


if __name__ == "__main__":
    sys.exit(main())
