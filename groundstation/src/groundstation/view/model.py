"""What the operator's page shows, gathered from the flight's records and video frames.

:class:`FlightView` is fed from the flight's threads -- :meth:`FlightView.record` with every flight
log record (the dicts written to ``flight.jsonl``, see ``groundstation.mission.flightlog``) and
:meth:`FlightView.frame` with every decoded video frame -- and read by the web server's thread
(:meth:`FlightView.snapshot`, :meth:`FlightView.latest_frame`, :meth:`FlightView.picture`).

The feeding side must cost the flight next to nothing and never raise into it: ``record`` only
updates a few numbers and appends to bounded lists under a lock; ``frame`` keeps a reference to the
newest frame (no copy, no encoding). Everything heavier -- JPEG encoding, reading the trigger
pictures from the flight folder, building the JSON -- happens on the server's thread, and only when
a browser is connected.
"""

from __future__ import annotations

import collections
import math
import statistics
import pathlib
import threading
import time

from ..checks import check_range
from ..mission.machine import BAD_LIDAR_FLAGS
from ..mission.navigation import Odometry
from ..protocol import DistFlag

WINDOW_S = 20.0            # the LIDAR plot's span, mission seconds
PATH_STEP_M = 0.02         # trajectory points closer than this to the previous one are not kept
MAX_PATH_POINTS = 1500     # a long flight's path is thinned past this (every other point dropped)
SENT_PATH_POINTS = 300     # the top view is ~600 px wide: more points would only cost JSON 10 times a second
VIDEO_RATE_SPAN_S = 2.0    # the drone's frame rate is measured over this much mission time
MAX_EVENTS = 40            # event lines kept for the page
MAX_HISTORY = 200          # state changes kept
SENT_DISTANCE_POINTS = 400  # the LIDAR plot is ~600 px wide: the 20 s window is thinned to this many points
COMMANDS = ("hover", "land", "emergency")
OUTCOMES = ("accepted", "refused")   # the mission's answer to an operator command (its "operator" log record)
# The vision is at work from a TRIGGER until its frame is analysed (the ``frame`` record; for frame
# 3: until the ``decision`` record): the frame is captured then, reaches the laptop a video latency
# later (its arrival time, read by the video thread, places it against the trigger), and is
# analysed. The server stays quiet meanwhile so that none of it waits for the page; at most the
# video's latency plus this long (wall seconds) after the TRIGGER or after the vision's last
# progress (a frame analysed: on a loaded laptop the three frames queue up), should the record
# never come.
VISION_QUIET_MAX_S = 5.0
# The runner's control loop is late when a tick period is this many times the usual one (the median
# of the last TICK_PERIODS): the laptop is short of CPU, and the server sends less video meanwhile.
LATE_TICK_FACTOR = 1.5
TICK_PERIODS = 50

# Log lines ("log" records) worth showing the operator, as on the console.
EVENT_KINDS = ("state", "trigger", "trigger_ignored", "frame", "frame_missing", "decision", "clear", "blocked",
               "pass", "safety", "nano_command", "abort", "emergency", "nano_reset", "operator")


