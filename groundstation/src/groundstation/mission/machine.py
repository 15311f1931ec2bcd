"""The mission state machine: pure (no I/O, no threads, no clock of its own).

``Mission(config).step(event) -> list[action]``. Events (``events.py``) carry their time; the
actions say what to do: drone commands, a Nano command, which frame to fetch for the vision, log
lines, and the end of the mission. The runner (``runner.py``) turns real I/O into events and
actions into I/O; the tests and the replay feed scripted or logged events.

The current state is one value (:class:`State`); each state is one handler (``states.py``) with
enter / on_event / on_tick / exit, and every change of state is a row of the table in
``table.py`` (printed in docs/flying.md). What the machine itself does with an event, before the
state's handler sees it, is keep what the flight knows up to date: the odometry, the Nano's mode,
its configuration and clock, the latest valid range, the approach's frames and decision. On each
tick it checks the failsafes of the table's groups (navdata, battery, the link, the LIDAR, the
video) before the state's own ``on_tick``.

The flight (paper, sections 3.1 and 3.4)::

    PREFLIGHT -> TAKEOFF -> CRUISE --TRIGGER 1, 2 (frames fetched and analysed as they come)-->
    --TRIGGER 3 (the Nano goes PASSIVE)--> BRAKE_FOR_DECISION -> DECIDE -> SIDESTEP -> PASS -> REARM
    -> CRUISE -> ... -> BRAKE_FOR_GOAL -> LAND -> DONE

The Nano's configuration is the truth: the mission asks for it (GET_CONFIG) in PREFLIGHT, refuses
to take off when it cannot work (:func:`~groundstation.mission.config.check_nano_config`), and
derives from it the preflight clear distance, the missed-trigger distance and the retry back-off.
"""

from __future__ import annotations

import dataclasses

from ..protocol import LAYOUT_HASH, PROTOCOL_VERSION, Boot, Config, Distance, DistFlag, Health, Mode, OpMode, \
    Safety, Trigger
from .config import (FACTORY_NANO_CONFIG, MissionConfig, check_nano_config, max_cruise_speed, missed_trigger_cm,
                     nano_fields, preflight_clear_cm, retry_clear_cm)
from .events import (Abort, CameraSighting, CommandResult, DecisionResult, DroneCommand, Finished, FrameResult,
                     LogEvent, NanoMessage, NavSample, Operator, Tick)
from .navigation import Odometry, velocity_command
from .states import HANDLERS, Manoeuvre
from .table import FLYING, HOLD_LIDAR, LIDAR_WATCHED, LINK_WATCHED, NAVDATA_WATCHED, State, allowed

BAD_LIDAR_FLAGS = DistFlag.STALE | DistFlag.SENSOR_FAULT
FLYING_STATES = frozenset(FLYING)
LIDAR_STATES = frozenset(LIDAR_WATCHED)
_LINK_WATCHED = frozenset(LINK_WATCHED)
_NAVDATA_WATCHED = frozenset(NAVDATA_WATCHED)


@dataclasses.dataclass
class Approach:
    """One approach to an obstacle, from its TRIGGER 1 (or a re-arm) to the decision: a new one each
    time, so that nothing of one obstacle's approach leaks into the next one's."""

    number: int = 0                  # 1, 2, ... in the flight: the ``cycle`` of its frames and decision
    triggers: dict = dataclasses.field(default_factory=dict)   # index -> Trigger
    frames: dict = dataclasses.field(default_factory=dict)     # index -> FrameResult
    beyond_goal: bool = False        # its obstacle lies beyond the goal: its TRIGGERs are ignored
    broken: str = ""                 # why it cannot give a decision ("" while it can)
    decision: DecisionResult | None = None
    third_t: float | None = None     # when TRIGGER 3 came (the decision's timeout runs from it)
    third_x: float | None = None     # where the drone was then (m along the path): the stop's expected range


class TransitionError(RuntimeError):
    """A state change the table does not have: a bug in a handler, never the user's doing."""


