"""``hilrig-sim``: the ground station's mission flown in the rig (it was ``groundstation sim``).

The real firmware on the simulated Nano (simavr), fed live by the simulated AR.Drone 2.0's LIDAR;
the ground station's flight built by ``groundstation.app.build_flight`` -- the function
``groundstation fly`` uses -- with the rig's pty, drone address and scaled clock plugged in.
Same mission options as ``groundstation fly``; see docs/demo.md.

    .venv/bin/hilrig-sim [--scenario side-1-left-d0] [--speed 0.5] [--latency-ms 400] [--out DIR] ...

Every argument is checked before anything is printed or created: a bad one is one line on
stderr and exit status 1 (argparse's own usage errors: 2).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

DEFAULT_SCENARIO = "side-1-left-d0"   # a frontal obstacle with a side obstacle on its left: go right
PROG = "hilrig-sim"


def build_parser() -> argparse.ArgumentParser:
    from groundstation.commands.fly import mission_options

    p = argparse.ArgumentParser(
        prog=PROG, description="Fly the simulated drone with the real firmware on the simulated Nano: the "
                               "same flight as 'groundstation fly', against the rig. See docs/demo.md.")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="catalogue name or file (default %(default)s)")
    p.add_argument("--latency-ms", type=float, default=400.0, help="simulated video latency (default %(default)s)")
    p.add_argument("--speed", type=float, default=0.5,
                   help="simulated seconds per wall second, both simulators (default %(default)s)")
    mission_options(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from groundstation.checks import check_positive
    from groundstation.commands.fly import _print_log, mission_config
    from groundstation.errors import GroundStationError

    from .closedloop import fly
    from .demo import summary_lines
    from .nano import SimNanoError

    out = pathlib.Path(args.out or f"flights/sim-{time.strftime('%Y%m%d-%H%M%S')}")

    def ready():
        print(f"simulated flight: scenario {args.scenario}, video latency {args.latency_ms:g} ms, speed "
              f"x{args.speed:g}; flight folder {out}", flush=True)
        print("  (mission seconds; x, y in metres from the take-off point, the ground station's estimate; the "
              "summary gives the simulator's true world positions)", flush=True)

    try:
        check_positive(args.max_seconds, "--max-seconds")
        check_positive(args.speed, "--speed")
        cfg = mission_config(args)
        result = fly(args.scenario, out, latency_ms=args.latency_ms, speed=args.speed, config=cfg,
                     on_log=_print_log, max_seconds=args.max_seconds, vision_options={"detector": args.detector},
                     on_ready=ready)
    except SimNanoError as exc:
        print(f"{PROG}: error: the simulated Nano: {exc} (make -C hil_tests build)", file=sys.stderr)
        return 1
    except (GroundStationError, ValueError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    for line in summary_lines(result):
        print(line)
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
