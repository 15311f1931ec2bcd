"""A past flight on the operator's page: the flight folder's records played into a FlightView.

The page's replay bar drives a :class:`ReplayPlayer`: play (at x0.5 to x5), pause, step to the next
or previous state change, scrub to any instant. Seeking back rebuilds the view from the first record
(a flight log of a few minutes is a few thousand records: milliseconds). A flight folder keeps the
trigger frames, not the whole video, so the video panel shows the newest trigger frame of the moment;
the thumbnails and the decision's picture come from the folder as their records come.
"""

from __future__ import annotations

import bisect
import pathlib
import time

import cv2

from ..checks import check_choice, check_range
from ..mission.flightlog import read_log

ACTIONS = ("play", "pause", "next_state", "previous_state", "seek", "rate")
RATES = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0)
STATE_EPSILON_S = 1e-6


class ReplayPlayer:
    """Play the records of a flight folder into ``view`` on the mission clock.

    Parameters
    ----------
    folder : path
        A flight folder (``flight.jsonl``); ``GroundStationError`` naming the problem otherwise.
    view : FlightView
        Made with ``folder=folder`` and ``mode="replay"`` so that its pictures come from the folder.
    rate : float
        Mission seconds per wall second while playing.
    clock : callable
        Monotonic seconds.
    """

    def __init__(self, folder, view, *, rate: float = 1.0, clock=time.monotonic, playing: bool = False):
        # in time order: the vision's thread writes its records a little after the loop's (stable:
        # records of the same instant keep the order they were written in)
        self.records = sorted(read_log(folder), key=_time_key)
        self.folder = view.folder
        self.view = view
        self.clock = clock
        self.rate = float(check_choice(float(rate), "rate", RATES))
        self._times = [_time_key(r) for r in self.records]
        times = [t for t in self._times if t != float("-inf")]
        self.start = min(times) if times else 0.0
        self.end = max(times) if times else 0.0
        # indices of the state changes: stepping goes record by record, as two changes can share an instant
        self._state_index = [i for i, r in enumerate(self.records)
                             if r.get("kind") == "log" and r.get("what") == "state" and r.get("t") is not None]
        self.state_times = [self._times[i] for i in self._state_index]
        self.t = self.start
        self.playing = playing
        self._index = 0
        self._wall = None
        self._shown_frame = None
        self.seek(self.start)

    def describe(self) -> dict:
        """Where the replay is, for the page."""
        return {"t": round(self.t, 3), "start": round(self.start, 3), "end": round(self.end, 3),
                "playing": self.playing, "rate": self.rate, "states": [round(t, 3) for t in self.state_times],
                "records": len(self.records), "fed": self._index, "video": "trigger frames"}

    def control(self, action, value=None) -> None:
        """One of the page's replay buttons; ``ValueError`` naming what is wrong."""
        check_choice(action, "action", ACTIONS)
        if action == "play":
            if self.t >= self.end:
                self.seek(self.start)
            self.playing, self._wall = True, self.clock()
        elif action == "pause":
            self.playing = False
        elif action == "next_state":
            self.playing = False
            later = [i for i in self._state_index if i >= self._index]
            if later:
                self._feed_to(later[0] + 1)
                self.t = max(self.t, self._times[later[0]])
            else:
                self.seek(self.end)
        elif action == "previous_state":
            self.playing = False
            # back to where the current state began, or when just there, to the one before
            shown = [i for i in self._state_index if i < self._index]
            if shown and self._index > shown[-1] + 1:
                target = shown[-1]
            elif len(shown) >= 2:
                target = shown[-2]
            else:
                self.seek(self.start)
                return
            self._feed_to(target + 1)
            self.t = self._times[target]
        elif action == "seek":
            self.seek(_number(value, "t"))
        elif action == "rate":
            self.rate = float(check_choice(_number(value, "rate"), "rate", RATES))

    def seek(self, t: float) -> None:
        """Show the flight as it was at mission time ``t`` (clamped to the flight)."""
        t = min(max(float(t), self.start), self.end)
        self._feed_to(bisect.bisect_right(self._times, t))
        self.t = t
        self._wall = self.clock()

    def advance(self) -> None:
        """Called a dozen times a second by the server: move on while playing."""
        now = self.clock()
        if not self.playing:
            self._wall = now
            return
        target = self.t + (now - (self._wall if self._wall is not None else now)) * self.rate
        self._wall = now
        if target >= self.end:
            target, self.playing = self.end, False
        self._feed_until(target)
        self.t = target

    def _feed_until(self, t: float) -> None:
        self._feed_to(bisect.bisect_right(self._times, t))

    def _feed_to(self, index: int) -> None:
        """Show the first ``index`` records (rebuilt from the start when that is going back)."""
        if index < self._index or self._index == 0:
            self.view.reset()
            self._index = 0
            self._shown_frame = None
        frame_file = None
        while self._index < min(index, len(self.records)):
            rec = self.records[self._index]
            self.view.record(rec)
            if rec.get("kind") == "frame" and rec.get("file"):
                frame_file = str(rec["file"])
            self._index += 1
        if frame_file is not None and frame_file != self._shown_frame and self.folder is not None:
            self._shown_frame = frame_file
            image = cv2.imread(str(self.folder / pathlib.PurePath(frame_file).name), cv2.IMREAD_COLOR)
            if image is not None:
                self.view.frame(image, None)


def _time_key(rec) -> float:
    t = rec.get("t")
    return float(t) if isinstance(t, (int, float)) and not isinstance(t, bool) else float("-inf")


def _number(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: {str(value)[:40]!r} is not a number")
    return float(check_range(float(value), name))