class Mission:
    """One flight. Feed it events in time order with :meth:`step`; read ``state`` and ``finished``."""

    def __init__(self, config: MissionConfig | None = None):
        self.cfg = (config or MissionConfig()).validate()
        self.state = State.PREFLIGHT
        self.since = None          # time the state was entered
        self.t = None
        # what the inputs say, and when they last said it
        self.odo = Odometry()
        self.nav: NavSample | None = None
        self.nav_t = None
        self.link_t = None
        self.boot: Boot | None = None
        self.nano_mode = None
        self.nano_config: dict | None = None   # the Nano's CONFIG (fields), the truth about its thresholds
        self.config_asked_t = None
        self.distance_cm = None    # latest valid filtered distance
        self.distance_t = None
        self.lidar_fault = ""      # why the LIDAR is not to be trusted now ("" when it is)
        self.video_frames = 0
        self.video_age = None
        # the flight
        self.finished: Finished | None = None
        self.land_reason = ""
        self.success_on_landing = False
        self.emergency_reason = ""
        self.approach = Approach()         # the obstacle being approached (its TRIGGERs, frames, decision)
        self.manoeuvre = Manoeuvre()       # the avoidance from the last stop
        self.last_safety_t = None
        self.rearm_tries = 0
        self.retries = 0           # approaches flown again after a broken one
        self.line_y = 0.0          # the take-off line (the mission flies along its take-off heading)
        self.preflight_rearm_sent = False
        self.nano_config_sent = None   # the thresholds SET_CONFIG asked the Nano for (once a flight), or None
        self.cruise_speed = self.cfg.cruise_speed   # m/s flown in CRUISE: cruise_speed, or the video's limit
        self.video_rate_from = None    # (t, frames) of the first Tick with video, before the cruise
        self.video_fps = None          # decoded frames per mission second, measured before the cruise
        self.airborne_t = None
        self.path = []             # (t, x, y, state) at each tick, for the trajectory picture
        self.sightings: list = []  # the cruise watch's blocked sightings in a row (CameraSighting)
        self.slide_left_m = 0.0    # SLIDE_CLEAR: how far to slide from where the brake ended (m, + left)

    @property
    def handler(self):
        return HANDLERS[self.state]

    # ------------------------------------------------------------------------------------------
    def step(self, event) -> list:
        """Apply one event; returns the actions it calls for."""
        self.t = event.t if self.t is None else max(self.t, event.t)
        if self.since is None:
            self.since = self.t
        out: list = []
        if self.state in (State.DONE, State.EMERGENCY):
            if isinstance(event, (Operator, Abort)):
                self._on_operator(*_operator_command(event), out)   # nothing done: only the refusal said
            return out
        if isinstance(event, NavSample):
            self._on_nav(event, out)
        elif isinstance(event, NanoMessage):
            self._on_nano(event, out)
        elif isinstance(event, Tick):
            self.video_frames, self.video_age = event.video_frames, event.video_age
            self._measure_video_rate(event)
            self.odo.advance(event.t)
            self._on_tick(out)
            self.path.append((event.t, self.odo.x, self.odo.y, self.state.value))
        elif isinstance(event, FrameResult):
            self._on_frame(event, out)
        elif isinstance(event, DecisionResult):
            self._on_decision(event, out)
        elif isinstance(event, CameraSighting):
            self.handler.on_event(self, event, out)
        elif isinstance(event, CommandResult):
            self.log(out, "nano_command", f"{event.command}: {'ACK' if event.ok else 'failed'} {event.detail}".strip(),
                     ok=event.ok)
            if self.state == State.PREFLIGHT and event.command == "SET_MODE" and event.ok:
                self.nano_mode = int(OpMode.ACTIVE)   # the preflight's re-arm was acknowledged
            self.handler.on_event(self, event, out)
        elif isinstance(event, (Operator, Abort)):
            self._on_operator(*_operator_command(event), out)
        else:
            raise ValueError(f"event: {event!r} is not a mission event")
        return out

    def _measure_video_rate(self, tick: Tick) -> None:
        if self.state not in (State.PREFLIGHT, State.TAKEOFF) or not tick.video_frames:
            return
        if self.video_rate_from is None:
            self.video_rate_from = (tick.t, tick.video_frames)
        elif tick.t > self.video_rate_from[0]:
            t0, n0 = self.video_rate_from
            self.video_fps = (tick.video_frames - n0) / (tick.t - t0)

    def limit_cruise_speed(self, out: list) -> None:
        """At the cruise's start: fly at most :func:`max_cruise_speed` of the frame rate measured so far."""
        c = self.cfg
        if not c.cruise_limit_from_video or not self.video_fps or self.video_fps <= 0:
            return
        newest = c.frame_selection == "newest"   # the paper's frames are the video's latency old
        late = {"timing_uncertainty_s": min(5.0, c.newest_frame_age_s)} if newest else {}
        limit = max_cruise_speed(frame_period_s=min(5.0, 1.0 / self.video_fps), **late)
        if c.cruise_speed > limit:
            self.cruise_speed = round(limit, 3)
            self.log(out, "cruise_limited", f"cruise {c.cruise_speed:g} m/s is above the {limit:.2f} m/s the video "
                     f"allows at {self.video_fps:.1f} frames/s (each trigger's frame within a quarter of the "
                     f"spacing{', the newest frame ~%g s old' % c.newest_frame_age_s if newest else ''}): "
                     f"cruising at {self.cruise_speed:g} m/s", fps=round(self.video_fps, 2),
                     limit=round(limit, 3))

    # -- what the handlers use -------------------------------------------------------------------
    def go(self, state: State, why: str, out: list) -> None:
        """Leave the current state for ``state`` (a row of the table), logged with why."""
        old = self.state
        if not allowed(old, state):
            raise TransitionError(f"{old.value} -> {state.value} is not in the transition table ({why})")
        self.handler.exit(self, out)
        self.state, self.since = state, self.t
        out.append(LogEvent("state", f"{old.value} -> {state.value}: {why}",
                            {"from": old.value, "to": state.value, "why": why,
                             "x": round(self.odo.x, 3), "y": round(self.odo.y, 3)}))
        self.handler.enter(self, out)

    def log(self, out, kind, text, **data):
        out.append(LogEvent(kind, text, data))

    def land(self, why: str, out: list, *, success: bool = False) -> None:
        if self.state in (State.LAND, State.DONE, State.EMERGENCY):
            return
        self.land_reason, self.success_on_landing = why, success
        self.go(State.LAND, why, out)

    def finish(self, outcome: str, success: bool, reason: str, out: list) -> None:
        if self.finished is None:
            self.finished = Finished(outcome, success, reason)
            out.append(self.finished)

    def move(self, forward: float, left: float, out: list) -> None:
        c = self.cfg
        roll, pitch = velocity_command(forward, left, self.odo, feed_forward=c.feed_forward, gain=c.gain,
                                       max_tilt=c.max_tilt)
        out.append(DroneCommand("move", roll=round(roll, 4), pitch=round(pitch, 4)))

    def elapsed(self) -> float:
        return self.t - self.since

    def lidar_fresh(self) -> bool:
        return (not self.lidar_fault and self.distance_t is not None
                and self.t - self.distance_t <= self.cfg.lidar_timeout_s)

    @property
    def cycle(self) -> int:
        """The number of the current approach (the frames' ``cycle``)."""
        return self.approach.number

    def new_approach(self, *, count: bool = True) -> None:
        """A new approach at TRIGGER 1 (numbered), or after a re-arm (the number stays until TRIGGER 1)."""
        self.approach = Approach(self.approach.number + 1 if count else self.approach.number)

    def approach_broken(self, why: str, out: list) -> None:
        """The approach cannot give a decision: no decision is ever taken on its frames."""
        self.approach.broken = self.approach.broken or why
        self.handler.on_approach_broken(self, out)

    def retry_or_land(self, why: str, out: list) -> None:
        c = self.cfg
        if self.retries < c.approach_retries:
            self.retries += 1
            self.land_reason = ""
            self.go(State.BACKOFF_RETRY, f"{why}: back off to {self.retry_clear_cm()} cm and approach again "
                    f"(retry {self.retries} of {c.approach_retries})", out)
        else:
            self.land_reason = f"no decision: {why}"
            self.go(State.BACKOFF_TO_LAND, self.land_reason, out)

    # -- the Nano's configuration ------------------------------------------------------------------
    def _nano(self) -> dict | None:
        if self.nano_config is not None:
            return self.nano_config
        return dict(FACTORY_NANO_CONFIG) if self.cfg.assume_factory_nano_config else None

    def nano_problems(self) -> list[str]:
        """Why the Nano's configuration cannot work with this mission (empty when it can, or is unknown)."""
        nano = self._nano()
        return [] if nano is None else check_nano_config(self.cfg, nano)

    def preflight_clear_cm(self) -> int | None:
        nano = self._nano()
        return None if nano is None else preflight_clear_cm(self.cfg, nano)

    def retry_clear_cm(self) -> int | None:
        nano = self._nano()
        return None if nano is None else retry_clear_cm(self.cfg, nano)

    def missed_trigger_cm(self) -> int | None:
        nano = self._nano()
        return None if nano is None else missed_trigger_cm(self.cfg, nano)

    def watch_limits(self) -> tuple[float, float] | None:
        """What the camera's cruise watch should look for now: ``(within_m, half_width_m)``, points nearer
        than ``within_m`` and within ``half_width_m`` of the beam; None when there is nothing to watch for
        (not cruising, an approach under way, the LIDAR or the Nano's thresholds unknown, the watch off), or
        not yet (the forward speed not within ``watch_steady_fraction`` of the cruise speed).

        ``within_m`` is the Nano's threshold 1 (what lies farther is the triggers' to find) and at most
        the LIDAR's reading over ``watch_lidar_factor``: what the LIDAR sees is the triggers' own."""
        c = self.cfg
        nano = self._nano()
        if (not c.camera_watch or self.state != State.CRUISE or self.approach.triggers or nano is None
                or not self.lidar_fresh()
                or abs(self.odo.vx - self.cruise_speed) > c.watch_steady_fraction * self.cruise_speed):
            return None
        t1_m = nano_fields(nano)["threshold1_cm"] / 100.0
        return min(t1_m, self.distance_cm / 100.0 / c.watch_lidar_factor), c.hull_radius_m + c.watch_margin_m

    # -- inputs --------------------------------------------------------------------------------
    def _on_nav(self, nav: NavSample, out: list) -> None:
        self.nav, self.nav_t = nav, nav.t
        self.odo.update(nav.t, nav.vx, nav.vy, nav.psi_deg)
        if nav.emergency and self.state in FLYING_STATES | {State.LAND}:
            self.log(out, "emergency", "the drone reports an emergency (collision or cut-out): motors stopped")
            self.emergency_reason = "the drone reported an emergency (collision or motors cut)"
            self.go(State.EMERGENCY, "the drone is in emergency (collision or motors cut)", out)

    def _on_nano(self, ev: NanoMessage, out: list) -> None:
        m = ev.message
        if getattr(m, "DIRECTION", "uplink") != "uplink":
            # a ground station's own command coming back (a port that echoes, a loop-back): not the Nano
            self.log(out, "echo", f"{m.NAME} received: a command of ours came back, the port echoes: not the Nano")
            return
        self.link_t = ev.t
        if isinstance(m, Boot):
            self.boot = m
            if self.state != State.PREFLIGHT:
                self.log(out, "nano_reset", "the Nano restarted in flight (it comes back ACTIVE)",
                         reset_cause=int(m.reset_cause))
        elif isinstance(m, Config):
            self.nano_config = nano_fields(m)
            problems = self.nano_problems()
            self.log(out, "nano_config", f"the Nano's configuration: thresholds {m.threshold1_cm} {m.threshold2_cm} "
                     f"{m.threshold3_cm} cm, hysteresis {m.hysteresis_cm} cm, safety {m.safety_cm} cm, "
                     f"rate {m.distance_rate_hz} Hz" + (f"; cannot work: {'; '.join(problems)}" if problems else ""),
                     **self.nano_config, problems=problems)
        elif isinstance(m, Health):
            self.nano_mode = int(m.mode)
            if int(m.flags) & BAD_LIDAR_FLAGS:
                self._lidar_bad(f"HEALTH reports the LIDAR {_flag_text(int(m.flags))}", out)
        elif isinstance(m, Mode):
            self.nano_mode = int(m.mode)
        elif isinstance(m, Distance):
            flags = int(m.flags)
            if flags & DistFlag.VALID and not flags & BAD_LIDAR_FLAGS and m.distance_cm > 0:
                self.distance_cm, self.distance_t = int(m.distance_cm), ev.t
                self.lidar_fault = ""
            else:
                self._lidar_bad(f"DISTANCE {_flag_text(flags)}", out)
                return
        elif isinstance(m, Trigger) and not self.handler.takes_triggers:
            self.log(out, "trigger_ignored", f"TRIGGER {m.index} in {self.state.value}: not approaching, ignored",
                     index=m.index, measured_cm=m.measured_cm)
            return
        elif isinstance(m, Safety):
            self.last_safety_t = self.t
            if not self.handler.acts_on_safety:
                if self.state in FLYING_STATES:
                    self.log(out, "safety", f"SAFETY: {m.distance_cm} cm while {self.state.value}",
                             distance_cm=m.distance_cm)
                return
        self.handler.on_event(self, ev, out)

    def _lidar_bad(self, why: str, out: list) -> None:
        self.lidar_fault = why
        if self.state in LIDAR_STATES:
            self._hold_lidar(out)

    def _hold_lidar(self, out: list) -> None:
        why = self.lidar_fault or (f"no valid DISTANCE for {self.t - self.distance_t:.1f} s"
                                   if self.distance_t is not None else "no valid DISTANCE yet")
        self.go(HOLD_LIDAR[self.state], f"LIDAR not valid ({why}): hover, no motion without a range", out)

    def _on_frame(self, ev: FrameResult, out: list) -> None:
        self.approach.frames[ev.index] = ev
        if ev.ok:
            self.log(out, "frame", f"frame {ev.frame_number} for trigger {ev.index} "
                     f"({ev.error_ms:+.0f} ms from the trigger)", index=ev.index, frame_number=ev.frame_number,
                     error_ms=ev.error_ms)
        else:
            missing = f"no frame for trigger {ev.index}: {ev.reason}"
            self.approach.broken = self.approach.broken or missing
            self.log(out, "frame_missing", missing, index=ev.index)
            self.approach_broken(self.approach.broken, out)
        self.handler.on_event(self, ev, out)

    def _on_decision(self, ev: DecisionResult, out: list) -> None:
        bearing = None if ev.bearing_deg is None else round(ev.bearing_deg, 1)
        if ev.cycle is not None and ev.cycle != self.approach.number:
            self.log(out, "decision_ignored", f"decision {ev.side} for approach {ev.cycle}, now in approach "
                     f"{self.approach.number}: too late, ignored", side=ev.side, cycle=ev.cycle)
            return
        self.approach.decision = ev
        self.log(out, "decision", f"decision: {ev.side} (bearing {bearing} deg, "
                 f"confidence {ev.confidence:.2f}): {ev.reason}", side=ev.side, bearing_deg=ev.bearing_deg,
                 confidence=ev.confidence, probe_side=ev.probe_side)
        self.handler.on_event(self, ev, out)

    def _on_operator(self, command: str, reason: str, out: list) -> None:
        """Act on an operator's command (or an Abort, as "land"), and answer it, as a ground control
        station answers each command (MAVLink's COMMAND_ACK): its log record says whether it was
        obeyed (``outcome`` "accepted") or not ("refused", with ``why``), ahead of what it caused."""
        at, given_in = len(out), self.state.value
        refused = ""
        if self.state == State.PREFLIGHT:
            self.go(State.DONE, reason, out)
            self.finish("aborted", False, f"{reason} before take-off", out)
        elif command == "emergency" and self.state in FLYING_STATES | {State.LAND}:
            out.append(DroneCommand("emergency"))
            self.emergency_reason = "the operator cut the motors (emergency)"
            self.go(State.EMERGENCY, reason, out)
        elif command == "land" and self.state in FLYING_STATES:
            self.land(reason, out)
        elif command == "hover" and self.state == State.HOVER:
            self.since = self.t       # a new hover command: the timeout starts again
        elif command == "hover" and self.state in FLYING_STATES:
            self.go(State.HOVER, f"{reason}: hold position until the next operator command", out)
        else:
            refused = _operator_refusal(self.state, command)
        kind = "operator" if reason.startswith("operator: ") else "abort"
        text = f"{reason}: refused: {refused}" if refused else f"{reason}: accepted"
        out.insert(at, LogEvent(kind, text, {"command": command, "outcome": "refused" if refused else "accepted",
                                             "why": refused, "state": given_in}))

    # -- the tick: failsafes, then the state ---------------------------------------------------------
    def _failsafes(self, out: list) -> bool:
        """True when a failsafe took over."""
        c, t, s = self.cfg, self.t, self.state
        if s in _NAVDATA_WATCHED:
            if self.nav_t is None or t - self.nav_t > c.navdata_timeout_s:
                self.land("navdata lost: the drone's state is unknown", out)
                return True
            nav = self.nav
            if nav.battery_pct < c.battery_land_pct or nav.battery_low:
                self.land(f"battery low ({nav.battery_pct:.0f} %)", out)
                return True
        if s in _LINK_WATCHED and (self.link_t is None or t - self.link_t > c.link_timeout_s):
            self.go(State.HOLD_LINK, f"link to the Nano lost (nothing for {t - (self.link_t or t):.1f} s): hover, "
                    "then land", out)
            return True
        if s in LIDAR_STATES and not self.lidar_fresh():
            self._hold_lidar(out)
            return True
        if s == State.CRUISE and (self.video_age is None or self.video_age > c.video_stall_s):
            self.go(State.HOLD_VIDEO, "video stalled: hover until it is back (no decision on stale frames)", out)
            return True
        return False

    def _on_tick(self, out: list) -> None:
        if self._failsafes(out):
            return
        self.handler.on_tick(self, out)

    def preflight_problems(self) -> list[str]:
        """What stops the take-off now (empty when ready)."""
        c, t, p = self.cfg, self.t, []
        if self.link_t is None or t - self.link_t > c.link_timeout_s:
            p.append("no message from the Nano (powered? XBee paired? right port?)")
        if self.boot is not None and (self.boot.protocol_version != PROTOCOL_VERSION
                                      or self.boot.layout_hash != LAYOUT_HASH):
            p.append(f"the Nano speaks protocol {self.boot.protocol_version} layout {self.boot.layout_hash:#06x}, "
                     f"the ground station {PROTOCOL_VERSION} layout {LAYOUT_HASH:#06x}: reflash it")
        if self._nano() is None:
            p.append("no CONFIG from the Nano (GET_CONFIG unanswered): its thresholds are unknown")
        else:
            p += self.nano_problems()
        if self.nano_mode is None:
            p.append("no HEALTH from the Nano yet")
        elif self.nano_mode != OpMode.ACTIVE:
            p.append("the Nano is PASSIVE (re-arming)")
        clear = self.preflight_clear_cm()
        if not self.lidar_fresh():
            p.append(f"no valid LIDAR distance ({self.lidar_fault or 'no DISTANCE'}): no flight without a range")
        elif clear is not None and self.distance_cm < clear:
            p.append(f"the LIDAR reads {self.distance_cm} cm: something is already inside the first threshold "
                     f"(need {clear} cm: T1 + hysteresis + preflight_margin_cm)")
        nav = self.nav
        if nav is None or t - self.nav_t > c.navdata_timeout_s:
            p.append("no navdata from the drone")
        else:
            if nav.emergency:
                p.append("the drone is in emergency state")
            if nav.control != "LANDED":
                p.append(f"the drone is not landed ({nav.control})")
            if nav.battery_pct < c.preflight_battery_pct:
                p.append(f"battery {nav.battery_pct:.0f} % (need {c.preflight_battery_pct:.0f} %)")
        if self.video_frames == 0 or self.video_age is None or self.video_age > c.video_stall_s:
            p.append("no video frames arriving")
        return p


def _operator_command(event) -> tuple[str, str]:
    """(command, reason) of an ``Operator`` event or an ``Abort`` (a "land" with its own reason)."""
    if isinstance(event, Abort):
        return "land", event.reason
    return event.command, f"operator: {event.command}"


def _operator_refusal(state: State, command: str) -> str:
    """Why the operator's ``command`` is not obeyed in ``state`` (the states where
    :meth:`Mission._on_operator` does nothing with it)."""
    if state == State.LAND:
        if command == "land":
            return "landing: the drone is landing already, the landing goes on"
        return f"landing: {command.upper()} is not obeyed once the drone lands"
    if state == State.EMERGENCY:
        return "emergency: the motors are cut, the flight is over"
    return f"{state.value.lower()}: the flight is over, the mission commands the drone no more"


def _flag_text(flags: int) -> str:
    names = [f.name for f in (DistFlag.STALE, DistFlag.SENSOR_FAULT, DistFlag.RESETTING) if flags & f]
    if not flags & DistFlag.VALID:
        names.insert(0, "not VALID")
    return " ".join(n.replace("_", " ") for n in names) or "not valid"
