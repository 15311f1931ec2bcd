"""The runner: threads and I/O around the pure state machine, on a fixed-rate control loop.

Each tick (25 Hz by default) the runner turns what arrived into events -- events submitted from
other threads (:meth:`Runner.submit`: the operator, Ctrl-C), the Nano's messages (``Link.drain``),
a new navdata packet, the results of the vision worker and of Nano commands -- gives them to
:class:`~groundstation.mission.machine.Mission` with a ``Tick``, and carries out the actions:

- ``DroneCommand`` at once (``ARDrone`` repeats the last one every 30 ms);
- ``NanoCommand`` on a short-lived thread through ``link.commander`` (its ``CommandResult`` comes
  back as an event; a GET_CONFIG's CONFIG arrives like any message of the Nano);
- ``RequestFrame`` on the vision worker, with the local capture time of its TRIGGER (the session
  estimated it when the TRIGGER arrived): the worker picks the frame (``frame_for``), adds it to
  the analyzer and, after frame 3, decides at once and posts the ``DecisionResult``.

While the mission cruises (``Mission.watch_limits``), the runner also asks the watch worker for
the frame taken each time the odometry has flown ``MissionConfig.watch_step_m`` farther; the
worker follows its corners (``vision.watch.CruiseWatch``) and posts a ``CameraSighting`` for
each: what the camera sees in the hull's way beside the LIDAR's beam.

Clock: injected (``groundstation.clock.FlightClock`` in a real flight). Its ``rate`` is 1 for real
hardware; the rig injects a clock of its own for a slowed simulation, and every timeout of the
mission is then in simulated seconds. The runner itself knows nothing of simulation.

Everything goes into the flight folder (``flightlog.py``): the log, the three trigger frames, the
decision (JSON and annotated picture), the trajectory picture and ``summary.json``. Subscribers
(:meth:`Runner.subscribe`) see every log record and, if they ask, every decoded video frame.
"""

from __future__ import annotations

import array
import collections
import dataclasses
import json
import logging
import pathlib
import queue
import sys
import threading
import time

from ..clock import FlightClock
from ..sched import ask_realtime, ask_short_slice, drop_realtime, shorten_switch_interval
from ..errors import GroundStationError, LinkError, VideoError
from ..protocol import GetConfig, OpMode, SetConfig, SetMode, Trigger
from . import pictures
from .config import NANO_FIELDS, MissionConfig
from .events import (Abort, CameraSighting, CommandResult, DecisionResult, DroneCommand, Finished, FrameResult,
                     LogEvent,
                     NanoCommand, NanoMessage, NavSample, RequestFrame, Tick, action_to_dict, event_to_dict)
from .flightlog import FlightLog
from .machine import Mission
from .table import State

CONTROL_HZ = 25.0
FRAME_MAX_ERROR_S = 0.12   # mission seconds: more than this from the trigger is a stalled video
FRAME_WAIT_S = 2.0         # mission seconds beyond the video latency to wait for a trigger's frame
REALTIME_LATE_TICKS = 3    # ticks late in a row after which the loop gives its real-time policy back (sched)
STATUS_PERIOD_S = 1.0      # mission seconds between "link" and "attitude" records: what a replay shows of them

_log = logging.getLogger(__name__)

# The Nano commands the mission may ask for: NanoCommand.command -> the downlink message.
NANO_COMMANDS = {
    "SET_MODE": lambda c: SetMode(mode=OpMode[c.mode]),
    "GET_CONFIG": lambda c: GetConfig(),
    "SET_CONFIG": lambda c: SetConfig(**dict(zip(NANO_FIELDS, c.config))),
}


def frame_name(cycle: int, index: int) -> str:
    return f"trigger{index}.png" if cycle == 1 else f"cycle{cycle}_trigger{index}.png"


def decision_name(cycle: int, ext: str) -> str:
    return f"decision.{ext}" if cycle == 1 else f"cycle{cycle}_decision.{ext}"


