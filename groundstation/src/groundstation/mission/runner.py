"""The runner: real I/O around the pure state machine, on a fixed-rate control loop.

Each tick (25 Hz by default) the runner turns what arrived into events -- the Nano's messages
(``Link.drain``), a new navdata packet, the results of its two workers -- gives them to
:class:`~groundstation.mission.machine.Mission` with a ``Tick``, and carries out the actions:
drone commands at once (``ARDrone`` repeats the last one every 30 ms), a Nano command and the
frame/vision work on worker threads so that the loop never waits (the frame of a trigger arrives
~400 ms after it; the vision takes a second or two).

Clock: the mission clock is ``(time.monotonic() - start) * time_scale`` seconds. ``time_scale`` is
1 in a real flight; a simulation slowed to ``--speed 0.5`` runs with 0.5, so that every timeout
of the mission is in simulated seconds.

Everything goes into the flight folder (``flightlog.py``): the log, the three trigger frames, the
decision (JSON and annotated picture), the trajectory picture and ``summary.json``.
"""

from __future__ import annotations

import json
import pathlib
import queue
import threading
import time

from ..errors import GroundStationError, LinkError, VideoError
from ..protocol import GetConfig, OpMode, SetMode
from . import pictures
from .config import MissionConfig
from .events import (Abort, CommandResult, DecisionResult, DroneCommand, Finished, FrameResult, LogEvent,
                     NanoCommand, NanoMessage, NavSample, RequestFrame, Tick, action_to_dict,
                     event_to_dict)
from .flightlog import FlightLog
from .machine import Mission
from .table import State

CONTROL_HZ = 25.0
FRAME_MAX_ERROR_S = 0.12   # simulated seconds: more than this from the trigger is a stalled video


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


