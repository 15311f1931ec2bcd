"""``groundstation checkout``: the bench check-out with the real hardware before the first flight."""

from __future__ import annotations

import json
import pathlib
import sys
import time


def register(subparsers) -> None:
    from .configfile import add_config_options

    p = subparsers.add_parser(
        "checkout", help="bench check-out before a first flight, motors never started (radio, LIDAR, triggers, "
                         "drone, video, camera file)",
        description="With the drone on the ground (its motors are never started) and the Nano powered: the radio "
                    "link (PING round trip and frame loss), the LIDAR (rate, signal, a steady reading against a wall "
                    "at a distance you type in), the triggers (you walk a board toward the LIDAR), the drone "
                    "(navdata, battery, firmware version), the video (frame rate, latency) and the camera file. "
                    "Each step prints expected / measured / PASS or FAIL; the report is saved as JSON. Exit status "
                    "0 only when every step passes.")
    p.add_argument("--port", metavar="PORT",
                   help="the XBee's serial port (default [link] port, else the only likely XBee of `groundstation "
                        "ports`)")
    p.add_argument("--address", help="the drone's address (default [drone] address, 192.168.1.1)")
    p.add_argument("--seconds", type=float, default=30.0, metavar="S",
                   help="length of the radio test (default %(default)s)")
    p.add_argument("--trigger-timeout", type=float, default=60.0, metavar="S",
                   help="time to walk the board through the three thresholds (default %(default)s)")
    p.add_argument("--out", metavar="FILE.json",
                   help="where to save the report (default flights/checkout-<date>-<time>.json; copy it into the "
                        "flight folder)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object at the end")
    add_config_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..checks import check_range
    from ..checkout import Checkout
    from ..drone import ARDrone
    from ..link import Link
    from ..ports import choose_port
    from .configfile import load_settings
    from .link import check_port_exists

    check_range(args.seconds, "--seconds", 1.0, 3600.0)
    check_range(args.trigger_timeout, "--trigger-timeout", 1.0, 3600.0)
    out = pathlib.Path(args.out or f"flights/checkout-{time.strftime('%Y%m%d-%H%M%S')}.json")
    if out.exists() and out.is_dir():
        raise ValueError(f"--out: {out} is a folder; give a FILE.json")
    settings = load_settings(args)
    if args.port:
        settings.set("link", "port", args.port, "command line")
    if args.address:
        settings.set("drone", "address", args.address, "command line")
    port = choose_port(settings.get("link", "port") or None)
    check_port_exists(port)
    address = settings.get("drone", "address")
    latency_s = settings.get("camera", "video_latency_ms") / 1000.0

    def open_drone():
        return ARDrone(address, video_latency=latency_s).connect()

    say = (lambda text: print(text, file=sys.stderr, flush=True)) if args.json else \
        (lambda text: print(text, flush=True))

    def ask(prompt):
        if not sys.stdin.isatty() and sys.stdin.closed:
            raise ValueError("checkout needs answers on stdin (a terminal or a pipe)")
        print(prompt, end="", file=sys.stderr if args.json else sys.stdout, flush=True)
        line = sys.stdin.readline()
        if not line:
            raise ValueError("checkout: stdin ended before the question was answered")
        return line.rstrip("\n")

    print(f"check-out: Nano on {port}, drone {address}; the motors are never started", file=sys.stderr)
    with Link(port).open() as link:
        report = Checkout(link, open_drone, settings, seconds=args.seconds, ask=ask, say=say,
                          trigger_timeout=args.trigger_timeout).run(port=port, address=address)
    path = report.save(out)
    if args.json:
        print(json.dumps(report.as_dict()))
    else:
        passed = sum(s.passed for s in report.steps)
        print(f"check-out {'PASSED' if report.ok else 'FAILED'}: {passed}/{len(report.steps)} steps; report {path}")
    return 0 if report.ok else 1
