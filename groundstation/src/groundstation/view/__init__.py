"""The operator's view: a live flight dashboard in the browser, for real and simulated flights and
for replays of a flight folder (docs/operator.md).

- :class:`FlightView` gathers what the page shows from the flight's records and video frames;
- :class:`ViewServer` serves it (aiohttp on its own thread and event loop);
- :class:`ViewProcess` runs that server for a live flight in a process of its own, fed from the
  flight folder, the drone's frames and back with the operator's commands (the flight's side);
- :class:`ReplayPlayer` plays a flight folder into a view;
- :func:`attach` wires a view to the flight's runner (records, frames, the operator's commands);
- :func:`add_view_arguments`, :func:`flight_view`, :func:`serve_replay`: ``--view PORT``, ``--no-view``,
  ``--view-address`` for the commands that fly or replay.
"""

from __future__ import annotations

import importlib

# Lazy (PEP 562): the command line adds the --view options without loading aiohttp and OpenCV.
_WHERE = {"attach": "wiring", "FlightView": "model", "COMMANDS": "model", "ReplayPlayer": "replay",
          "ViewServer": "server", "ViewProcess": "process", "DEFAULT_PORT": "server", "is_loopback": "server", "new_token": "server",
          "add_view_arguments": "cli", "flight_view": "cli", "open_flight_view": "cli", "serve_replay": "cli", "start_server": "cli", "start_process": "cli",
          "view_wanted": "cli"}


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_WHERE)
