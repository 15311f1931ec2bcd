"""``groundstation ports``: the serial ports with their USB ids, the likely XBee adapter marked."""

from __future__ import annotations

import json


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "ports", help="list the serial ports (USB ids, manufacturer, serial number), the likely XBee marked",
        description="The serial ports pyserial finds, with their USB vendor:product ids. FTDI (0403:6001, "
                    "0403:6015), Silicon Labs CP210x (10c4:ea60), WCH CH340 (1a86:7523), Prolific PL2303 "
                    "(067b:2303) and Digi's own boards are marked as the likely XBee adapter. fly, listen, "
                    "checkout and the firmware's `make flash` take the only such port when no --port is given.")
    p.add_argument("--json", action="store_true", help="one JSON object a port, a line")
    p.add_argument("--pick", action="store_true",
                   help="print only the device of the one likely adapter (for scripts, e.g. the firmware's "
                        "`make flash`); exit 1 listing the ports when there is not exactly one")
    p.set_defaults(func=run)


def run(args, *, comports=None) -> int:
    from ..ports import choose_port, describe, list_serial_ports

    if args.pick:
        print(choose_port(None, comports=comports, option="PORT=... (or --port)"))
        return 0
    ports = list_serial_ports(comports=comports)
    if args.json:
        for port in ports:
            print(json.dumps(port.as_dict()))
        return 0
    if not ports:
        print("no serial port found (is the XBee adapter plugged in?)")
        return 0
    for port in ports:
        print(describe(port))
    return 0
