"""Wire a :class:`~groundstation.view.model.FlightView` to the flight's runner.

The runner (``groundstation.mission.runner.Runner``) offers ``subscribe(on_record, on_frame=...)``
(called on its thread between ticks, exceptions caught and counted there), ``submit(event)``
(thread-safe, fed to the mission at the next tick) and ``now()`` (mission seconds). The view takes
every record; the video frames only while a browser is connected (the runner then converts each
decoded frame to a picture for it: nothing is converted for nobody); the operator's buttons become
``Operator(t, command)`` events, logged and acted on by the mission within one tick.
"""

from __future__ import annotations

import threading

from .model import FlightView


def attach(view: FlightView, runner) -> FlightView:
    """Subscribe ``view`` to ``runner`` and give it the runner's controls; returns ``view``."""
    from ..mission.events import Operator

    for name in ("subscribe", "submit", "now"):
        if not callable(getattr(runner, name, None)):
            raise ValueError(f"runner: {runner!r} has no {name}() (see groundstation.mission.runner.Runner)")
    view.clock = runner.now
    runner.subscribe(view.record)
    view.on_command = lambda command: runner.submit(Operator(runner.now(), command))
    link = getattr(runner, "link", None)
    if link is not None and hasattr(link, "stats"):
        view.link_stats_source = lambda: link.stats
    drone = getattr(runner, "drone", None)
    if drone is not None and hasattr(drone, "navdata"):
        view.navdata_source = lambda: drone.navdata
    lock = threading.Lock()
    unsubscribe = []

    def want_frames(on: bool) -> None:
        with lock:
            if on and not unsubscribe:
                unsubscribe.append(runner.subscribe(on_frame=view.frame))
            elif not on and unsubscribe:
                unsubscribe.pop()()

    view.want_frames = want_frames
    return view