def nav_sample(nav, t: float) -> NavSample | None:
    """A NavSample from a ``groundstation.drone`` Navdata packet (None without its demo option)."""
    from ..drone.navdata import DroneState

    demo = nav.demo
    if demo is None:
        return None
    control = demo.control_state
    name = control.name if hasattr(control, "name") else str(control)
    return NavSample(t=t, sequence=int(nav.sequence), control=name, battery_pct=float(demo.battery_percent),
                     altitude_m=float(demo.altitude_m), vx=float(demo.vx), vy=float(demo.vy),
                     psi_deg=float(demo.psi_deg),
                     emergency=bool(nav.has(DroneState.EMERGENCY) or nav.has(DroneState.CUTOUT)),
                     battery_low=bool(nav.has(DroneState.BATTERY_LOW)))


@dataclasses.dataclass(frozen=True)
class FrameJob:
    """A ``RequestFrame`` for the vision worker, with its TRIGGER's local capture time
    (``time.monotonic``; None when the Nano's clock was unknown) and the laptop time the TRIGGER
    arrived (what ``MissionConfig.frame_selection = "newest"`` chooses by; None if unknown)."""

    request: RequestFrame
    local_time: float | None
    arrival_time: float | None = None


@dataclasses.dataclass(frozen=True)
class WatchJob:
    """A frame for the cruise watch: the one captured at ``local_time`` (``time.monotonic``), when the
    odometry read ``x`` (m) at ``vx`` (m/s), in the cruise that began at mission time ``cruise_t``;
    what to look for: ``Mission.watch_limits``."""

    local_time: float
    x: float
    vx: float
    cruise_t: float
    within_m: float
    half_width_m: float
    series: int = 0        # the frames of one steady, straight flight: a new series starts the tracks again


