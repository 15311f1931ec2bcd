"""The operator's view: a live flight dashboard in the browser, for real and simulated flights and
for replays of a flight folder (docs/operator.md).

- :class:`FlightView` gathers what the page shows from the flight's records and video frames;
- :class:`ViewServer` serves it (aiohttp on its own thread and event loop);
- :class:`ReplayPlayer` plays a flight folder into a view;
- :func:`attach` wires a view to the flight's runner (records, frames, the operator's commands);
- :func:`add_view_arguments` / :func:`start_view`: ``--view PORT``, ``--no-view``, ``--view-address``
  for the commands that fly or replay.
"""

from __future__ import annotations

import argparse
import sys

from .attach import attach
from .model import COMMANDS, FlightView
from .replay import ReplayPlayer
from .server import DEFAULT_PORT, ViewServer, is_loopback, new_token


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is outside 0-65535")
    return port


def add_view_arguments(parser, *, default_on: bool = True) -> None:
    """``--view PORT`` (on by default), ``--no-view``, ``--view-address ADDR`` on ``parser``."""
    g = parser.add_argument_group("operator's dashboard (docs/operator.md)")
    g.add_argument("--view", type=_port, metavar="PORT", default=DEFAULT_PORT if default_on else None,
                   help=f"serve the dashboard on this port (default {DEFAULT_PORT}; 0: any free port)")
    g.add_argument("--no-view", dest="view", action="store_const", const=None, help="no dashboard")
    g.add_argument("--view-address", default="127.0.0.1", metavar="ADDR",
                   help="address to listen on (default %(default)s, this laptop only; 0.0.0.0 for a tablet: "
                        "a random token is then required, printed with the URL)")


def start_view(args, view: FlightView, *, player=None, out=sys.stdout) -> ViewServer | None:
    """Start the dashboard the arguments ask for and print its URL; None with ``--no-view``.

    ``GroundStationError`` (one clear line) when the port cannot be had."""
    if getattr(args, "view", None) is None:
        return None
    address = args.view_address
    token = None if is_loopback(address) else new_token()
    server = ViewServer(view, host=address, port=args.view, token=token, player=player).start()
    note = "" if token is None else "  (the token in the URL is required: keep it for the tablet)"
    print(f"dashboard: {server.url}{note}", file=out, flush=True)
    return server


__all__ = ["attach", "FlightView", "ViewServer", "ReplayPlayer", "COMMANDS", "DEFAULT_PORT", "add_view_arguments",
           "start_view", "new_token", "is_loopback"]
