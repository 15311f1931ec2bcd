"""``make demo``: one closed-loop flight in the rig, printed as it goes (docs/demo.md).

The real firmware on the simulated Nano, fed live by the simulated AR.Drone 2.0's LIDAR; the ground
station's runner flies the drone: take-off, cruise, three triggers and their frames, the vision's
decision, the avoidance manoeuvre, re-arm, the goal, landing. At the end a summary against the
simulator's ground truth; exit status 0 only when the drone reached the goal without a collision,
on a free side. ``hilrig-sim`` (``hilrig.sim``) is the same flight with all of ``groundstation fly``'s
mission options.

    .venv/bin/python -m hilrig.demo [--scenario side-1-left-d0] [--out DIR] [--speed 1.0]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

DEFAULT_SCENARIO = "side-1-left-d0"   # a frontal obstacle with a side obstacle on its left: go right


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hilrig.demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="catalogue name or file (default %(default)s)")
    p.add_argument("--out", help="flight folder (default flights/demo-<scenario>-<time>)")
    p.add_argument("--latency-ms", type=float, default=400.0, help="video latency (default %(default)s)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per wall second, both simulators (default %(default)s)")
    p.add_argument("--max-seconds", type=float, default=180.0, help="mission time limit (default %(default)s)")
    p.add_argument("--lidar-blind", type=float, metavar="CM",
                   help="make the LIDAR read invalid for 0.5 s once it first reads under CM on the approach "
                        "(e.g. 158: TRIGGER 1 comes late, the mission backs off and approaches again)")
    p.add_argument("--no-msaa", action="store_true",
                   help="the simulated camera without anti-aliasing: less than half its CPU on a machine "
                        "without a GPU (docs/benchmarks/simdrone.md)")
    from groundstation.logsetup import add_verbosity_options

    add_verbosity_options(p)
    return p


class Progress:
    """Prints the mission's log lines with the mission time, and keeps the interesting ones."""

    SHOWN = {"state", "trigger", "trigger_ignored", "frame", "frame_missing", "decision", "clear", "blocked",
             "pass", "safety", "nano_command", "abort", "emergency", "nano_reset", "operator"}

    def __init__(self, out=sys.stdout):
        self.out = out

    def __call__(self, t, ev) -> None:
        if ev.kind not in self.SHOWN:
            return
        stamp = "      " if t is None else f"{t:6.2f}"
        text = ev.text
        if ev.kind == "state":
            text = f"[{ev.data['to']}] {ev.data['why']}"
        print(f"{stamp}  {text}", file=self.out, flush=True)


def folder_contents(folder) -> str:
    """The files the flight folder really holds (a flight that aborted early has no trigger frames)."""
    folder = pathlib.Path(folder)
    try:
        names = sorted(p.name for p in folder.iterdir() if p.is_file())
    except OSError:
        return "unreadable"
    return ", ".join(names) if names else "empty"


