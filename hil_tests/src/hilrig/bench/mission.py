"""Closed-loop flights over catalogue scenarios: outcome, side, and how far from 150/135/120 cm the
vision's frames really were, against the paper's way of picking them (the newest frame when the
trigger arrives, i.e. captured one video latency earlier), measured in the same flights; and the
frame-timing error of every trigger (the chosen frame's capture time minus the trigger's time, as
the ground station measured it; at speed 1.0 the target is one frame period, 33 ms, for every
trigger, and a trigger that got no frame fails it).

    .venv/bin/python -m hilrig.bench.mission [--scenarios a,b,...] [--speed 1.0]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time

DEFAULT = ("side-1-left-d0", "side-1-right-d60", "side-3-left-d120", "side-4-right-d0", "frontal-1", "frontal-4")
FRAME_PERIOD_MS = 1000.0 / 30.0  # the camera's 30 fps: the frame-timing target at real time


def timing_errors(checks: dict) -> tuple[list, int]:
    """(frame-timing errors, ms, of the triggers that got a frame; triggers without one)."""
    errors = [f["error_ms"] for f in checks.get("frames", []) if f.get("error_ms") is not None]
    return errors, max(0, len(checks.get("triggers", [])) - len(errors))


def _true_cm(rows, t_s):
    best = min(rows, key=lambda r: abs(r["t"] - t_s))
    return best["lidar_m"] * 100.0 if abs(best["t"] - t_s) < 0.1 else None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m hilrig.bench mission", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenarios", default=",".join(DEFAULT),
                   help="comma-separated catalogue names or scenario files (default: %(default)s)")
    p.add_argument("--speed", type=float, default=1.0, help="simulation speed, x real time (default 1.0)")
    p.add_argument("--latency-ms", type=float, default=400.0, help="the simulated drone's video latency (default 400)")
    p.add_argument("--no-msaa", action="store_true",
                   help="the simulated camera without anti-aliasing (less than half its CPU on llvmpipe)")
    args = p.parse_args(argv)
    from groundstation.errors import GroundStationError

    from .. import bench
    from ..closedloop import fly, read_pose_log
    from ..world import load_scenario

    names = [s for s in args.scenarios.split(",") if s]
    try:
        if not names:
            raise ValueError("--scenarios: no scenario given")
        for name in names:
            load_scenario(name)
    except (ValueError, OSError) as exc:
        print(f"mission bench: {exc}", file=sys.stderr)
        return 2

    rows_out, ours, paper, timing, unmatched = [], [], [], [], 0
    t_all = time.monotonic()
    for name in names:
        with tempfile.TemporaryDirectory(prefix="bench-mission-") as tmp:
            t0 = time.monotonic()
            try:
                result = fly(name, tmp, speed=args.speed, latency_ms=args.latency_ms, max_seconds=150.0,
                             drone_options={"msaa": not args.no_msaa})
            except (GroundStationError, ValueError, OSError) as exc:
                print(f"mission bench: {name}: {exc}", file=sys.stderr)
                return 1
            wall = time.monotonic() - t0
            log = read_pose_log(result.folder / "rig" / "sim_drone.jsonl")
            c = result.checks
            errs_ours, errs_paper = [], []
            full = {f["cycle"] for f in c["frames"] if f["index"] == 3}   # approaches that were decided on
            for f, rec in zip(c["frames"], result.summary["frames"]):
                if f["cycle"] not in full:
                    continue
                threshold = (150, 135, 120)[f["index"] - 1]
                if f["true_cm_at_capture"] is not None:
                    errs_ours.append(abs(f["true_cm_at_capture"] - threshold))
                trigger_s = (rec["timestamp_ms"] - rec["error_ms"]) / 1000.0
                newest = _true_cm(log, trigger_s - args.latency_ms / 1000.0)
                if newest is not None:
                    errs_paper.append(abs(newest - threshold))
            ours += errs_ours
            paper += errs_paper
            errs_ms, missing = timing_errors(c)
            timing += errs_ms
            unmatched += missing
            rows_out.append((name, c, errs_ours, errs_paper, wall, errs_ms, missing))
            print(f"{name}: {c['outcome']} ({c['reason']}); side {c['side']} (free {','.join(c['free_sides'])}); "
                  f"collisions {len(c['collisions'])}; frame errors {['%.1f' % e for e in errs_ours]} cm, "
                  f"newest-frame {['%.1f' % e for e in errs_paper]} cm; frame timing "
                  f"{', '.join('%+.0f' % e for e in errs_ms) or '-'} ms"
                  f"{f' ({missing} triggers without a frame)' if missing else ''}; {wall:.0f} s", flush=True)
    lines = ["| scenario | outcome | side (free) | collisions | frame error, ours (cm) | newest frame, paper (cm) "
             "| frame timing per trigger (ms) | gap beside (m) | end y from line (m) | wall s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, c, eo, ep, wall, ems, missing in rows_out:
        gap = c.get("min_gap_beside_obstacle_m")
        end_y = c["final_true_position"]["y"] - c.get("start_y", 0.0)
        lines.append(f"| {name} | {c['outcome']} | {c['side']} ({', '.join(c['free_sides'])}) | "
                     f"{len(c['collisions'])} | {', '.join('%.1f' % e for e in eo)} | "
                     f"{', '.join('%.1f' % e for e in ep)} | "
                     f"{', '.join('%+.0f' % e for e in ems) or '-'}{f' ({missing} without a frame)' if missing else ''} | "
                     f"{'-' if gap is None else '%.2f' % gap} | "
                     f"{end_y:+.2f} | {wall:.0f} |")
    ok = sum(1 for _, c, *_ in rows_out if c["ok"])
    safe = sum(1 for _, c, *_ in rows_out if not c["collisions"])
    summary = [
        "", f"Flights: {len(rows_out)}; goal reached on a free side: {ok}; without collision: {safe}.",
        f"Distance of the analysed frames from their trigger distance (true LIDAR distance at the capture): "
        f"ours median {statistics.median(ours):.1f} cm, max {max(ours):.1f} cm; the newest frame at the "
        f"trigger (the paper's way) median {statistics.median(paper):.1f} cm, max {max(paper):.1f} cm."
        if ours and paper else "",
        (f"Frame timing (the chosen frame's capture minus its trigger, as the ground station measured it): "
         f"{len(timing)} triggers with a frame, {unmatched} without; |error| median "
         f"{statistics.median(abs(e) for e in timing):.0f} ms, max {max(abs(e) for e in timing):.0f} ms; "
         f"within one frame period ({FRAME_PERIOD_MS:.0f} ms) for every trigger: "
         f"{'yes' if not unmatched and all(abs(e) <= FRAME_PERIOD_MS for e in timing) else 'no'}.")
        if timing else f"Frame timing: no trigger got a frame ({unmatched} triggers).",
        f"Speed x{args.speed:g}, video latency {args.latency_ms:g} ms, camera "
        f"{'without anti-aliasing' if args.no_msaa else 'with 4x MSAA'}, cruise 0.30 m/s; "
        f"total wall time {time.monotonic() - t_all:.0f} s.",
    ]
    text = "\n".join(lines + summary)
    print(text)
    bench.record("mission", "python -m hilrig.bench mission " + " ".join(argv or []), text)
    return 0 if rows_out else 1


if __name__ == "__main__":
    sys.exit(main())