class Runner:
    """Fly one mission with a ``groundstation.link.Link``, a ``groundstation.drone.ARDrone`` and a
    ``groundstation.vision.Analyzer``.

    Parameters
    ----------
    link, drone, analyzer
        Open link, connected drone, a fresh analyzer.
    out_dir : path
        The flight folder (created).
    config : MissionConfig
    time_scale : float
        Simulated seconds per wall second (1 for a real flight).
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

    def __init__(self, link, drone, analyzer, out_dir, *, config: MissionConfig | None = None,
                 time_scale: float = 1.0, truth=None, world=None, on_log=None, header=None,
                 rate_hz: float = CONTROL_HZ, vision_options=None):
        if not time_scale > 0:
            raise ValueError(f"time_scale: {time_scale!r} must be > 0")
        self.link, self.drone, self.analyzer = link, drone, analyzer
        self.out = pathlib.Path(out_dir)
        self.config = (config or MissionConfig()).validate()
        self.mission = Mission(self.config)
        self.scale = time_scale
        self.truth, self.world, self.on_log = truth, world, on_log
        self.period = 1.0 / rate_hz
        self.log = FlightLog(self.out)
        self.log.write("header", None, program="groundstation", config=self.config.as_dict(),
                       time_scale=time_scale, vision=vision_options or {}, **(header or {}))
        self._results: queue.Queue = queue.Queue()
        self._vision_jobs: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._t0 = None
        self._last_nav_seq = None
        self._last_nav_obj = None
        self.frames: dict = {}       # (cycle, index) -> frame record
        self.decisions: dict = {}    # cycle -> Decision
        self.truth_path: list = []
        self._scaled = ScaledClocks(time_scale, drone.selector.latency) if time_scale != 1.0 else None
        self.finished: Finished | None = None
        self._abort_requested = None

    # -- clock --------------------------------------------------------------------------------
    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.scale

    def to_mission(self, local: float) -> float:
        return (local - self._t0) * self.scale

    # -- public ---------------------------------------------------------------------------------
    def abort(self, reason: str = "operator abort") -> None:
        """Ask the mission to land (thread-safe; Ctrl-C in ``run``)."""
        self._abort_requested = reason

    def run(self, *, max_seconds: float | None = None) -> Finished:
        """Fly until the mission finishes; returns its :class:`Finished`. Ctrl-C lands the drone."""
        self._t0 = time.monotonic()
        worker = threading.Thread(target=self._vision_worker, name="mission-vision", daemon=True)
        worker.start()
        interrupts = 0
        next_tick = time.monotonic()
        try:
            while self.finished is None:
                try:
                    self._tick()
                    if max_seconds is not None and self.now() > max_seconds and self._abort_requested is None:
                        self.abort(f"mission longer than {max_seconds:g} s")
                    next_tick += self.period
                    delay = next_tick - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    else:
                        next_tick = time.monotonic()  # late (loaded machine): do not try to catch up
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
            try:
                self.drone.land(wait=False)
            except Exception:  # noqa: BLE001 - landing is all that matters now
                pass
            raise
        finally:
            self._stop.set()
            self._vision_jobs.put(None)
            worker.join(timeout=5.0)
            self._write_outputs()
            self.log.close()
        return self.finished

    # -- the loop ---------------------------------------------------------------------------------
    def _feed(self, event) -> None:
        fields = event_to_dict(event)
        del fields["t"]
        self.log.write("in", event.t, **fields)
        for action in self.mission.step(event):
            self._act(event.t, action)

    def _tick(self) -> None:
        if self._abort_requested is not None:
            reason, self._abort_requested = self._abort_requested, None
            self._feed(Abort(self.now(), reason))
        for item in self.link.drain():
            if self._scaled is not None:
                self._scaled.observe_nano(item.message, item.arrival)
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
        self._feed(Tick(t, self.drone.video.total, age))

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
            self.log.write("out", t, action="DroneCommand", command=action.command, roll=action.roll, pitch=action.pitch)
        if isinstance(action, DroneCommand):
            self._drone_command(action)
        elif isinstance(action, NanoCommand):
            threading.Thread(target=self._nano_command, args=(action,), name="mission-nano", daemon=True).start()
        elif isinstance(action, RequestFrame):
            self._vision_jobs.put(action)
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

    def _nano_command(self, c: NanoCommand) -> None:
        try:
            # GET_CONFIG: the Nano's CONFIG that answers it arrives as a NanoMessage like any other
            command = GetConfig() if c.command == "GET_CONFIG" else SetMode(mode=OpMode[c.mode])
            ack = self.link.send_command(command, timeout=0.5, retries=3)
            result = CommandResult(0.0, c.command, True, f"ack seq {ack.cmd_seq}")
        except GroundStationError as exc:
            result = CommandResult(0.0, c.command, False, str(exc))
        self._results.put(CommandResult(self.now(), result.command, result.ok, result.detail))

    # -- frames and vision (worker thread) --------------------------------------------------------
    def _vision_worker(self) -> None:
        from ..drone.client import match_frame

        while True:
            job = self._vision_jobs.get()
            if job is None or self._stop.is_set():
                return
            if isinstance(job, RequestFrame):
                try:
                    latency = self.drone.selector.latency
                    if self._scaled is None:
                        local = self.link.nano_to_local(job.time_ms)
                        match = match_frame(self.drone.video, self.drone.selector, local,
                                            timeout=latency + 2.0, max_error=FRAME_MAX_ERROR_S)
                    else:
                        match = self._scaled.match(self.drone.video, job.time_ms, timeout=latency + 2.0 / self.scale,
                                                   max_error=FRAME_MAX_ERROR_S / self.scale)
                    frame = match.frame
                    image = frame.image
                    self.analyzer.add(image, job.index)
                    name = frame_name(job.cycle, job.index)
                    pictures.write_png(self.out / name, image)
                    error_ms = match.error_s * 1000.0 * self.scale
                    record = {"cycle": job.cycle, "index": job.index, "trigger_time_ms": job.time_ms,
                              "measured_cm": job.measured_cm, "frame_number": frame.frame_number,
                              "timestamp_ms": frame.timestamp_ms, "error_ms": error_ms,
                              "candidates": match.candidates, "file": name}
                    self.frames[(job.cycle, job.index)] = record
                    self.log.write("frame", self.now(), **record)
                    self._results.put(FrameResult(self.now(), job.index, True, error_ms, frame.frame_number))
                    if job.index == 3:
                        self._decide(job.cycle)   # at once: the mission only waits for the DecisionResult
                except (GroundStationError, ValueError) as exc:
                    self.log.write("error", self.now(), what="frame", index=job.index, text=str(exc))
                    self._results.put(FrameResult(self.now(), job.index, False, reason=str(exc)))

    def _decide(self, cycle: int) -> None:
        try:
            decision = self.analyzer.decide()
        except (GroundStationError, ValueError) as exc:
            self.log.write("error", self.now(), what="vision", text=str(exc))
            self._results.put(DecisionResult(self.now(), "none", None, 0.0, f"vision failed: {exc}", cycle))
            return
        self.decisions[cycle] = decision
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
                                         float(decision.confidence), decision.reason, cycle))

    # -- outputs -------------------------------------------------------------------------------
    def _write_outputs(self) -> None:
        m = self.mission
        summary = {
            "outcome": self.finished.outcome if self.finished else "unfinished",
            "success": bool(self.finished and self.finished.success),
            "reason": self.finished.reason if self.finished else "",
            "final_state": m.state.value,
            "position_m": [round(m.odo.x, 3), round(m.odo.y, 3)],
            "cycles": m.cycle,
            "frames": list(self.frames.values()),
            "decisions": {str(c): {"side": d.side, "bearing_deg": d.bearing_deg, "confidence": float(d.confidence),
                                   "reason": d.reason} for c, d in self.decisions.items()},
            "link": self.link.stats if hasattr(self.link, "stats") else {},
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


class ScaledClocks:
    """Trigger-to-frame matching when the simulators run at ``scale`` x real time (``sim --speed``).

    ``Link.nano_to_local`` and the drone's ``FrameSelector`` assume that the Nano's and the drone's
    clocks run at the laptop's rate, which a slowed simulation breaks (both then run at ``scale``).
    Dividing their times by ``scale`` makes them run at the laptop's rate again; the same
    minimum-delay estimates (the link's and ``groundstation.drone.framesync``'s) then apply.
    """

    def __init__(self, scale: float, latency_wall_s: float):
        from ..drone.framesync import FrameSelector

        self.scale = scale
        self.selector = FrameSelector(latency_wall_s)
        self._nano_offset = None
        self._seen = set()
        self._lock = threading.Lock()

    def observe_nano(self, message, arrival: float) -> None:
        from ..protocol import Boot

        time_ms = getattr(message, "time_ms", None)
        if time_ms is None:
            return
        with self._lock:
            if isinstance(message, Boot):
                self._nano_offset = None
            d = arrival - time_ms / 1000.0 / self.scale
            self._nano_offset = d if self._nano_offset is None else min(self._nano_offset, d)

    def nano_to_local(self, time_ms: int) -> float:
        with self._lock:
            if self._nano_offset is None:
                raise LinkError("no message from the Nano yet: its clock is unknown")
            return time_ms / 1000.0 / self.scale + self._nano_offset

    def _proxies(self, buffer):
        out = []
        for f in buffer.snapshot():
            p = _ScaledFrame(f, int(round(f.timestamp_ms / self.scale)))
            if f.frame_number not in self._seen:
                self._seen.add(f.frame_number)
                self.selector.observe(p.timestamp_ms, f.arrival)
            out.append(p)
        return out

    def match(self, buffer, time_ms: int, *, timeout: float, max_error: float):
        from ..drone.framesync import FrameMatch

        local = self.nano_to_local(time_ms)
        deadline = time.monotonic() + timeout
        while True:
            frames = self._proxies(buffer)
            if self.selector.is_final(frames, local) or time.monotonic() > deadline:
                break
            time.sleep(0.02)
        m = self.selector.select(frames, local)
        if m is None:
            raise VideoError(f"no video frame to match time {local:.3f}")
        if abs(m.error_s) > max_error:
            raise VideoError(f"the nearest video frame was captured {m.error_s * 1000 * self.scale:+.0f} ms (simulated) "
                             "from the trigger: video stalled or the time is outside the buffer")
        return FrameMatch(m.frame.frame, m.capture_time, m.error_s, m.candidates)


class _ScaledFrame:
    __slots__ = ("frame", "timestamp_ms")

    def __init__(self, frame, timestamp_ms):
        self.frame, self.timestamp_ms = frame, timestamp_ms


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


__all__ = ["Runner", "nav_sample", "frame_name", "CONTROL_HZ", "State", "LinkError", "VideoError"]
