"""``groundstation fly`` (a real flight), ``groundstation sim`` (the same in the rig) and
``groundstation replay`` (a flight folder again, offline). See docs/flying.md and docs/demo.md."""

from __future__ import annotations

import dataclasses
import pathlib
import sys
import time

from ..errors import GroundStationError

DEFAULT_SCENARIO = "side-1-left-d0"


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

    sim = subparsers.add_parser(
        "sim", help="fly the simulated drone with the real firmware on the simulated Nano (needs hilrig)",
        description="The same runner as 'fly', against the rig: simnano (firmware.elf on simavr) fed live by "
                    "the simulated AR.Drone 2.0's LIDAR. See docs/demo.md.")
    sim.add_argument("--scenario", default=DEFAULT_SCENARIO, help="catalogue name or file (default %(default)s)")
    sim.add_argument("--latency-ms", type=float, default=400.0, help="simulated video latency (default %(default)s)")
    sim.add_argument("--speed", type=float, default=0.5,
                     help="simulated seconds per wall second, both simulators (default %(default)s)")
    _mission_options(sim)
    sim.set_defaults(func=_sim)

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
    from ..drone import ARDrone
    from ..link import Link
    from ..mission.flightlog import check_new_flight_folder
    from ..mission.runner import Runner
    from ..vision import Analyzer

    cfg = _config(args, goal_m=args.goal_m)
    analyzer = Analyzer(detector=args.detector)   # bad detector: ValueError before anything flies
    out = check_new_flight_folder(_out(args, "flight"))   # before anything connects, let alone flies
    with Link(args.port).open() as link:
        with ARDrone(args.address, video_latency=args.latency_ms / 1000.0) as drone:
            try:
                drone.wait_frame(timeout=3.0)
            except GroundStationError as exc:
                print(f"warning: {exc} (the preflight will wait for it)", file=sys.stderr)
            nav = drone.navdata
            battery = nav.demo.battery_percent if nav is not None and nav.demo is not None else "?"
            print(f"link {args.port}: {link.status_text}; drone {args.address}: battery {battery} %; "
                  f"goal {cfg.goal_m:g} m ahead at {cfg.cruise_speed:g} m/s; flight folder {out}")
            if not args.yes:
                if not sys.stdin.isatty():
                    raise GroundStationError("not a terminal: confirm the take-off with --yes")
                answer = input("Clear area, drone on level ground, ready to take off? [y/N] ").strip().lower()
                if answer not in ("y", "yes"):
                    print("not flying")
                    return 1
            runner = Runner(link, drone, analyzer, out, config=cfg, on_log=_print_log,
                            vision_options={"detector": args.detector},
                            header={"where": "real flight", "port": args.port, "drone_address": args.address,
                                    "latency_ms": args.latency_ms})
            finished = runner.run(max_seconds=args.max_seconds)
    if finished.outcome == "preflight failed":
        print(f"groundstation fly: refusing to take off: {finished.reason}", file=sys.stderr)
        return 1
    print(f"{finished.outcome}: {finished.reason}\nflight folder {out} (replay: groundstation replay {out})")
    return 0 if finished.success else 1


# --- sim ------------------------------------------------------------------------------------------
def _sim(args) -> int:
    from ..mission.flightlog import check_new_flight_folder

    try:
        from hilrig.closedloop import fly
        from hilrig.demo import summary_lines
        from hilrig.nano import SimNanoError
    except ModuleNotFoundError as exc:
        if not (exc.name or "").startswith("hilrig"):
            raise
        raise GroundStationError("'groundstation sim' needs the test rig (hilrig, in hil_tests/ of this "
                                 "repository): run 'make venv' from the repository, which installs it") from None
    cfg = _config(args)
    out = check_new_flight_folder(_out(args, "sim"))
    print(f"simulated flight: scenario {args.scenario}, video latency {args.latency_ms:g} ms, speed "
          f"x{args.speed:g}; flight folder {out}", flush=True)
    print("  (mission seconds; x, y in metres from the take-off point, the ground station's estimate; the summary "
          "gives the simulator's true world positions)", flush=True)
    try:
        result = fly(args.scenario, out, latency_ms=args.latency_ms, speed=args.speed, config=cfg,
                     on_log=_print_log, max_seconds=args.max_seconds, vision_options={"detector": args.detector})
    except SimNanoError as exc:
        raise GroundStationError(f"the simulated Nano: {exc} (make -C hil_tests build)") from None
    for line in summary_lines(result):
        print(line)
    return 0 if result.ok else 1


# --- replay ---------------------------------------------------------------------------------------
def _replay(args) -> int:
    from ..mission.replay import replay

    report = replay(args.folder, partial=args.partial)
    for line in report.lines():
        print(line)
    return 0 if report.ok else 1
