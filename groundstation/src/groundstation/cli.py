"""The ``groundstation`` command line.

Each subcommand lives in a module of ``groundstation.commands`` that defines
``register(subparsers)``; that function adds its parsers and sets ``func`` to a callable taking the
parsed arguments and returning the exit code. Errors a user can cause become one line on stderr and a
non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .errors import GroundStationError

# One line per module; a module missing here is a subcommand missing from the CLI.
COMMAND_MODULES = (
    "groundstation.commands.link",
    "groundstation.commands.pair",
    "groundstation.commands.analyze",
    "groundstation.commands.drone",
    "groundstation.commands.fly",
    "groundstation.commands.xbee",
)

EXIT_USAGE = 2
EXIT_FAILURE = 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="groundstation",
        description="Ground station of the LIDAR-triggered obstacle avoidance system (AR.Drone 2.0).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("groundstation: interrupted", file=sys.stderr)
        return 130
    except (GroundStationError, ValueError, OSError) as exc:
        print(f"groundstation {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