class Runner:
    """Fly one mission with a ``groundstation.link.Link``, a ``groundstation.drone.ARDrone`` and a
    ``groundstation.vision.Analyzer``. Built by ``groundstation.app.build_flight``.

    Parameters
    ----------
    link, drone, analyzer
        Open link, connected drone, a fresh analyzer.
    out_dir : path
        The flight folder (created).
    config : MissionConfig
    clock : FlightClock, optional
        The mission clock (``rate``, ``start``, ``now``, ``to_mission``, ``local_seconds``);
        a real-time :class:`~groundstation.clock.FlightClock` by default.
    truth : callable, optional
        ``truth() -> dict`` with the simulated drone's true ``x``, ``y`` (simulation only); logged.
    world : dict, optional
        What the trajectory picture draws besides the flight: ``{"boxes": [...], "start": (x, y),
        "goal_x": ...}`` in world coordinates (simulation), see ``pictures.trajectory``.
    on_log : callable, optional
        ``on_log(t, LogEvent)`` for progress on the console.
    header : dict, optional
        Extra fields for the log's header (where the flight ran).
    """

    def __init__(self, link, drone, analyzer, out_dir, *, config: MissionConfig | None = None, clock=None,
                 truth=None, world=None, on_log=None, header=None, rate_hz: float = CONTROL_HZ,
                 vision_options=None):
        self.link, self.drone, self.analyzer = link, drone, analyzer
        self.clock = clock if clock is not None else FlightClock()
        self.out = pathlib.Path(out_dir)
        self.config = (config or MissionConfig()).validate()
        self.mission = Mission(self.config)
        self.truth, self.world, self.on_log = truth, world, on_log
        self.period = 1.0 / rate_hz
        self._record_subscribers: list = []
        self._frame_subscribers: list = []
        self._pending_records: collections.deque = collections.deque()
        self.subscriber_errors = 0
        self.log = FlightLog(self.out, on_record=self._note_record)
        self.log.write("header", None, program="groundstation", config=self.config.as_dict(),
                       time_scale=self.clock.rate, vision=vision_options or {}, **(header or {}))
        self._results: queue.Queue = queue.Queue()
        self._submitted: queue.Queue = queue.Queue()
        self._vision_jobs: queue.Queue = queue.Queue()
        self._watch_jobs: queue.Queue = queue.Queue()
        self._watch_cruise = None        # cruise_t of the cruise being watched (runner thread), None: none
        self._watch_series = 0           # the current series of watch frames (a steady stretch of a cruise)
        self._watch_x = None             # odometry x of its last watch frame
        self.watch_errors = 0
        self._stop = threading.Event()
        self._last_nav_obj = None
        self._last_status_t = None
        self._last_frame_number = None
        self._trigger_local: dict = {}   # TRIGGER time_ms -> its local capture time (runner thread)
        self._last_drone_error: str | None = None
        self._added: dict = {}           # cycle -> indexes of the frames the analyzer holds (worker)
        self.frames: dict = {}           # (cycle, index) -> frame record
        self.decisions: dict = {}        # cycle -> Decision
        self.truth_path: list = []
        self.finished: Finished | None = None
        # per tick that slept: seconds from the end of its sleep to the loop running again (benchmarks read it)
        self.wake_late_s = array.array("d")

    # -- clock --------------------------------------------------------------------------------
    def now(self) -> float:
        """Mission seconds."""
        return self.clock.now()

    def to_mission(self, local: float) -> float:
        return self.clock.to_mission(local)

    # -- public ---------------------------------------------------------------------------------
    def submit(self, event) -> None:
        """Feed ``event`` (``Abort``, ``Operator``, ...) to the mission at the next tick; thread-safe.

        Its time is set to the mission time of that tick (whatever ``t`` it carries), so that the
        log, and a replay of it, see events in the order the mission did. ``ValueError`` for
        anything that is not an event of ``groundstation.mission.events``."""
        if not (dataclasses.is_dataclass(event) and not isinstance(event, type)
                and any(f.name == "t" for f in dataclasses.fields(event))):
            raise ValueError(f"event: {event!r} is not a mission event (a dataclass with a time t)")
        self._submitted.put(event)

    def abort(self, reason: str = "operator abort") -> None:
        """Ask the mission to land (thread-safe; Ctrl-C in ``run``)."""
        self.submit(Abort(0.0, reason))

    def subscribe(self, on_record=None, *, on_frame=None):
        """Watch the flight: ``on_record(record)`` with every flight-log record (a dict, to be read,
        not changed) as it is written, starting with the header; ``on_frame(image, capture_t)``
        with each decoded video frame from the newest at the time of subscribing on (``numpy`` BGR
        (H, W, 3) uint8; its capture time in mission seconds, None before the video's clock is
        known); a frame whose picture the decoder has already released is skipped rather than
        decoded again on the runner's thread.

        Both are called on the runner's thread, between ticks: they must return quickly. An
        exception from one is caught, counted (``subscriber_errors``) and logged, never raised
        into the runner. Returns a function that ends the subscription. Nothing is decoded for
        frames while nobody subscribes to them.
        """
        if on_record is None and on_frame is None:
            raise ValueError("on_record: give on_record, on_frame or both")
        for name, fn in (("on_record", on_record), ("on_frame", on_frame)):
            if fn is not None and not callable(fn):
                raise ValueError(f"{name}: {fn!r} is not callable")
        if on_record is not None:
            header = self._header_record()
            if header is not None:
                self._pending_records.append((on_record, header))
            self._record_subscribers.append(on_record)
        if on_frame is not None:
            if not self._frame_subscribers:
                self._last_frame_number = None
            self._frame_subscribers.append(on_frame)

        def unsubscribe():
            for subs, fn in ((self._record_subscribers, on_record), (self._frame_subscribers, on_frame)):
                if fn is not None and fn in subs:
                    subs.remove(fn)

        return unsubscribe

    def run(self, *, max_seconds: float | None = None) -> Finished:
        """Fly until the mission finishes; returns its :class:`Finished`. Ctrl-C lands the drone."""
        self.clock.start()
        worker = threading.Thread(target=self._vision_worker, name="mission-vision", daemon=True)
        worker.start()
        watcher = threading.Thread(target=self._watch_worker, name="mission-watch", daemon=True)
        watcher.start()
        interrupts = 0
        overtime = False
        late_ticks, worst_late = 0, 0.0
        ticks = 0
        # woken on time on a busy laptop (a browser on the dashboard, the vision): docs/benchmarks/dashboard.md
        prompt = ask_short_slice()
        # ... and handed the interpreter's lock within a millisecond of asking (groundstation.sched)
        switch_interval = shorten_switch_interval()
        realtime = ask_realtime()
        _log.info("runner: mission started at %g Hz, flight folder %s; control loop %s; the interpreter's lock "
                  "is handed over within %g ms", 1.0 / self.period, self.out,
                  "real-time (SCHED_FIFO)" if realtime else
                  "normal priority, short time slice" if prompt else "normal priority (the system's time slice)",
                  sys.getswitchinterval() * 1000.0)
        late_in_a_row = 0
        next_tick = time.monotonic()
        try:
            while self.finished is None:
                try:
                    with self.log.batch():   # one write of the file per tick: groundstation.sched says why
                        self._tick()
                        self._deliver_to_subscribers()
                    if max_seconds is not None and not overtime and self.now() > max_seconds:
                        overtime = True
                        self.abort(f"mission longer than {max_seconds:g} s")
                    ticks += 1
                    next_tick += self.period
                    delay = next_tick - time.monotonic()
                    if delay > 0:
                        late_in_a_row = 0
                        time.sleep(delay)
                        # how late the loop runs again: a core and the interpreter's lock (groundstation.sched)
                        self.wake_late_s.append(time.monotonic() - next_tick)
                    else:
                        late_ticks += 1  # counted here, one summary line at the end
                        worst_late = max(worst_late, -delay)
                        next_tick = time.monotonic()  # late (loaded machine): do not try to catch up
                        late_in_a_row += 1
                        if realtime and late_in_a_row >= REALTIME_LATE_TICKS:
                            drop_realtime()    # its work no longer fits the period: never hold a core
                            realtime = False
                            _log.warning("runner: %d ticks late in a row: the control loop leaves the real-time "
                                         "policy", late_in_a_row)
                except KeyboardInterrupt:
                    interrupts += 1
                    if interrupts == 1:
                        self.abort("operator abort (Ctrl-C): landing; Ctrl-C again to cut the loop")
                    else:
                        self._say(None, LogEvent("abort", "second Ctrl-C: land command sent, leaving"))
                        self.drone.land(wait=False)
                        self.finished = Finished("aborted", False, "operator abort, loop left")
                        break
        except BaseException as exc:
            # A fault of the ground station itself must not leave the drone flying on its last command.
            self.log.write("error", None, what="runner", text=f"{type(exc).__name__}: {exc}")
            _log.error("runner: stopped by %s: %s; landing", type(exc).__name__, exc)
            try:
                self.drone.land(wait=False)
            except Exception:  # noqa: BLE001 - landing is all that matters now
                pass
            raise
        finally:
            if realtime:
                drop_realtime()    # the outputs (pictures) below are no control loop
            sys.setswitchinterval(switch_interval)
            self._stop.set()
            self._vision_jobs.put(None)
            self._watch_jobs.put(None)
            worker.join(timeout=5.0)
            if worker.is_alive():
                _log.warning("runner: the vision worker did not stop within 5 s")
            watcher.join(timeout=2.0)
            if late_ticks:
                _log.warning("runner: %d of %d control ticks late (worst %.0f ms behind)", late_ticks, ticks,
                             worst_late * 1000.0)
            self._write_outputs()
            self.log.close()
            self._deliver_to_subscribers()
            f = self.finished
            if f is not None:
                _log.log(logging.INFO if f.success else logging.WARNING, "runner: mission over: %s (%s)",
                         f.outcome, f.reason)
        return self.finished

    # -- the loop ---------------------------------------------------------------------------------
    def _feed(self, event) -> None:
        fields = event_to_dict(event)
        del fields["t"]
        self.log.write("in", event.t, **fields)
        for action in self.mission.step(event):
            self._act(event.t, action)

    def _tick(self) -> None:
        while True:
            try:
                event = self._submitted.get_nowait()
            except queue.Empty:
                break
            self._feed(dataclasses.replace(event, t=self.now()))
        for item in self.link.drain():
            if isinstance(item.message, Trigger):
                self._remember_trigger(item)
            self._feed(NanoMessage(self.to_mission(item.arrival), item.message))
        nav = self.drone.navdata
        if nav is not None and nav is not self._last_nav_obj:
            self._last_nav_obj = nav
            sample = nav_sample(nav, self.now())
            if sample is not None:
                self._feed(sample)
        while True:
            try:
                event = self._results.get_nowait()
            except queue.Empty:
                break
            self._feed(event)
        t = self.now()
        latest = self.drone.video.latest()
        age = None if latest is None else max(0.0, t - self.to_mission(latest.arrival))
        if self.truth is not None:
            pose = self.truth()
            if pose:
                self.truth_path.append((t, pose["x"], pose["y"]))
                self.log.write("truth", t, pose=pose)
        if self._last_status_t is None or t - self._last_status_t >= STATUS_PERIOD_S:
            self._last_status_t = t
            self._log_status(t, nav)
        self._feed(Tick(t, self.drone.video.total, age))
        self._plan_watch()

    def _plan_watch(self) -> None:
        """A watch frame each ``watch_step_m`` flown while the mission cruises steadily (the module's text)."""
        m = self.mission
        limits = m.watch_limits()
        if limits is None:
            self._watch_cruise = None
            return
        if self._watch_cruise != m.since:   # a new cruise, or the same one steady again: a new series
            self._watch_cruise, self._watch_x = m.since, None
            self._watch_series += 1
        if self._watch_x is not None and m.odo.x - self._watch_x < m.cfg.watch_step_m:
            return
        self._watch_x = m.odo.x
        self._watch_jobs.put(WatchJob(time.monotonic(), m.odo.x, m.odo.vx, m.since, *limits,
                                      series=self._watch_series))

    def _log_status(self, t: float, nav) -> None:
        """The link's counters and the drone's attitude, about once a second: the state machine
        needs neither, but the operator's page of a replay does (``groundstation.view``)."""
        try:
            stats = self.link.stats
        except Exception:  # noqa: BLE001 - a link without counters: nothing to log
            stats = None
        if isinstance(stats, dict):
            counts = {k: v for k, v in stats.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
            if counts:
                self.log.write("link", t, **counts)
        demo = getattr(nav, "demo", None)
        if demo is not None:
            try:
                self.log.write("attitude", t, pitch_deg=float(demo.theta_deg), roll_deg=float(demo.phi_deg),
                               yaw_deg=float(demo.psi_deg), vz=float(demo.vz))
            except (AttributeError, TypeError, ValueError):
                pass   # a navdata packet without its demo option

    def _remember_trigger(self, item) -> None:
        self._trigger_local[item.message.time_ms] = (item.local_time, item.arrival)
        while len(self._trigger_local) > 16:
            self._trigger_local.pop(next(iter(self._trigger_local)))

    def _say(self, t, ev: LogEvent) -> None:
        if self.on_log is not None:
            self.on_log(t, ev)

    def _act(self, t: float, action) -> None:
        if isinstance(action, LogEvent):
            self.log.write("log", t, what=action.kind, text=action.text, data=action.data)
            self._say(t, action)
            return
        if not (isinstance(action, DroneCommand) and action.command in ("move", "hover")):
            self.log.write("out", t, **action_to_dict(action))
        elif isinstance(action, DroneCommand):
            # 25 a second: logged, but compactly
            self.log.write("out", t, action="DroneCommand", command=action.command, roll=action.roll,
                           pitch=action.pitch)
        if isinstance(action, DroneCommand):
            self._drone_command(action)
        elif isinstance(action, NanoCommand):
            threading.Thread(target=self._nano_command, args=(action,), name="mission-nano", daemon=True).start()
        elif isinstance(action, RequestFrame):
            local, arrival = self._trigger_local.get(action.time_ms, (None, None))
            self._vision_jobs.put(FrameJob(action, local, arrival))
        elif isinstance(action, Finished):
            self.finished = action
            self.log.write("summary", t, outcome=action.outcome, success=action.success, reason=action.reason)

    def _drone_command(self, c: DroneCommand) -> None:
        d = self.drone
        try:
            if c.command == "move":
                d.move(roll=c.roll, pitch=c.pitch, gaz=c.gaz, yaw=c.yaw)
            elif c.command == "hover":
                d.hover()
            elif c.command == "takeoff":
                d.flat_trim()
                d.takeoff(wait=False)
            elif c.command == "land":
                d.land(wait=False)
            elif c.command == "emergency":
                d.emergency()
        except GroundStationError as exc:
            self.log.write("error", self.now(), what="drone", text=str(exc))
            if str(exc) != self._last_drone_error:  # move runs every tick: once per cause
                _log.warning("runner: drone command %s failed: %s", c.command, exc)
            self._last_drone_error = str(exc)

    def _nano_command(self, c: NanoCommand) -> None:
        make = NANO_COMMANDS.get(c.command)
        try:
            if make is None:
                raise ValueError(f"command: {c.command!r} is not one of {', '.join(NANO_COMMANDS)}")
            outcome = self.link.commander.send(make(c), timeout=0.5, retries=3)
            ok, detail = outcome.ok, outcome.detail
        except (GroundStationError, ValueError, KeyError) as exc:
            ok, detail = False, str(exc)
        self._results.put(CommandResult(self.now(), c.command, ok, detail))

    # -- subscribers (runner thread) -----------------------------------------------------------
    def _header_record(self):
        try:
            with open(self.out / "flight.jsonl", encoding="utf-8") as f:
                return json.loads(f.readline())
        except (OSError, ValueError):
            return None

    def _note_record(self, record) -> None:
        # any thread (the worker writes frame and decision records): handed to the runner's thread
        if self._record_subscribers:
            for fn in list(self._record_subscribers):
                self._pending_records.append((fn, record))

    def _deliver_to_subscribers(self) -> None:
        pending = self._pending_records
        while pending:
            fn, record = pending.popleft()
            self._call_subscriber(fn, record)
        if self._frame_subscribers:
            self._deliver_frames()

    def _deliver_frames(self) -> None:
        selector = getattr(self.drone, "selector", None)
        frames = self.drone.video.snapshot()
        if self._last_frame_number is None and frames:
            frames = frames[-1:]     # a new subscription starts with the newest frame, not the ring's backlog
        for frame in frames:
            if self._last_frame_number is not None and frame.frame_number <= self._last_frame_number:
                continue
            self._last_frame_number = frame.frame_number
            if not getattr(frame, "is_hot", True):
                continue             # its picture was released: re-decoding it costs more than it is worth
            try:
                image = frame.image
            except GroundStationError as exc:
                self.log.write("error", self.now(), what="video", text=str(exc))
                continue
            capture = None if selector is None else selector.capture_time(frame.timestamp_ms)
            t = None if capture is None else self.to_mission(capture)
            for fn in list(self._frame_subscribers):
                self._call_subscriber(fn, image, t)

    def _call_subscriber(self, fn, *args) -> None:
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - a watcher's bug must not reach the flight
            self.subscriber_errors += 1
            if self.subscriber_errors <= 3:
                _log.warning("a subscriber of the runner failed (%s: %s); the flight goes on",
                             type(exc).__name__, exc)

    # -- frames and vision (worker thread) --------------------------------------------------------
    def _vision_worker(self) -> None:
        warm_up = getattr(self.analyzer, "warm_up", None)
        if warm_up is not None:
            warm_up()   # during the preflight and the take-off, not on frame 1
        while True:
            job = self._vision_jobs.get()
            if job is None or self._stop.is_set():
                return
            ok = self._frame_job(job)
            request = job.request
            added = self._added.setdefault(request.cycle, set())
            if ok:
                added.add(request.index)
            if ok and request.index == 3 and added >= {1, 2, 3}:
                self._decide(request.cycle)   # at once: the mission only waits for the DecisionResult

    def _watch_worker(self) -> None:
        """The cruise watch's thread: its own, so that a trigger's frame never waits behind it."""
        from ..vision.watch import CruiseWatch

        analyzer = self.analyzer
        watch = CruiseWatch(getattr(analyzer, "camera", None), hfov_deg=getattr(analyzer, "hfov_deg", 62.0))
        series = None
        while True:
            job = self._watch_jobs.get()
            if job is None or self._stop.is_set():
                return
            if job.series != self._watch_series:
                continue    # that stretch of the cruise is over: nothing to say of it
            if job.series != series:
                watch.reset()
                series = job.series
            try:
                sighting, frame_number = self._watch_frame(watch, job)
            except (GroundStationError, ValueError) as exc:   # no frame, a bad one: this series is lost, not the watch
                self.watch_errors += 1
                if self.watch_errors <= 3:
                    self.log.write("error", self.now(), what="watch", text=str(exc))
                    _log.warning("runner: cruise watch: %s", exc)
                watch.reset()
                continue
            except Exception as exc:   # noqa: BLE001 -- a bug: the flight must not go on blind beside its beam
                text = f"{type(exc).__name__}: {exc}"
                self.log.write("error", self.now(), what="watch", text=text)
                _log.error("runner: the cruise watch failed: %s; landing", text)
                self.abort(f"the cruise watch failed ({text}): landing")
                return
            if sighting is not None:
                self._results.put(CameraSighting(self.now(), job.cruise_t, sighting.blocked, sighting.points,
                                                 sighting.nearest_m, sighting.left_m, sighting.right_m,
                                                 sighting.tracks, job.within_m, frame_number))

    def _watch_frame(self, watch, job: WatchJob):
        from ..drone.client import match_frame

        clock = self.clock
        match = match_frame(self.drone.video, self.drone.selector, job.local_time,
                            timeout=self.drone.selector.latency + clock.local_seconds(FRAME_WAIT_S),
                            max_error=clock.local_seconds(FRAME_MAX_ERROR_S))
        # the odometry at the frame's capture rather than at the request (the match is within a frame)
        x = job.x + job.vx * match.error_s * clock.rate
        return watch.add(match.frame.image, x, half_width_m=job.half_width_m, within_m=job.within_m), \
            match.frame.frame_number

    def _frame_job(self, job: FrameJob) -> bool:
        from ..drone.client import match_frame

        request = job.request
        clock = self.clock
        try:
            if self.config.frame_selection == "newest":
                match = self._newest_frame(job)
            else:
                if job.local_time is None:
                    raise LinkError(f"TRIGGER {request.index}: the Nano's clock is unknown, no frame can be matched")
                latency = self.drone.selector.latency
                match = match_frame(self.drone.video, self.drone.selector, job.local_time,
                                    timeout=latency + clock.local_seconds(FRAME_WAIT_S),
                                    max_error=clock.local_seconds(FRAME_MAX_ERROR_S))
            frame = match.frame
            image = frame.image
            if request.index == 1:
                self._added[request.cycle] = set()
            self.analyzer.add(image, request.index, lidar_cm=request.measured_cm)   # the LIDAR anchors the depth scale
            name = frame_name(request.cycle, request.index)
            pictures.write_png(self.out / name, image)
            error_ms = match.error_s * 1000.0 * clock.rate
            record = {"cycle": request.cycle, "index": request.index, "trigger_time_ms": request.time_ms,
                      "measured_cm": request.measured_cm, "frame_number": frame.frame_number,
                      "timestamp_ms": frame.timestamp_ms, "error_ms": error_ms,
                      "candidates": match.candidates, "file": name}
            self.frames[(request.cycle, request.index)] = record
            self.log.write("frame", self.now(), **record)
            self._results.put(FrameResult(self.now(), request.index, True, error_ms, frame.frame_number))
            return True
        except (GroundStationError, ValueError) as exc:
            self.log.write("error", self.now(), what="frame", index=request.index, text=str(exc))
            _log.warning("runner: no frame for TRIGGER %d: %s", request.index, exc)
            self._results.put(FrameResult(self.now(), request.index, False, reason=str(exc)))
            return False

    def _newest_frame(self, job: FrameJob):
        """The paper's selection: the newest frame decoded when the TRIGGER arrived (no clock needed);
        ``VideoError`` when none had been, or when that one is older than ``video_stall_s``."""
        index = job.request.index
        if job.arrival_time is None:
            raise LinkError(f"TRIGGER {index}: its arrival time is unknown, the newest frame cannot be chosen")
        match = self.drone.selector.newest(self.drone.video.snapshot(), job.arrival_time, job.local_time)
        if match is None:
            raise VideoError(f"TRIGGER {index}: no video frame had been decoded when it arrived")
        age = job.arrival_time - match.frame.arrival
        if age > self.clock.local_seconds(self.config.video_stall_s):
            raise VideoError(f"TRIGGER {index}: the newest video frame had arrived {age:.1f} s before it "
                             "(video stalled)")
        return match

    def _decide(self, cycle: int) -> None:
        started = time.monotonic()
        try:
            # The drone's offset from its line (positive left) breaks a near-tie of the mirror-exact
            # vision toward the shorter way round; it is logged with the decision for the replay.
            m = self.mission
            decision = self.analyzer.decide(offset_from_line_m=float(m.odo.y - m.line_y))
        except Exception as exc:   # noqa: BLE001 -- whatever fails, the vision thread lives and the mission gets "none"
            text = str(exc) if isinstance(exc, (GroundStationError, ValueError)) else f"{type(exc).__name__}: {exc}"
            self.log.write("error", self.now(), what="vision", text=text)
            _log.error("vision: the decision of cycle %d failed: %s", cycle, text)
            self._results.put(DecisionResult(self.now(), "none", None, 0.0, f"vision failed: {text}", cycle))
            return
        self.decisions[cycle] = decision
        _log.info("vision: cycle %d decided %s in %.0f ms", cycle, getattr(decision, "side", "?"),
                  (time.monotonic() - started) * 1000.0)
        self.log.write("decision", self.now(), cycle=cycle, **decision.as_dict(points=False))
        try:
            from ..vision import write_annotation
            frame3 = self.frames.get((cycle, 3))
            if frame3 is not None:
                image = pictures.read_png(self.out / frame3["file"])
                write_annotation(self.out / decision_name(cycle, "png"), image, decision)
            (self.out / decision_name(cycle, "json")).write_text(decision.to_json(indent=1))
        except (GroundStationError, ValueError, OSError) as exc:
            self.log.write("error", self.now(), what="annotation", text=str(exc))
        self._results.put(DecisionResult(self.now(), decision.side, decision.bearing_deg,
                                         float(decision.confidence), decision.reason, cycle,
                                         getattr(decision, "probe_side", "none")))

    # -- outputs -------------------------------------------------------------------------------
    def _write_outputs(self) -> None:
        m = self.mission
        decisions = self.decisions
        summary = {
            "outcome": self.finished.outcome if self.finished else "unfinished",
            "success": bool(self.finished and self.finished.success),
            "reason": self.finished.reason if self.finished else "",
            "final_state": m.state.value,
            "position_m": [round(m.odo.x, 3), round(m.odo.y, 3)],
            "cycles": m.cycle,
            "frames": list(self.frames.values()),
            "decisions": {str(c): {"side": d.side, "bearing_deg": d.bearing_deg, "confidence": float(d.confidence),
                                   "reason": d.reason} for c, d in decisions.items()},
            "link": self.link.stats if hasattr(self.link, "stats") else {},
            "subscriber_errors": self.subscriber_errors,
        }
        self.summary = summary
        try:
            (self.out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
        except OSError as exc:
            self.log.write("error", None, what="summary", text=str(exc))
        try:
            pictures.trajectory(self.out / "trajectory.png", m.path, truth=self.truth_path, world=self.world,
                                events=_events_for_picture(self.out), config=self.config)
        except Exception as exc:  # noqa: BLE001 - a picture that fails is not a failed flight
            self.log.write("error", None, what="trajectory", text=f"{type(exc).__name__}: {exc}")
        try:
            from .export import write_timeseries

            write_timeseries(self.out)
        except Exception as exc:  # noqa: BLE001 - a picture that fails is not a failed flight
            self.log.write("error", None, what="timeseries", text=f"{type(exc).__name__}: {exc}")


def _events_for_picture(folder) -> list[dict]:
    events = []
    try:
        with open(pathlib.Path(folder) / "flight.jsonl", encoding="utf-8") as f:
            for line in f:
                rec = json.loads(line)
                if rec.get("kind") == "log" and rec.get("what") in ("trigger", "decision", "safety", "state"):
                    events.append(rec)
    except (OSError, json.JSONDecodeError):
        pass
    return events


__all__ = ["Runner", "FrameJob", "NANO_COMMANDS", "nav_sample", "frame_name", "CONTROL_HZ", "State", "LinkError",
           "VideoError"]
