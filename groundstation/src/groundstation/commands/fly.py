"""``groundstation fly`` (a real flight), ``groundstation sim`` (the same in the rig) and
``groundstation replay`` (a flight folder again, offline). See docs/flying.md and docs/demo.md."""

from __future__ import annotations

import dataclasses
import json
import logging
import pathlib
import sys
import time

from ..errors import GroundStationError
from .analyze import DETECTORS   # the vision's, without loading OpenCV (a test keeps them equal)

DEFAULT_SCENARIO = "side-1-left-d0"


def _mission_options(p) -> None:
    from .configfile import add_config_options

    p.add_argument("--out", metavar="DIR", help="flight folder (default flights/<kind>-<date>-<time>)")
    p.add_argument("--cruise-speed", type=float, metavar="M_S",
                   help="approach speed in m/s (default [mission] cruise_speed, 0.30; see docs/flying.md for the limit)")
    p.add_argument("--min-confidence", type=float, metavar="X",
                   help="decisions under this vision score are not flown (default [mission] min_confidence, 0.35)")
    p.add_argument("--keep-offset", action="store_true",
                   help="after an avoidance, keep the sideways offset instead of returning to the take-off line "
                        "(obstacles deeper than 0.8 m; docs/flying.md)")
    p.add_argument("--detector", choices=DETECTORS,
                   help="vision keypoint detector (default [vision] detector, sift)")
    p.add_argument("--hfov", type=float, metavar="DEG",
                   help="horizontal field of view of the camera (default [camera] hfov_deg, 62)")
    p.add_argument("--template", metavar="geometric|table3|FILE.json",
                   help="reference distance-ratio template (default [camera] template, geometric)")
    p.add_argument("--max-seconds", type=float, default=300.0, metavar="S",
                   help="land after this long (default %(default)s)")
    add_config_options(p)


def register(subparsers) -> None:
    from .configfile import add_config_options

    fly = subparsers.add_parser(
        "fly", help="fly the mission with the real drone and the Nano (asks before take-off)",
        description="Preflight, take-off, cruise, three LIDAR triggers, the vision's decision, avoidance, "
                    "re-arm, goal, landing. Ctrl-C lands. See docs/flying.md. Settings: the configuration "
                    "file (groundstation config-file), overridden by these options.")
    fly.add_argument("--port", metavar="PORT",
                     help="the XBee's serial port, e.g. /dev/ttyUSB0 (default [link] port, else the only likely "
                          "XBee of `groundstation ports`)")
    fly.add_argument("--address", help="the drone's address (default [drone] address, 192.168.1.1)")
    fly.add_argument("--goal-m", type=float, metavar="M",
                     help="distance to fly before landing (default [mission] goal_m, 8)")
    fly.add_argument("--latency-ms", type=float, metavar="MS",
                     help="measured minimum video latency (default [camera] video_latency_ms, 400; docs/drone.md)")
    fly.add_argument("--yes", action="store_true", help="do not ask for confirmation before take-off")
    _mission_options(fly)
    fly.set_defaults(func=_fly)

    sim = subparsers.add_parser(
        "sim", help="fly the simulated drone with the real firmware on the simulated Nano (needs hilrig)",
        description="The same runner as 'fly', against the rig: simnano (firmware.elf on simavr) fed live by "
                    "the simulated AR.Drone 2.0's LIDAR. See docs/demo.md.")
    sim.add_argument("--scenario", default=DEFAULT_SCENARIO, metavar="NAME|FILE", help="catalogue name or file (default %(default)s)")
    sim.add_argument("--latency-ms", type=float, metavar="MS",
                     help="simulated video latency (default [camera] video_latency_ms, 400)")
    sim.add_argument("--speed", type=float, default=0.5, metavar="X",
                     help="simulated seconds per wall second, both simulators (default %(default)s)")
    sim.add_argument("--json", action="store_true", help="print the summary as one JSON object (last line)")
    _mission_options(sim)
    sim.set_defaults(func=_sim)

    rp = subparsers.add_parser(
        "replay", help="run the vision and the state machine again on a flight folder; export its log",
        description="Offline: same decision? same flight? Exit status 0 when both. --export writes the log as "
                    "CSV tables or as MCAP (Foxglove Studio) instead.")
    rp.add_argument("folder", help="a flight folder (with flight.jsonl)")
    rp.add_argument("--partial", action="store_true",
                    help="replay a log cut short (no summary: the flight ended abruptly) as far as it goes")
    rp.add_argument("--json", action="store_true", help="print the report as one JSON object")
    rp.add_argument("--export", choices=("csv", "mcap"),
                    help="write the flight log as CSV tables (FOLDER/csv/*.csv) or as FOLDER/flight.mcap")
    rp.add_argument("--to", metavar="PATH", help="with --export: the folder (csv) or file (mcap) to write")
    rp.add_argument("--pictures", action="store_true",
                    help="draw trajectory.png and timeseries.png again from the log")
    rp.set_defaults(func=_replay)


