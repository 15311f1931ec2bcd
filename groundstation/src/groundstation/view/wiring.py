"""Wire a :class:`~groundstation.view.model.FlightView` to the flight's runner.

The runner (``groundstation.mission.runner.Runner``) offers ``subscribe(on_record, on_frame=...)``
(called on its thread between ticks, exceptions caught and counted there), ``submit(event)``
(thread-safe, fed to the mission at the next tick) and ``now()`` (mission seconds). The view takes
every record; the operator's buttons become ``Operator(t, command)`` events, logged and acted on by
the mission within one tick.

Video: when the runner has a drone with a frame buffer (``drone.video.latest()``), the server takes
the newest frame itself, on its own thread, only while a browser is connected. The runner's
``on_frame`` would convert every decoded frame on the runner's thread, and re-decode from its key
frame any frame that is no longer among the decoder's newest two (a late tick, or the backlog of the
whole ring when a subscription starts): work on the flight's thread for frames the page would drop
anyway. Without a frame buffer (another source), frames come through ``on_frame`` while a browser
is connected.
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
    latency = getattr(getattr(drone, "selector", None), "latency", None)
    if isinstance(latency, (int, float)):
        view.set_video_latency(latency)   # the vision waits this long for a trigger's frame: so does the page
    video = getattr(drone, "video", None)
    if video is not None and callable(getattr(video, "latest", None)):
        view.frame_source = _newest_frame(video, getattr(drone, "selector", None), runner)
        return view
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


def _newest_frame(video, selector, runner):
    """A ``frame_source`` for :class:`FlightView`: the buffer's newest frame and its capture time
    in mission seconds (None until the video's clock is known)."""
    def newest():
        frame = video.latest()
        if frame is None:
            return None
        capture = None
        if selector is not None:
            local = selector.capture_time(frame.timestamp_ms)
            capture = None if local is None else runner.to_mission(local)
        return (frame.frame_number, frame.arrival), frame.image, capture

    return newest
