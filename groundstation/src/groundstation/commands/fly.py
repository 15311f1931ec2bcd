"""``groundstation fly`` (a real flight) and ``groundstation replay`` (a flight folder again,
offline). See docs/flying.md. The simulated flight is the rig's own command, ``hilrig-sim``
(docs/demo.md): it builds the same flight through ``groundstation.app.build_flight``."""

from __future__ import annotations

import dataclasses
import pathlib
import sys
import time

from ..errors import GroundStationError

def _mission_options(p) -> None:
    p.add_argument("--out", metavar="DIR", help="flight folder (default flights/<kind>-<date>-<time>)")
    p.add_argument("--cruise-speed", type=float, metavar="M_S",
                   help="approach speed in m/s (default 0.30; see docs/flying.md for the limit)")
    p.add_argument("--min-confidence", type=float, metavar="X",
                   help="decisions under this vision score are not flown (default 0.35)")
    p.add_argument("--keep-offset", action="store_true",
                   help="after an avoidance, keep the sideways offset instead of returning to the take-off line "
                        "(obstacles deeper than 0.8 m; docs/flying.md)")
    p.add_argument("--detector", default="sift", help="vision keypoint detector (default %(default)s)")
    p.add_argument("--max-seconds", type=float, default=300.0, help="land after this long (default %(default)s)")


def register(subparsers) -> None:
    fly = subparsers.add_parser(
        "fly", help="fly the mission with the real drone and the Nano (asks before take-off)",
        description="Preflight, take-off, cruise, three LIDAR triggers, the vision's decision, avoidance, "
                    "re-arm, goal, landing. Ctrl-C lands. See docs/flying.md.")
    fly.add_argument("--port", required=True, help="the XBee's serial port, e.g. /dev/ttyUSB0")
    fly.add_argument("--address", default="192.168.1.1", help="the drone's address (default %(default)s)")
    fly.add_argument("--goal-m", type=float, default=8.0, help="distance to fly before landing (default %(default)s)")
    fly.add_argument("--latency-ms", type=float, default=400.0,
                     help="measured minimum video latency (default %(default)s; docs/drone.md)")
    fly.add_argument("--yes", action="store_true", help="do not ask for confirmation before take-off")
    _mission_options(fly)
    fly.set_defaults(func=_fly)

    rp = subparsers.add_parser("replay", help="run the vision and the state machine again on a flight folder",
                               description="Offline: same decision? same flight? Exit status 0 when both.")
    rp.add_argument("folder", help="a flight folder (with flight.jsonl)")
    rp.add_argument("--partial", action="store_true",
                    help="replay a log cut short (no summary: the flight ended abruptly) as far as it goes")
    rp.set_defaults(func=_replay)


def _config(args, **fields):
    from ..mission import MissionConfig, max_cruise_speed

    cfg = MissionConfig(**fields)
    if args.cruise_speed is not None:
        cfg = dataclasses.replace(cfg, cruise_speed=args.cruise_speed)
        limit = max_cruise_speed()
        if args.cruise_speed > limit:
            print(f"warning: --cruise-speed {args.cruise_speed:g} m/s is above {limit:.2f} m/s: the trigger frames "
                  "may be taken too far from their distances (docs/flying.md)", file=sys.stderr)
    if args.min_confidence is not None:
        cfg = dataclasses.replace(cfg, min_confidence=args.min_confidence)
    if args.keep_offset:
        cfg = dataclasses.replace(cfg, return_to_line=False)
    return cfg.validate()


def _out(args, kind: str) -> pathlib.Path:
    return pathlib.Path(args.out or f"flights/{kind}-{time.strftime('%Y%m%d-%H%M%S')}")


def _print_log(t, ev) -> None:
    if ev.kind in ("state", "trigger", "trigger_ignored", "frame", "frame_missing", "decision", "clear",
                   "blocked", "pass", "safety", "nano_command", "abort", "emergency", "nano_reset"):
        text = f"[{ev.data['to']}] {ev.data['why']}" if ev.kind == "state" else ev.text
        print(f"{'' if t is None else f'{t:6.2f}'}  {text}", flush=True)


# --- fly ------------------------------------------------------------------------------------------
def _fly(args) -> int:
    from ..app import Devices, FlightConfig, build_flight
    from ..checks import check_positive
    from ..clock import FlightClock

    check_positive(args.max_seconds, "--max-seconds")
    cfg = _config(args, goal_m=args.goal_m)
    flight = build_flight(   # every check (folder, detector, numbers) before anything connects
        FlightConfig(mission=cfg, out_dir=_out(args, "flight"), vision={"detector": args.detector},
                     on_log=_print_log, header={"where": "real flight", "port": args.port,
                                                "drone_address": args.address, "latency_ms": args.latency_ms}),
        Devices(port=args.port, drone_address=args.address, video_latency_s=args.latency_ms / 1000.0),
        FlightClock())
    with flight.open():
        nav = flight.drone.navdata
        battery = nav.demo.battery_percent if nav is not None and nav.demo is not None else "?"
        print(f"link {args.port}: {flight.link.status_text}; drone {args.address}: battery {battery} %; "
              f"goal {cfg.goal_m:g} m ahead at {cfg.cruise_speed:g} m/s; flight folder {flight.folder}")
        if not args.yes:
            if not sys.stdin.isatty():
                raise GroundStationError("not a terminal: confirm the take-off with --yes")
            answer = input("Clear area, drone on level ground, ready to take off? [y/N] ").strip().lower()
            if answer not in ("y", "yes"):
                print("not flying")
                return 1
        finished = flight.run(max_seconds=args.max_seconds)
    if finished.outcome == "preflight failed":
        print(f"groundstation fly: refusing to take off: {finished.reason}", file=sys.stderr)
        return 1
    print(f"{finished.outcome}: {finished.reason}\nflight folder {flight.folder} "
          f"(replay: groundstation replay {flight.folder})")
    return 0 if finished.success else 1


# --- replay ---------------------------------------------------------------------------------------
def _replay(args) -> int:
    from ..mission.replay import replay

    report = replay(args.folder, partial=args.partial)
    for line in report.lines():
        print(line)
    return 0 if report.ok else 1


# The rig's ``hilrig-sim`` offers the same mission options and reads them the same way.
mission_options = _mission_options
mission_config = _config