class FlightView:
    """The state of the operator's page for one flight (thread-safe).

    Parameters
    ----------
    folder : path, optional
        The flight folder: where the trigger frames and the decision's picture are read from when
        their records arrive (``frame`` and ``decision`` records name the files).
    on_command : callable, optional
        ``on_command(name)`` with ``name`` one of ``"hover"``, ``"land"``, ``"emergency"``: hand the
        operator's command to the flight (``runner.submit(Operator(t, name))``). None: a replay or a
        view without controls; commands are then refused.
    link_stats : callable, optional
        ``link_stats() -> dict``: the ground side of the XBee link (``Link.stats``: ``lost``,
        ``crc_errors``, ...; ``rssi_dbm`` when the radio reports it), polled by the server about
        once a second.
    navdata : callable, optional
        ``navdata() -> Navdata or None`` (``ARDrone.navdata``), polled by the server for the
        attitude and vertical speed, which the flight log's navdata samples leave out.
    window_s : float
        Span of the LIDAR plot, seconds of the mission clock.
    clock : callable
        The clock of the frames' capture times: ``clock()`` now, in the same seconds (the runner's
        ``now``, mission seconds; ``time.monotonic`` by default). The video's latency and frame
        rate are measured on it, so a slowed simulation shows the simulated drone's own figures.
    want_frames : callable, optional
        ``want_frames(on)``: the server calls it with True when the first browser connects and
        False when the last one leaves, so that no frame is decoded for nobody.
    frame_source : callable, optional
        ``frame_source() -> (key, image, capture_time) or None``: the newest video frame, polled by
        the server (on its own thread, only while a browser is connected) instead of frames pushed
        through :meth:`frame`; ``key`` changes with each new frame (:func:`attach` uses the drone's
        frame buffer, so that the flight's threads do no work for the page at all).
    mode : str
        "live" or "replay" (what the page shows in its corner).
    """

    def __init__(self, *, folder=None, on_command=None, link_stats=None, navdata=None, window_s: float = WINDOW_S,
                 clock=time.monotonic, want_frames=None, frame_source=None, mode: str = "live"):
        self.folder = None if folder is None else pathlib.Path(folder)
        self.on_command = on_command
        self.link_stats_source = link_stats
        self.navdata_source = navdata
        self.window_s = float(check_range(window_s, "window_s", 1.0, 600.0))
        self.clock = clock
        self.want_frames = want_frames
        self.frame_source = frame_source
        self._polled_key = None
        self._vision_work = {}      # trigger index -> wall clock (monotonic) of its TRIGGER, until its frame is analysed
        self._video_latency = 0.0   # wall seconds from a TRIGGER to its frame's arrival
        self.mode = mode
        self._lock = threading.Lock()
        self.version = 0          # bumped on every change the page should see
        self.reset()
        self.counters = {"records": 0, "bad_records": 0, "frames": 0, "commands": 0, "commands_refused": 0}

    # -- state -------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the flight (the replay rebuilds the view from the start when it seeks back)."""
        with self._lock:
            self.t = None
            self.header = {}
            self.thresholds_cm = []
            self.safety_cm = None
            self.distance = collections.deque()        # (t, cm or None when not valid)
            self.triggers = []                          # (t, index, measured_cm, cycle)
            self.safety_events = []                     # (t, distance_cm)
            self.state = "PREFLIGHT"
            self.state_t = None
            self.state_why = ""
            self.history = collections.deque(maxlen=MAX_HISTORY)
            self.events = collections.deque(maxlen=MAX_EVENTS)
            self.nav = {}
            self.health = {}
            self.nano_mode = None
            self.nano_messages = 0
            self.link = {}
            self.video = {"frames": 0, "age_s": None}
            self.odo = Odometry()
            self.est_path = []                          # (x, y) mission frame
            self.truth_path = []                        # (x, y) world frame
            self.truth_pose = None
            self.decision = None
            self.decision_pose = None                   # (x, y, heading_deg) where it was flown from
            self.obstacles_seen = []                    # (x, y) ahead of the drone at each trigger (mission frame)
            self.pictures = {}                          # slot -> {"version", "file", "caption"}
            self.operator = []                          # [t, command, outcome, why]: outcome None until answered
            self.outcome = None
            self.errors = collections.deque(maxlen=10)
            self.cycle = 0
            self._fps = _RateMeter()
            self._video_counts = collections.deque()        # (t, frames decoded so far) from the Ticks
            self._latency = None
            self._frame = None                          # (seq, image, capture_time, arrival)
            self._frame_seq = 0
            self._vision_work = {}
            self._tick_periods = collections.deque(maxlen=TICK_PERIODS)
            self._last_tick_t = None
            self.late_ticks = 0                         # ticks LATE_TICK_FACTOR late so far (live flights)
            self.version += 1

    # -- feeding (flight threads) ----------------------------------------------------------------------
    def record(self, rec) -> None:
        """One flight log record (a dict as in ``flight.jsonl``). Never raises: a record it cannot
        read is counted in ``counters["bad_records"]`` and left out."""
        try:
            with self._lock:
                self.counters["records"] += 1
                self._record(rec)
                self.version += 1
        except Exception:  # noqa: BLE001 - the flight's thread must never see the view's problems
            self.counters["bad_records"] += 1

    def frame(self, image, capture_time=None) -> None:
        """The newest decoded video frame (BGR, H x W x 3 uint8) and its capture time (seconds of
        ``clock``, the frame selector's estimate; None when unknown). Keeps a reference only."""
        try:
            now = self.clock()
            with self._lock:
                self._frame_seq += 1
                self._frame = (self._frame_seq, image, capture_time, now)
                self._fps.add(now)
                if capture_time is not None:
                    self._latency = max(0.0, now - float(capture_time))
                self.counters["frames"] += 1
            listener = self.frame_listener
            if listener is not None:
                listener()
        except Exception:  # noqa: BLE001
            self.counters["bad_records"] += 1

    frame_listener = None   # set by the server: called (any thread) when a new frame is in

    def poll_frame(self) -> bool:
        """Take the newest frame from ``frame_source`` if it is new; True when it was."""
        got = self.frame_source() if self.frame_source is not None else None
        if got is None or got[0] == self._polled_key:
            return False
        self._polled_key = got[0]
        self.frame(got[1], got[2])
        return True

    def _record(self, rec: dict) -> None:
        kind = rec["kind"]
        t = rec.get("t")
        if t is not None:
            t = float(t)
            self.t = t if self.t is None else max(self.t, t)
        if kind == "in":
            self._event(t, rec)
        elif kind == "log":
            self._log(t, rec)
        elif kind == "truth":
            pose = rec["pose"]
            self.truth_pose = {k: pose.get(k) for k in ("x", "y", "z")}
            _append_point(self.truth_path, (float(pose["x"]), float(pose["y"])))
        elif kind == "frame":
            cycle, index = int(rec.get("cycle", 1)), int(rec["index"])
            if index < 3:
                self._vision_work.pop(index, None)   # frame 3 is followed by the decision at once
            self._vision_progress()
            self._new_cycle(cycle)
            self._picture(f"trigger{index}", rec.get("file"),
                          f"TRIGGER {index}: frame {rec.get('frame_number')}, {rec.get('measured_cm')} cm, "
                          f"{_num(rec.get('error_ms'), '+.0f')} ms from the trigger")
        elif kind == "decision":
            self._vision_work.clear()
            cycle = int(rec.get("cycle", 1))
            self._new_cycle(cycle)
            timings = rec.get("timings_ms") or {}
            self.decision = {"t": t, "cycle": cycle, "side": rec.get("side"), "bearing_deg": rec.get("bearing_deg"),
                             "confidence": rec.get("confidence"), "reason": rec.get("reason", ""),
                             "probe_side": rec.get("probe_side", "none"),
                             "after_frame3_ms": timings.get("after_frame3"), "counts": rec.get("counts") or {}}
            self.decision_pose = (self.odo.x, self.odo.y, self.odo.heading_deg)
            name = "decision.png" if cycle == 1 else f"cycle{cycle}_decision.png"
            probe = rec.get("probe_side")
            probe = f", the LIDAR to probe the {probe}" if rec.get("side") == "none" and probe in ("left", "right") else ""
            self._picture("decision", name, f"decision: {rec.get('side')} (bearing "
                          f"{_num(rec.get('bearing_deg'), '+.1f')} deg, confidence {_num(rec.get('confidence'), '.2f')}"
                          f"{probe})")
        elif kind == "header":
            self.header = {k: rec.get(k) for k in ("where", "scenario", "time_scale", "world", "config", "latency_ms",
                                                   "port", "drone_address", "program")}
        elif kind == "summary":
            self.outcome = {"outcome": rec.get("outcome"), "success": rec.get("success"), "reason": rec.get("reason")}
        elif kind == "error":
            if rec.get("what") == "frame":
                self._vision_work.pop(rec.get("index"), None)
            elif rec.get("what") == "vision":
                self._vision_work.clear()
            self.errors.append({"t": t, "what": rec.get("what"), "text": str(rec.get("text", ""))[:300]})
        elif kind == "link":
            # the runner logs the link's counters about once a second (and the XBee's RSSI if it had it)
            self.link.update({k: v for k, v in rec.items() if k not in ("t", "kind")})
        elif kind == "attitude":
            # the runner logs the full navdata's attitude about once a second: what a replay shows
            self.nav.update({k: rec.get(k) for k in ("pitch_deg", "roll_deg", "vz", "yaw_deg") if k in rec})

    def _event(self, t, rec) -> None:
        name = rec.get("event")
        if name == "NanoMessage":
            self._nano(t, rec["message"])
        elif name == "NavSample":
            self.nav.update({k: rec.get(k) for k in ("control", "battery_pct", "altitude_m", "vx", "vy", "psi_deg",
                                                     "emergency", "battery_low")})
            self.nav["t"] = t
            self.odo.update(t, float(rec["vx"]), float(rec["vy"]), float(rec["psi_deg"]))
        elif name == "Tick":
            self._tick_timing(t)
            self.odo.advance(t)
            _append_point(self.est_path, (self.odo.x, self.odo.y))
            self.video["frames"] = rec.get("video_frames")
            self.video["age_s"] = rec.get("video_age")
            if isinstance(rec.get("video_frames"), int):
                counts = self._video_counts
                counts.append((t, rec["video_frames"]))
                while len(counts) > 2 and counts[1][0] < t - VIDEO_RATE_SPAN_S:
                    counts.popleft()
        elif name == "Operator":
            self.operator.append([t, rec.get("command"), None, ""])

    def _tick_timing(self, t) -> None:
        last, self._last_tick_t = self._last_tick_t, t
        if last is None or self.mode != "live" or t is None or t <= last:
            return
        periods = self._tick_periods
        if len(periods) >= 10 and t - last > LATE_TICK_FACTOR * statistics.median(periods):
            self.late_ticks += 1
        periods.append(t - last)

    def _nano(self, t, m: dict) -> None:
        name = m.get("name")
        self.nano_messages += 1
        if name == "DISTANCE":
            flags = DistFlag(int(m.get("flags", 0)))
            valid = bool(flags & DistFlag.VALID) and not flags & BAD_LIDAR_FLAGS and int(m.get("distance_cm", 0)) > 0
            self.distance.append((t, int(m["distance_cm"]) if valid else None))
            while self.distance and self.distance[0][0] < t - self.window_s - 1.0:
                self.distance.popleft()
        elif name == "CONFIG":
            self.thresholds_cm = [int(m[f"threshold{i}_cm"]) for i in (1, 2, 3)]
            self.safety_cm = int(m["safety_cm"])
        elif name == "TRIGGER":
            if not any(abs(tt - t) < 1e-6 and i == m["index"] for tt, i, _, _ in self.triggers):
                if self.mode == "live":   # a new trigger (not one of the link's copies): the vision gets work
                    self._vision_work[int(m["index"])] = time.monotonic()
                self.triggers.append((t, int(m["index"]), int(m["measured_cm"]), self.cycle))
        elif name == "SAFETY":
            self.safety_events.append((t, int(m["distance_cm"])))
            self.safety_cm = int(m.get("safety_cm", self.safety_cm or 0)) or self.safety_cm
        elif name == "HEALTH":
            self.health = {k: m.get(k) for k in ("i2c_errors", "sensor_resets", "invalid_readings", "measure_rate_hz",
                                                 "tx_dropped", "rx_rejected", "mode", "flags")}
            self.health["t"] = t
        elif name == "MODE":
            self.nano_mode = m.get("mode")

    def _log(self, t, rec) -> None:
        what = rec.get("what")
        data = rec.get("data") or {}
        if what == "state":
            self.history.append({"t": t, "from": data.get("from"), "to": data.get("to"), "why": data.get("why", "")})
            self.state, self.state_t, self.state_why = data.get("to"), t, data.get("why", "")
            self._sync_position(data)
            if data.get("to") == "TAKEOFF":
                self.odo.x = self.odo.y = 0.0   # as the mission does: positions from the take-off point
        elif what == "trigger":
            self._new_cycle(int(data.get("cycle", self.cycle or 1)))
            self._sync_position(data)
            if data.get("x") is not None and data.get("measured_cm") is not None:
                lidar_offset = float((self.header.get("config") or {}).get("lidar_offset_m", 0.0))
                self.obstacles_seen.append((float(data["x"]) + lidar_offset + float(data["measured_cm"]) / 100.0,
                                            float(data.get("y", 0.0))))
        elif what in ("trigger_ignored", "frame_missing"):
            self._vision_work.pop(data.get("index"), None)   # no frame will be analysed for this trigger
        elif what in ("abort", "emergency"):
            self._vision_work.clear()
        elif what == "operator" and data.get("outcome") in OUTCOMES:
            self._answer(data)
        if what in EVENT_KINDS:
            text = f"[{data.get('to')}] {data.get('why', '')}" if what == "state" else str(rec.get("text", ""))
            self.events.append({"t": t, "what": what, "text": text[:400]})

    def _answer(self, data: dict) -> None:
        """The mission's answer to an operator command (its ``operator`` log record, which follows
        the command's ``in`` record): on the newest command of that name not answered yet. A log
        from before the answers were logged has none: its commands are shown as given."""
        for entry in reversed(self.operator):
            if entry[1] == data.get("command") and entry[2] is None:
                entry[2], entry[3] = data["outcome"], str(data.get("why") or "")[:200]
                return

    def _sync_position(self, data: dict) -> None:
        """The mission's own estimate where its log gives it (it resets it on take-off, for one):
        the view's dead reckoning goes on from there, so both stay the same."""
        x, y = data.get("x"), data.get("y")
        if isinstance(x, (int, float)) and isinstance(y, (int, float)):
            self.odo.x, self.odo.y = float(x), float(y)

    def _new_cycle(self, cycle: int) -> None:
        if cycle != self.cycle:
            if self.cycle:   # a new approach: the previous one's pictures go
                for slot in ("trigger1", "trigger2", "trigger3", "decision"):
                    self.pictures.pop(slot, None)
            self.cycle = cycle

    def _picture(self, slot: str, file, caption: str) -> None:
        old = self.pictures.get(slot)
        self.pictures[slot] = {"version": (old["version"] + 1) if old else 1, "file": file, "caption": caption}

    # -- reading (server thread) --------------------------------------------------------------------
    def latest_frame(self):
        """``(seq, image, capture_time, arrival)`` of the newest video frame, or None."""
        with self._lock:
            return self._frame

    def picture_path(self, slot: str):
        """The file of picture ``slot`` (trigger1-3, decision) in the flight folder, or None."""
        with self._lock:
            p = self.pictures.get(slot)
        if p is None or not p.get("file") or self.folder is None:
            return None
        path = self.folder / pathlib.PurePath(p["file"]).name   # a log names files inside its folder only
        return path

    def _vision_progress(self) -> None:
        """A frame analysed: the frames still waiting have their work ahead of them from now."""
        now = time.monotonic()
        for index in self._vision_work:
            self._vision_work[index] = now

    def vision_working(self) -> bool:
        """True while the flight's vision works on a trigger's frame -- from the TRIGGER until the
        frame is analysed, or until the decision for frame 3: the server sends nothing then. The
        three TRIGGERs of an approach may all come before frame 1 is analysed: each one is followed
        on its own. At most the video's latency plus ``VISION_QUIET_MAX_S`` after its TRIGGER or
        the vision's last progress, should the record never come."""
        work = self._vision_work
        if not work:
            return False
        now = time.monotonic()
        for index, since in list(work.items()):
            if now - since > self._video_latency + VISION_QUIET_MAX_S:
                work.pop(index, None)
        return bool(work)

    def set_video_latency(self, seconds: float) -> None:
        """The video's latency (wall seconds from a TRIGGER to its frame on the laptop): the
        longest quiet of :meth:`vision_working` is this plus ``VISION_QUIET_MAX_S``."""
        self._video_latency = max(0.0, float(seconds))

    def poll(self) -> None:
        """Read the optional live sources (link counters, full navdata); called by the server."""
        if self.link_stats_source is not None:
            try:
                stats = dict(self.link_stats_source() or {})
                with self._lock:
                    self.link.update({k: stats[k] for k in stats if isinstance(stats[k], (int, float, str))})
                    self.version += 1
            except Exception:  # noqa: BLE001 - a source that fails shows as missing numbers
                pass
        if self.navdata_source is not None:
            try:
                nav = self.navdata_source()
                demo = getattr(nav, "demo", None)
                if demo is not None:
                    with self._lock:
                        self.nav.update({"pitch_deg": float(demo.theta_deg), "roll_deg": float(demo.phi_deg),
                                         "vz": float(demo.vz), "yaw_deg": float(demo.psi_deg)})
            except Exception:  # noqa: BLE001
                pass

    def snapshot(self) -> dict:
        """Everything the page draws, as one JSON-ready dict."""
        with self._lock:
            t = self.t
            lo = None if t is None else t - self.window_s
            distance = _thin([[round(tt, 3), cm] for tt, cm in self.distance if lo is None or tt >= lo],
                             SENT_DISTANCE_POINTS)
            rejected = sum(int(self.link.get(k, 0) or 0)
                           for k in ("crc_errors", "bad_length", "unknown_msgid", "version_mismatch"))
            # frames lost and rejected are the link decoder's counts (sequence gaps in the log would
            # count the TRIGGER copies the link merges): shown when the flight gives them
            link = {"messages": self.nano_messages, "lost": self.link.get("lost"),
                    "rejected": rejected if any(k in self.link for k in ("crc_errors", "bad_length")) else None,
                    "rssi_dbm": self.link.get("rssi_dbm"), "health": dict(self.health), "nano_mode": self.nano_mode,
                    "status": self.link.get("status")}
            now = self.clock()
            counts = self._video_counts
            drone_fps = None
            if len(counts) >= 2 and counts[-1][0] - counts[0][0] >= 0.5:
                drone_fps = (counts[-1][1] - counts[0][1]) / (counts[-1][0] - counts[0][0])
            # fps: what the drone sends (decoded frames a mission second, from the runner's ticks);
            # shown_fps: what reached this page's server
            video = {"frames": self.video["frames"], "received": self.counters["frames"], "fps": drone_fps,
                     "shown_fps": self._fps.rate(now), "latency_s": self._latency, "age_s": self.video["age_s"]}
            world = (self.header.get("world") or {})
            start = world.get("start") or [0.0, 0.0]
            return {
                "mode": self.mode, "t": t, "version": self.version,
                "flight": {"where": self.header.get("where"), "scenario": self.header.get("scenario"),
                           "time_scale": self.header.get("time_scale")},
                "lidar": {"window_s": self.window_s, "distance": distance, "thresholds_cm": list(self.thresholds_cm),
                          "safety_cm": self.safety_cm,
                          "triggers": [[round(tt, 3), i, cm] for tt, i, cm, _ in self.triggers if lo is None or tt >= lo],
                          "safety": [[round(tt, 3), cm] for tt, cm in self.safety_events if lo is None or tt >= lo],
                          "now": distance[-1][1] if distance else None},
                "state": {"name": self.state, "since": self.state_t, "why": self.state_why,
                          "history": list(self.history)},
                "events": list(self.events),
                "nav": dict(self.nav),
                "link": link,
                "video": video,
                "top": {"start": list(start), "goal_x": world.get("goal_x"), "boxes": world.get("boxes") or [],
                        "estimate": [[round(x + start[0], 3), round(y + start[1], 3)] for x, y in _thin(self.est_path)],
                        "position": [round(self.odo.x + start[0], 3), round(self.odo.y + start[1], 3),
                                     round(self.odo.heading_deg, 1)],
                        "truth": [[round(x, 3), round(y, 3)] for x, y in _thin(self.truth_path)],
                        "seen": [[round(x + start[0], 3), round(y + start[1], 3)] for x, y in self.obstacles_seen],
                        "goal_m": (self.header.get("config") or {}).get("goal_m"),
                        "decision": None if self.decision_pose is None or self.decision is None else {
                            "x": round(self.decision_pose[0] + start[0], 3),
                            "y": round(self.decision_pose[1] + start[1], 3),
                            "heading_deg": self.decision_pose[2], "bearing_deg": self.decision.get("bearing_deg"),
                            "side": self.decision.get("side")}},
                "decision": self.decision,
                "pictures": {k: {"version": v["version"], "caption": v["caption"]} for k, v in self.pictures.items()},
                "operator": [list(entry) for entry in self.operator],
                "outcome": self.outcome,
                "errors": list(self.errors),
                "controls": self.on_command is not None,
            }

    # -- commands (server thread) ---------------------------------------------------------------------
    def command(self, name) -> str:
        """Hand the operator's ``name`` command to the flight; returns what was done.

        Raises ``ValueError`` naming ``command`` for anything but hover, land, emergency, and
        ``RuntimeError`` when this view has no flight to command (a replay) or its flight is over
        (the runner reads no command after the mission's end). Whether the mission obeys a command
        it was handed is its answer in the flight log, shown with the command (``operator``)."""
        if name not in COMMANDS:
            self.counters["commands_refused"] += 1
            raise ValueError(f"command: {str(name)[:40]!r} is not one of {', '.join(COMMANDS)}")
        if self.on_command is None:
            self.counters["commands_refused"] += 1
            raise RuntimeError("command: this view has no flight to command (replay)")
        with self._lock:
            over = self.outcome
        if over is not None:
            self.counters["commands_refused"] += 1
            raise RuntimeError(f"command: the flight is over ({over.get('outcome')}): nothing to command")
        self.on_command(name)
        self.counters["commands"] += 1
        return f"{name} submitted"