def _settings(args):
    """The settings of the file, its profile, --set, then this command's own options."""
    from .configfile import load_settings

    settings = load_settings(args)
    overrides = {("mission", "cruise_speed"): getattr(args, "cruise_speed", None),
                 ("mission", "min_confidence"): getattr(args, "min_confidence", None),
                 ("mission", "goal_m"): getattr(args, "goal_m", None),
                 ("vision", "detector"): getattr(args, "detector", None),
                 ("camera", "hfov_deg"): getattr(args, "hfov", None),
                 ("camera", "template"): getattr(args, "template", None),
                 ("camera", "video_latency_ms"): getattr(args, "latency_ms", None),
                 ("link", "port"): getattr(args, "port", None),
                 ("drone", "address"): getattr(args, "address", None)}
    if getattr(args, "keep_offset", False):
        overrides[("mission", "return_to_line")] = False
    for (section, name), value in overrides.items():
        if value is not None:
            settings.set(section, name, value, "command line")
    return settings


_MISSION_OPTIONS = {"cruise_speed": "--cruise-speed", "min_confidence": "--min-confidence", "goal_m": "--goal-m",
                    "return_to_line": "--keep-offset"}


def _config(args, settings=None):
    """The validated MissionConfig; a bad value is named by its option, or by its file or --set."""
    settings = settings or _settings(args)
    try:
        cfg = settings.mission_config()
    except ValueError as exc:
        name = str(exc).split(":", 1)[0]
        origin = settings.origin_of("mission", name)
        if origin == "command line":
            option = _MISSION_OPTIONS.get(name, f"--set mission.{name}")
            raise ValueError(f"{option}:{str(exc).split(':', 1)[1]}") from None
        raise ValueError(f"{origin}: [mission] {exc}") from None
    limit = max_cruise_speed_limit()
    if cfg.cruise_speed > limit:
        print(f"warning: cruise speed {cfg.cruise_speed:g} m/s is above {limit:.2f} m/s: the trigger frames "
              "may be taken too far from their distances (docs/flying.md)", file=sys.stderr)
    return cfg


def max_cruise_speed_limit() -> float:
    from ..mission import max_cruise_speed

    return max_cruise_speed()


def _latency_ms(args, settings) -> float:
    from ..checks import check_range

    return check_range(settings.get("camera", "video_latency_ms"), "--latency-ms", 0.0, 5000.0)


def _check_common(args) -> None:
    from ..checks import check_range

    if args.max_seconds != args.max_seconds or args.max_seconds <= 0:
        raise ValueError(f"--max-seconds: {args.max_seconds:g} must be more than 0 s")
    if getattr(args, "hfov", None) is not None:
        check_range(args.hfov, "--hfov", 1.0, 179.0)


def _out(args, kind: str) -> pathlib.Path:
    return pathlib.Path(args.out or f"flights/{kind}-{time.strftime('%Y%m%d-%H%M%S')}")


def _print_log(t, ev) -> None:
    """One console line per interesting mission event: wall-clock time (UTC), mission time, text."""
    from ..logsetup import wall_iso

    if ev.kind in ("state", "trigger", "trigger_ignored", "frame", "frame_missing", "decision", "clear",
                   "blocked", "pass", "safety", "nano_command", "abort", "emergency", "nano_reset"):
        text = f"[{ev.data['to']}] {ev.data['why']}" if ev.kind == "state" else ev.text
        print(f"{wall_iso()[11:23]}  {'' if t is None else f'{t:6.2f}'}  {text}", flush=True)
        logging.getLogger("groundstation.mission").debug(text, extra={"mission_t": t})


