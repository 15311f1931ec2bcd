"""``python -m hilrig.xbee``: a simulated XBee-PRO S1 on a pty, until Ctrl-C (try ``groundstation xbee``)."""

from __future__ import annotations

import argparse
import sys
import time

from .device import SimXBee
from .model import BAUD_RATES, XBeeModel


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hilrig.xbee", description=__doc__)
    parser.add_argument("--baud", type=int, default=9600, choices=BAUD_RATES,
                        help="the radio's serial rate (default %(default)s, the factory setting)")
    parser.add_argument("--guard-time-ms", type=int, default=1000, help="GT in ms (default %(default)s)")
    parser.add_argument("--silent", action="store_true", help="a radio that never answers")
    parser.add_argument("--rssi", type=int, default=-45, help="dBm of a packet 'received' every second")
    args = parser.parse_args(argv)
    if not 2 <= args.guard_time_ms <= 0xCE4:
        print(f"python -m hilrig.xbee: error: --guard-time-ms: {args.guard_time_ms} is outside [2, 3300]",
              file=sys.stderr)
        return 2
    model = XBeeModel(baud=args.baud, guard_time_ms=args.guard_time_ms, answers=not args.silent)
    with SimXBee(model) as sim:
        print(f"simulated XBee-PRO S1 at {args.baud} baud on {sim.port} (Ctrl-C to stop)", flush=True)
        try:
            while True:
                time.sleep(1.0)
                model.receive(b"", rssi_dbm=args.rssi)
        except KeyboardInterrupt:
            return 0


if __name__ == "__main__":
    sys.exit(main())