class _RateMeter:
    """Events per second over the last couple of seconds."""

    def __init__(self, span: float = 2.0):
        self.span = span
        self.times = collections.deque()

    def add(self, t: float) -> None:
        self.times.append(t)
        while self.times and self.times[0] < t - self.span:
            self.times.popleft()

    def rate(self, now: float):
        while self.times and self.times[0] < now - self.span:
            self.times.popleft()
        if len(self.times) < 2:
            return 0.0 if not self.times else None
        return (len(self.times) - 1) / max(1e-6, self.times[-1] - self.times[0])


def _append_point(path: list, p) -> None:
    if path and math.hypot(p[0] - path[-1][0], p[1] - path[-1][1]) < PATH_STEP_M:
        return
    path.append(p)
    if len(path) > MAX_PATH_POINTS:
        del path[1:-1:2]


def _thin(path: list, most: int = SENT_PATH_POINTS) -> list:
    """At most ``most`` points of ``path`` for the page (evenly spaced, the newest always in)."""
    if len(path) <= most:
        return path
    step = len(path) / (most - 1)
    return [path[int(i * step)] for i in range(most - 1)] + [path[-1]]


def _num(v, fmt: str) -> str:
    try:
        return format(float(v), fmt)
    except (TypeError, ValueError):
        return "?"
