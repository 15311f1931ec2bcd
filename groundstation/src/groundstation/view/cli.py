"""The dashboard's command-line options, shared by ``groundstation fly``, ``hilrig-sim`` and
``groundstation replay``: ``--view PORT`` (on by default), ``--no-view``, ``--view-address ADDR``.

The URL is printed when the server is up. On a loopback address (the default) no token is needed;
any other address gets a random token, printed inside the URL. When the default port is taken (a
second flight or replay on this laptop), the next free one is used and printed; a port given with
``--view`` is used or refused with one clear line.
"""

from __future__ import annotations

import argparse
import contextlib
import sys

from ..errors import GroundStationError

DEFAULT_PORT = 8613       # the dashboard's port (server.DEFAULT_PORT is this one)
DEFAULT_PORT_TRIES = 10   # DEFAULT_PORT, DEFAULT_PORT + 1, ... before any free port


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is outside 0-65535")
    return port


def add_view_arguments(parser, *, on_by_default: str = "on by default") -> None:
    """``--view PORT``, ``--no-view``, ``--view-address ADDR`` on ``parser`` (an argparse parser);
    ``on_by_default`` says when the dashboard is served without ``--view``, for the help."""
    g = parser.add_argument_group("operator's dashboard in the browser (docs/operator.md)")
    g.add_argument("--view", type=_port, metavar="PORT", default=None,
                   help=f"serve the dashboard on this port ({on_by_default}: {DEFAULT_PORT}, or the next free one; "
                        "0: any free port)")
    g.add_argument("--no-view", dest="no_view", action="store_true", help="no dashboard")
    g.add_argument("--view-address", default="127.0.0.1", metavar="ADDR",
                   help="address to listen on (default %(default)s: this laptop only; 0.0.0.0 for a tablet on the "
                        "field network: a random token is then required, printed in the URL)")


def view_wanted(args, *, default: bool = True) -> bool:
    """Whether the arguments ask for a dashboard (``default`` when neither --view nor --no-view)."""
    if getattr(args, "no_view", False):
        if getattr(args, "view", None) is not None:
            raise ValueError("--view and --no-view: give one of them")
        return False
    return getattr(args, "view", None) is not None or default


def start_server(args, view: FlightView, *, player=None, out=sys.stdout) -> ViewServer:
    """Start the dashboard for ``view`` (on a thread of this process: a replay) as the arguments
    say and print its URL."""
    from .server import ViewServer

    return _start(args, lambda host, port, token: ViewServer(view, host=host, port=port, token=token,
                                                             player=player).start(), out=out)


def start_process(args, runner, folder, *, out=sys.stdout) -> ViewProcess:
    """Start the live dashboard of ``runner``'s flight in a process of its own as the arguments say
    and print its URL."""
    from .process import ViewProcess

    return _start(args, lambda host, port, token: ViewProcess(runner, folder, host=host, port=port,
                                                              token=token).start(), out=out)


def _start(args, make, *, out):
    from .server import is_loopback, new_token

    address = args.view_address
    token = None if is_loopback(address) else new_token()
    if args.view is not None:
        ports = [args.view]
    else:
        ports = [DEFAULT_PORT + i for i in range(DEFAULT_PORT_TRIES)] + [0]
    error = None
    for port in ports:
        try:
            server = make(address, port, token)
            break
        except GroundStationError as exc:
            error = exc
            if "in use" not in str(exc):
                raise GroundStationError(f"{exc} (--view-address)") from None
    else:
        raise GroundStationError(f"{error} (choose another with --view PORT, or --no-view)")
    note = "" if token is None else "  (the token in the URL is required: give the tablet this URL)"
    print(f"dashboard: {server.url}{note}", file=out, flush=True)
    return server


def open_flight_view(args, runner, folder, *, out=sys.stdout):
    """Start the live dashboard of ``runner``'s flight (None with --no-view), in a process of its own
    (:class:`~groundstation.view.process.ViewProcess`); stop it with ``stop()``."""
    if not view_wanted(args):
        return None
    return start_process(args, runner, folder, out=out)


@contextlib.contextmanager
def flight_view(args, runner, folder, *, out=sys.stdout):
    """Serve the live dashboard of ``runner``'s flight while the block runs (nothing with --no-view).

    Yields the :class:`~groundstation.view.process.ViewProcess` or None."""
    server = open_flight_view(args, runner, folder, out=out)
    try:
        yield server
    finally:
        if server is not None:
            server.stop()


def serve_replay(args, folder, *, out=sys.stdout, wait=None) -> ViewServer:
    """Serve the replay of the flight folder ``folder``; blocks until Ctrl-C (or ``wait()`` returns)."""
    from .model import FlightView
    from .replay import ReplayPlayer

    view = FlightView(folder=folder, mode="replay")
    player = ReplayPlayer(folder, view)
    server = start_server(args, view, player=player, out=out)
    print("replay on the dashboard: play, pause, step through the state changes, scrub; Ctrl-C ends it",
          file=out, flush=True)
    try:
        if wait is not None:
            wait()
        else:
            import threading

            threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return server