def summary_json(result) -> dict:
    """The simulated flight's summary as a JSON-able dict: the checks against the simulator's truth, the
    outcome, the files of the flight folder, and the wall-clock and mission times of the end."""
    from groundstation.logsetup import stamps

    checks = dict(result.checks)
    folder = pathlib.Path(result.folder)
    files = sorted(p.name for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []
    return {"ok": bool(result.ok), "folder": str(folder), "files": files, "checks": checks,
            **stamps(_last_mission_time(folder))}


def _last_mission_time(folder: pathlib.Path):
    """The mission time of the flight log's last timed record (the end of the flight), or None."""
    import json

    last = None
    try:
        with open(folder / "flight.jsonl", encoding="utf-8") as f:
            for line in f:
                try:
                    t = json.loads(line).get("t")
                except (ValueError, AttributeError):
                    continue
                if isinstance(t, (int, float)):
                    last = t
    except OSError:
        return None
    return last


def summary_lines(result) -> list[str]:
    c = result.checks
    lines = ["", "=== summary ==="]
    lines.append(f"scenario        {c['scenario']} (preferred side: {c['preferred_side'] or 'either'}; "
                 f"free: {', '.join(c['free_sides'])})")
    lines.append(f"triggers        {c['triggers']}")
    for f in c["frames"]:
        cycle = "" if f.get("cycle", 1) == 1 else f" (approach {f['cycle']})"
        lines.append(f"  frame {f['index']}{cycle}       #{f['frame_number']}, {f['error_ms']:+.0f} ms from the "
                     "trigger; "
                     f"LIDAR {f['measured_cm']} cm at the trigger, true {f['true_cm_at_capture']} cm at the capture")
    side_note = ("free and preferred" if c["side_free"] and c["side_preferred"] else
                 "free" if c["side_free"] else "NOT free")
    if c.get("side") is None:
        lines.append("decision        none taken (the flight ended before the vision's decision)")
    else:
        confidence = c.get("confidence")
        conf_text = "" if confidence is None else f" (confidence {float(confidence):.2f})"
        lines.append(f"decision        {c['side']}{conf_text}: {side_note}")
    lines.append(f"re-arm          {'acknowledged' if c['rearm_ack'] else 'NOT acknowledged'}")
    pos = c["final_true_position"]
    lines.append(f"landed at       world x = {pos['x']:.2f} m, y = {pos['y']:+.2f} m (true position; the goal line is "
                 f"world x = {c['goal_x']:.2f} m = {c['goal_x'] - c['start_x']:.2f} m from the take-off point at world "
                 f"x = {c['start_x']:.2f} m); {'past' if c['past_obstacle'] else 'NOT past'} the obstacle")
    gap = c.get("min_gap_beside_obstacle_m")
    lines.append(f"avoidance       largest true sideways offset {c.get('max_true_offset_m', 0):.2f} m; "
                 + ("never beside the obstacle" if gap is None else
                    f"centre {gap:.2f} m outside the obstacle's side while beside it (hull half-width 0.26 m)"))
    lines.append(f"collisions      {len(c['collisions'])}" + "".join(f"; {e.get('what', e)}" for e in c["collisions"]))
    outcome, reason = c.get("outcome"), c.get("reason")
    lines.append(f"outcome         {outcome}" + (f": {reason}" if reason and reason != outcome else ""))
    lines.append(f"flight folder   {result.folder} ({folder_contents(result.folder)})")
    lines.append(f"replay          .venv/bin/groundstation replay {result.folder}")
    lines.append("RESULT          " + ("PASS: goal reached without collision on a free side" if result.ok
                                      else "FAIL: " + "; ".join(_failures(c))))
    return lines


def _failures(c: dict) -> list:
    """Why a flight is not a PASS, from its checks: each unmet condition in a few words."""
    out = []
    if c.get("outcome") != "goal reached":
        out.append(f"the goal was not reached ({c.get('outcome')})")
    if c.get("collisions"):
        out.append(f"{len(c['collisions'])} collision(s)")
    for p in c.get("obstacles") or []:
        if not p.get("passed"):
            out.append(f"not past {p.get('box')}")
        elif p.get("side_free") is False:
            free = " or ".join(p.get("free_sides") or []) or "none"
            out.append(f"{p.get('box')} passed on the {p.get('side')}, not a free side of the scene (free: {free})")
    if not c.get("landed"):
        out.append("not landed")
    return out or ["see the checks in summary.json"]


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from groundstation.errors import GroundStationError
    from groundstation.logsetup import configure

    configure(args.verbose, args.quiet)

    from .closedloop import fly
    from .nano import SimNanoError

    out = pathlib.Path(args.out or f"flights/demo-{pathlib.Path(args.scenario).stem}-{time.strftime('%Y%m%d-%H%M%S')}")

    def ready():   # every argument checked: nothing is printed or created for a refused one
        print(f"closed-loop flight: scenario {args.scenario}, video latency {args.latency_ms:g} ms, "
              f"speed x{args.speed:g}; flight folder {out}", flush=True)
        print("  (the lines below: mission seconds; x, y in metres from the take-off point, the ground station's "
              "navdata estimate; the summary gives the simulator's true world positions)", flush=True)

    t0 = time.monotonic()
    try:
        hook = None
        if args.lidar_blind is not None:
            from .closedloop import blind_lidar

            hook = blind_lidar(args.lidar_blind)
        result = fly(args.scenario, out, latency_ms=args.latency_ms, speed=args.speed, on_log=Progress(),
                     max_seconds=args.max_seconds, on_runner=hook, on_ready=ready,
                     drone_options={"msaa": False} if args.no_msaa else None)
    except (GroundStationError, SimNanoError, ValueError, OSError) as exc:
        print(f"hilrig.demo: error: {exc}", file=sys.stderr)
        return 1
    for line in summary_lines(result):
        print(line)
    print(f"(wall time {time.monotonic() - t0:.0f} s)")
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