# --- fly ------------------------------------------------------------------------------------------
def _fly(args) -> int:
    from ..drone import ARDrone
    from ..link import Link
    from ..mission.flightlog import check_new_flight_folder
    from ..mission.runner import Runner
    from ..logsetup import set_mission_clock, wall_iso
    from ..ports import choose_port
    from ..vision import Analyzer
    from .link import check_port_exists

    _check_common(args)
    settings = _settings(args)
    cfg = _config(args, settings)
    latency_ms = _latency_ms(args, settings)
    vision_options = settings.vision_options()
    analyzer = Analyzer(**vision_options)   # bad detector or template: ValueError before anything flies
    out = check_new_flight_folder(_out(args, "flight"))   # before anything connects, let alone flies
    port = choose_port(settings.get("link", "port") or None)
    check_port_exists(port)
    address = settings.get("drone", "address")
    with Link(port, baudrate=settings.get("link", "baudrate")).open() as link:
        with ARDrone(address, video_latency=latency_ms / 1000.0) as drone:
            try:
                drone.wait_frame(timeout=3.0)
            except GroundStationError as exc:
                print(f"warning: {exc} (the preflight will wait for it)", file=sys.stderr)
            nav = drone.navdata
            battery = nav.demo.battery_percent if nav is not None and nav.demo is not None else "?"
            print(f"link {port}: {link.status_text}; drone {address}: battery {battery} %; "
                  f"goal {cfg.goal_m:g} m ahead at {cfg.cruise_speed:g} m/s; flight folder {out}")
            if not args.yes:
                if not sys.stdin.isatty():
                    raise GroundStationError("not a terminal: confirm the take-off with --yes")
                answer = input("Clear area, drone on level ground, ready to take off? [y/N] ").strip().lower()
                if answer not in ("y", "yes"):
                    print("not flying")
                    return 1
            runner = Runner(link, drone, analyzer, out, config=cfg, on_log=_print_log,
                            vision_options=vision_options,
                            header={"where": "real flight", "port": port, "drone_address": address,
                                    "latency_ms": latency_ms, "settings_file": str(settings.path or ""),
                                    "profile": settings.profile, "wall_at_start": wall_iso(),
                                    "wall_at_start_s": time.time()})
            set_mission_clock(runner.now)   # every log line of the flight carries the mission time
            try:
                finished = runner.run(max_seconds=args.max_seconds)
            finally:
                set_mission_clock(None)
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
        from hilrig.demo import summary_json, summary_lines
        from hilrig.nano import SimNanoError
    except ModuleNotFoundError as exc:
        if not (exc.name or "").startswith("hilrig"):
            raise
        raise GroundStationError("'groundstation sim' needs the test rig (hilrig, in hil_tests/ of this "
                                 "repository): run 'make venv' from the repository, which installs it") from None
    _check_common(args)
    settings = _settings(args)
    cfg = _config(args, settings)
    latency_ms = _latency_ms(args, settings)
    vision_options = settings.vision_options()
    from ..vision import Analyzer

    Analyzer(**vision_options)   # a bad template or detector: refused before the rig starts
    out = check_new_flight_folder(_out(args, "sim"))
    print(f"simulated flight: scenario {args.scenario}, video latency {latency_ms:g} ms, speed "
          f"x{args.speed:g}; flight folder {out}", flush=True)
    print("  (wall-clock UTC; mission seconds; x, y in metres from the take-off point, the ground station's "
          "estimate; the summary gives the simulator's true world positions)", flush=True)
    from ..logsetup import set_mission_clock

    try:
        result = fly(args.scenario, out, latency_ms=latency_ms, speed=args.speed, config=cfg,
                     on_log=_print_log, max_seconds=args.max_seconds, vision_options=vision_options,
                     on_runner=lambda runner, rig: set_mission_clock(runner.now))
    except SimNanoError as exc:
        raise GroundStationError(f"the simulated Nano: {exc} (make -C hil_tests build)") from None
    finally:
        set_mission_clock(None)
    if args.json:
        print(json.dumps(summary_json(result)))
    else:
        for line in summary_lines(result):
            print(line)
    return 0 if result.ok else 1


# --- replay ---------------------------------------------------------------------------------------
def replay_json(report) -> dict:
    """The replay report as a JSON-able dict, with the wall-clock time of the replay."""
    from ..logsetup import stamps

    d = dataclasses.asdict(report)
    for key in ("logged_decisions", "replayed_decisions"):
        d[key] = {str(c): {"side": v[0], "confidence": v[1]} for c, v in d[key].items()}
    d.update(same_decision=report.same_decision, same_flight=report.same_flight, ok=report.ok, **stamps())
    return d


def _replay(args) -> int:
    if args.to and not args.export:
        raise ValueError("--to: only with --export csv|mcap")
    if args.export or args.pictures:
        from ..mission.export import export_csv, export_mcap, redraw_pictures

        written = []
        if args.export == "csv":
            written += export_csv(args.folder, args.to)
        elif args.export == "mcap":
            written.append(export_mcap(args.folder, args.to))
        if args.pictures:
            written += redraw_pictures(args.folder)
        if args.json:
            print(json.dumps({"folder": str(args.folder), "written": [str(p) for p in written]}))
        else:
            for path in written:
                print(f"wrote {path}")
        return 0
    from ..mission.replay import replay

    report = replay(args.folder, partial=args.partial)
    if args.json:
        print(json.dumps(replay_json(report)))
    else:
        for line in report.lines():
            print(line)
    return 0 if report.ok else 1
