"""The ``groundstation`` command line.

Each subcommand lives in a module of ``groundstation.commands`` that defines
``register(subparsers)``; that function adds its parsers and sets ``func`` to a callable taking the
parsed arguments and returning the exit code. Errors a user can cause become one line on stderr and a
non-zero exit, never a traceback.

Every command (and subcommand) takes ``-v``/``-q`` (:mod:`groundstation.logsetup`); an error whose
message starts with a Python parameter's name (``hfov_deg: ...``) is reported under the option the
user typed (``--hfov: ...``).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys

from . import __version__
from .errors import GroundStationError
from .logsetup import add_verbosity_options, configure

# One line per module; a module missing here is a subcommand missing from the CLI.
COMMAND_MODULES = (
    "groundstation.commands.link",
    "groundstation.commands.ports",
    "groundstation.commands.pair",
    "groundstation.commands.analyze",
    "groundstation.commands.drone",
    "groundstation.commands.fly",
    "groundstation.commands.checkout",
    "groundstation.commands.configfile",
    "groundstation.commands.xbee",
)

EXIT_USAGE = 2
EXIT_FAILURE = 1

# Python parameters whose option has another name (the others map by their dest: goal_m -> --goal-m).
PARAMETER_OPTIONS = {"hfov_deg": "--hfov", "video_latency": "--latency-ms", "url_or_port": "--port",
                     "address": "--address"}

log = logging.getLogger("groundstation")


def _subparser_actions(parser):
    return [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]


def _finish(parser: argparse.ArgumentParser) -> None:
    """Give every (sub)command ``-v``/``-q`` and remember its parser for the error messages."""
    for action in _subparser_actions(parser):
        for child in dict.fromkeys(action.choices.values()):   # aliases share a parser
            if not any("--verbose" in a.option_strings for a in child._actions):
                add_verbosity_options(child, suppress_default=True)
            child.set_defaults(_parser=child)
            _finish(child)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="groundstation",
        description="Ground station of the LIDAR-triggered obstacle avoidance system (AR.Drone 2.0). "
                    "Settings come from the configuration file (groundstation config-file --help), the "
                    "command line overrides it.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    add_verbosity_options(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(sub)
    _finish(parser)
    return parser


def option_names(parser) -> dict[str, str]:
    """``{dest or parameter name: option}`` of a parser, for error messages in the user's words."""
    names = dict(PARAMETER_OPTIONS)
    if parser is None:
        return names
    for action in parser._actions:
        if action.option_strings:
            long = [o for o in action.option_strings if o.startswith("--")] or action.option_strings
            names[action.dest] = long[0]
            for o in long:   # a message may use the option's own word (calibrate's "at:" for --at)
                names.setdefault(o.lstrip("-").replace("-", "_"), o)
        elif action.dest not in (argparse.SUPPRESS, None) and not isinstance(action, argparse._SubParsersAction):
            names[action.dest] = (action.metavar if isinstance(action.metavar, str) else action.dest).upper()
    return names


_LEADING_NAME = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(\b.*)$", re.S)


def in_option_words(message: str, parser) -> str:
    """``message`` with a leading Python parameter name (``goal_m: ...``) replaced by its option."""
    m = _LEADING_NAME.match(message)
    if not m or not m.group(2).startswith(":"):
        return message
    option = option_names(parser).get(m.group(1))
    return option + m.group(2) if option else message


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure(getattr(args, "verbose", 0), getattr(args, "quiet", 0))
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    sub = getattr(args, "_parser", None)
    log.debug("groundstation %s", " ".join(sys.argv[1:] if argv is None else argv))
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("groundstation: interrupted", file=sys.stderr)
        return 130
    except (GroundStationError, ValueError, OSError) as exc:
        log.debug("%s failed", args.command, exc_info=True)
        print(f"groundstation {args.command}: error: {in_option_words(str(exc), sub)}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
