"""``groundstation fly`` (a real flight) and ``groundstation replay`` (a flight folder again,
offline). See docs/flying.md. The simulated flight is the rig's own command, ``hilrig-sim``
(docs/demo.md): it builds the same flight through ``groundstation.app.build_flight``."""

from __future__ import annotations

import dataclasses
import json
import logging
import pathlib
import sys
import time

from ..errors import GroundStationError
from .analyze import DETECTORS   # the vision's, without loading OpenCV (a test keeps them equal)


def _mission_options(p) -> None:
    from .configfile import add_config_options

    p.add_argument("--out", metavar="DIR", help="flight folder (default flights/<kind>-<date>-<time>)")
    p.add_argument("--cruise-speed", type=float, metavar="M_S",
                   help="approach speed in m/s (default [mission] cruise_speed, 0.30; the limit: docs/flying.md)")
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
    from ..view.cli import add_view_arguments

    add_view_arguments(p)


def register(subparsers) -> None:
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
    from ..view.cli import add_view_arguments

    add_view_arguments(rp, on_by_default="on by default on a terminal, until Ctrl-C")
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
        if origin in ("command line", "--set"):
            option = _MISSION_OPTIONS.get(name) if origin == "command line" else f"--set mission.{name}"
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
                   "blocked", "pass", "safety", "nano_command", "abort", "emergency", "nano_reset", "operator"):
        text = f"[{ev.data['to']}] {ev.data['why']}" if ev.kind == "state" else ev.text
        print(f"{wall_iso()[11:23]}  {'' if t is None else f'{t:6.2f}'}  {text}", flush=True)
        logging.getLogger("groundstation.mission").debug(text, extra={"mission_t": t})


# --- fly ------------------------------------------------------------------------------------------
def _fly(args) -> int:
    from ..app import Devices, FlightConfig, build_flight
    from ..checkout import checkout_header, copy_checkout, newest_checkout
    from ..clock import FlightClock
    from ..logsetup import set_mission_clock
    from ..ports import choose_port
    from .link import check_port_exists

    from ..view.cli import flight_view, view_wanted

    _check_common(args)
    view_wanted(args)   # --view with --no-view: refused before anything connects
    settings = _settings(args)
    cfg = _config(args, settings)
    latency_ms = _latency_ms(args, settings)
    port = choose_port(settings.get("link", "port") or None)
    check_port_exists(port)
    address = settings.get("drone", "address")
    out = _out(args, "flight")
    # The newest bench check-out beside the flight folders (``groundstation checkout`` saves there)
    # goes with the flight: the header names it and the folder holds a copy.
    found = newest_checkout(out.parent)
    clock = FlightClock()
    flight = build_flight(   # every check (folder, detector, numbers) before anything connects
        FlightConfig(mission=cfg, out_dir=out, vision=settings.vision_options(),
                     on_log=_print_log,
                     header={"where": "real flight", "port": port, "drone_address": address, "latency_ms": latency_ms,
                             "settings_file": str(settings.path or ""), "profile": settings.profile,
                             **checkout_header(found)}),
        Devices(port=port, drone_address=address, video_latency_s=latency_ms / 1000.0),
        clock)
    with flight.open():
        nav = flight.drone.navdata
        battery = nav.demo.battery_percent if nav is not None and nav.demo is not None else "?"
        print(f"link {port}: {flight.link.status_text}; drone {address}: battery {battery} %; "
              f"goal {cfg.goal_m:g} m ahead at {cfg.cruise_speed:g} m/s; flight folder {flight.folder}")
        if not args.yes:
            if not sys.stdin.isatty():
                raise GroundStationError("not a terminal: confirm the take-off with --yes")
            answer = input("Clear area, drone on level ground, ready to take off? [y/N] ").strip().lower()
            if answer not in ("y", "yes"):
                print("not flying")
                return 1
        # every log line of the flight carries the mission time (None until the runner starts the clock)
        set_mission_clock(lambda: clock.now() if clock.started else None)
        runner = flight.runner      # the flight folder exists from here on
        copy_checkout(found, flight.folder)
        try:
            with flight_view(args, runner, flight.folder):   # the dashboard, printed before take-off
                finished = flight.run(max_seconds=args.max_seconds)
        finally:
            set_mission_clock(None)
    if finished.outcome == "preflight failed":
        print(f"groundstation fly: refusing to take off: {finished.reason}", file=sys.stderr)
        return 1
    print(f"{finished.outcome}: {finished.reason}\nflight folder {flight.folder} "
          f"(replay: groundstation replay {flight.folder})")
    return 0 if finished.success else 1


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

    from ..view.cli import serve_replay, view_wanted

    # the dashboard by default on a terminal (it runs until Ctrl-C); a script asks for it with --view
    show = view_wanted(args, default=sys.stdin.isatty())
    report = replay(args.folder, partial=args.partial)
    if args.json:
        print(json.dumps(replay_json(report)))
    else:
        for line in report.lines():
            print(line)
    if show:
        serve_replay(args, args.folder)
    return 0 if report.ok else 1


def vision_options(args, settings=None) -> dict:
    """The Analyzer options of ``args`` (the file's [vision] and [camera], then --detector, --hfov, --template)."""
    return (settings or _settings(args)).vision_options()


# The rig's ``hilrig-sim`` offers the same mission options and reads them the same way.
mission_options = _mission_options
mission_config = _config
settings_of = _settings
