"""One handler per state (PX4's navigator modes, ArduPilot's flight modes): enter / on_event / on_tick / exit.

A handler holds no data of its own: what the flight knows (odometry, the approach's triggers, the
decision, the Nano's configuration) is on the :class:`~groundstation.mission.machine.Mission`
given as ``m``; the handler decides what to command and where to go (``m.go``), and the table
(``table.py``) says where it may go. The failsafes are not here: the machine checks them on every
tick before the state's ``on_tick``, from the table's groups.
"""

from __future__ import annotations

import dataclasses
import math

from ..protocol import Config, Distance, Mode, ModeReason, OpMode, Safety, Trigger
from .config import NANO_FIELDS, nano_fields, stopping_distance_m, threshold3_needed_cm, thresholds_for_speed
from .events import CameraSighting, CommandResult, DroneCommand, NanoCommand, RequestFrame
from .table import HOLD_LIDAR, State


@dataclasses.dataclass
class Manoeuvre:
    """The avoidance from one stop: where the drone stopped, the side, the lane, the back-offs
    (a new one at each stop)."""

    stop_x: float = 0.0              # m, where the brake ended
    stop_y: float = 0.0
    obstacle_m: float | None = None  # the LIDAR's distance at the stop (None: no valid range)
    side: int = 0                    # +1 left, -1 right, 0 not chosen yet
    side_y0: float = 0.0             # y where the sidestep began
    min_offset: float = 0.0          # sideways at least this far (the decided bearing at the obstacle)
    clear_from_y: float | None = None   # y where the LIDAR first read clear in this sidestep
    pass_y: float | None = None      # y of the lane found (None: not yet); the beam then sweeps beyond it
    swept_y: float | None = None     # the farthest y toward the side reached since the lane was found
    pass_target_x: float | None = None  # PASS ends here
    blocked_front_x: float | None = None  # m, the front of what blocked the lane while passing (None: nothing)
    lane_y: float | None = None      # y of the lane PASS flew (known free ahead): BACK_TO_LANE's target
    backoff_from_x: float = 0.0      # x where the back-off began
    probe: bool = False              # the side is the LIDAR's probe, not the camera's decision
    safety_count: int = 0            # SAFETY episodes while avoiding

AIRBORNE = ("FLYING", "HOVERING", "GOTO_FIX")   # navdata control states of a drone in the air


def beyond_goal(m, distance_m: float) -> bool:
    """Whether what the LIDAR reads ``distance_m`` ahead lies beyond the goal line (with the hull and the
    margin): not an obstacle to avoid, the flight ends before it wherever the drone is laterally."""
    c = m.cfg
    return m.odo.x + c.lidar_offset_m + distance_m > c.goal_m + c.hull_radius_m + c.lateral_margin_m


def at_goal(m) -> bool:
    """Whether to brake for the goal now: braking from its forward speed, the drone stops at most
    ``goal_overrun_m`` past the goal line (on the line at the paper's speed; at 2 m/s braking only on the
    line slid 0.75 m past it into the front wall)."""
    c = m.cfg
    early = max(0.0, stopping_distance_m(c, max(0.0, m.odo.vx)) - c.goal_overrun_m)
    return m.odo.x >= c.goal_m - early


def _floor(c) -> float:
    """LIDAR distance (m) under which the drone always stops, goal or not: the hull and its margin."""
    return c.hull_radius_m + c.lateral_margin_m - c.lidar_offset_m


def _toward(m, target_y: float, speed: float) -> float:
    """The sideways command (m/s, + left) toward ``target_y``."""
    off = target_y - m.odo.y
    return max(-speed, min(speed, off))


class Handler:
    """A state's behaviour; the defaults do nothing (a Nano message, a frame, a result only updates
    what the machine knows)."""

    state: State
    takes_triggers = False   # a TRIGGER in any other state is logged and ignored
    acts_on_safety = False   # a SAFETY in any other state is logged only

    def enter(self, m, out: list) -> None:
        pass

    def on_event(self, m, event, out: list) -> None:
        """A NanoMessage (DISTANCE only when valid), a FrameResult, a DecisionResult or a CommandResult,
        after the machine has updated what it knows from it."""

    def on_approach_broken(self, m, out: list) -> None:
        """The approach cannot give a decision (``m.approach.broken`` says why). Only the cruise stops for
        it: a brake already under way ends in DECIDE, which sees the broken approach, or at the goal,
        which a late frame failure must not turn into a retry."""

    def on_tick(self, m, out: list) -> None:
        pass

    def exit(self, m, out: list) -> None:
        pass


class Preflight(Handler):
    state = State.PREFLIGHT

    def on_event(self, m, event, out):
        msg = getattr(event, "message", None)
        if isinstance(event, CommandResult) and event.command == "SET_CONFIG":
            if event.ok:
                m.nano_config, m.config_asked_t = None, None   # ask again: the Nano's CONFIG is the truth
                m.log(out, "nano_config_set", f"SET_CONFIG acknowledged: {event.detail}".strip())
            else:
                reason = f"the Nano refused the thresholds for {m.cfg.cruise_speed:g} m/s (SET_CONFIG: {event.detail})"
                m.go(State.DONE, f"preflight refused: {reason}", out)
                m.finish("preflight failed", False, reason, out)
            return
        if isinstance(msg, Config):
            if self._set_thresholds(m, out):
                return
            problems = m.nano_problems()
            if problems:
                reason = "; ".join(problems)
                m.go(State.DONE, f"preflight refused: {reason}", out)
                m.finish("preflight failed", False, reason, out)

    @staticmethod
    def _set_thresholds(m, out) -> bool:
        """The Nano's T3 too near for braking at the cruise speed: ask for the thresholds the speed needs
        (SET_CONFIG, once a flight); True when asked. Its new CONFIG is then checked as any other."""
        c, f = m.cfg, nano_fields(m.nano_config)
        if not c.thresholds_follow_speed or m.nano_config_sent is not None or any(k not in f for k in NANO_FIELDS):
            return False
        if f["threshold3_cm"] >= threshold3_needed_cm(c, f["safety_cm"]) or f["safety_cm"] >= f["threshold3_cm"]:
            return False
        wanted = thresholds_for_speed(c, f)
        m.nano_config_sent = tuple(wanted[k] for k in NANO_FIELDS)
        m.log(out, "nano_thresholds", f"thresholds {f['threshold1_cm']} {f['threshold2_cm']} {f['threshold3_cm']} cm "
              f"are too near for braking at {c.cruise_speed:g} m/s: SET_CONFIG {wanted['threshold1_cm']} "
              f"{wanted['threshold2_cm']} {wanted['threshold3_cm']} cm", **{k: wanted[k] for k in NANO_FIELDS})
        out.append(NanoCommand("SET_CONFIG", config=m.nano_config_sent))
        return True

    def on_tick(self, m, out):
        c = m.cfg
        if m.nano_config is None and (m.config_asked_t is None or m.t - m.config_asked_t >= c.config_request_s):
            m.config_asked_t = m.t
            out.append(NanoCommand("GET_CONFIG"))
        if m.nano_mode == OpMode.PASSIVE and not m.preflight_rearm_sent:
            m.preflight_rearm_sent = True
            out.append(NanoCommand("SET_MODE", "ACTIVE"))
        problems = m.preflight_problems()
        if not problems:
            m.go(State.TAKEOFF, "preflight passed", out)
        elif m.elapsed() > c.preflight_timeout_s:
            reason = "; ".join(problems)
            m.go(State.DONE, f"preflight failed: {reason}", out)
            m.finish("preflight failed", False, reason, out)


class Takeoff(Handler):
    state = State.TAKEOFF

    def enter(self, m, out):
        m.odo.x = m.odo.y = 0.0
        out.append(DroneCommand("takeoff"))

    def on_tick(self, m, out):
        c, nav = m.cfg, m.nav
        if nav is not None and nav.control in AIRBORNE:
            if m.airborne_t is None:
                m.airborne_t = m.t
            out.append(DroneCommand("hover"))
            if m.t - m.airborne_t >= c.settle_s:
                m.odo.x = m.odo.y = 0.0
                m.limit_cruise_speed(out)
                m.go(State.CRUISE, f"airborne at {nav.altitude_m:.2f} m", out)
        elif m.elapsed() > c.takeoff_timeout_s:
            m.land("the drone did not take off", out)


class Cruise(Handler):
    """Forward toward the goal with the triggers armed; each approach is judged as it comes."""

    state = State.CRUISE
    takes_triggers = True
    acts_on_safety = True

    def enter(self, m, out):
        m.sightings = []   # the watch's frames of an earlier cruise say nothing of this one

    def on_event(self, m, event, out):
        msg = getattr(event, "message", None)
        c = m.cfg
        if isinstance(event, CameraSighting):
            self._sighting(m, event, out)
        elif isinstance(msg, Trigger):
            self._trigger(m, msg, out)
        elif isinstance(msg, Safety):
            d = msg.distance_cm / 100.0
            if beyond_goal(m, d) and d >= _floor(c):
                # the front wall just past the goal line: the hull keeps its margin at the goal, fly on to it
                m.log(out, "safety_beyond_goal", f"SAFETY at {msg.distance_cm} cm from what lies beyond the goal: "
                      "on to the goal", distance_cm=msg.distance_cm)
                return
            m.approach_broken(f"SAFETY at {msg.distance_cm} cm while cruising (the Nano is PASSIVE)", out)
        elif isinstance(msg, Mode):
            if (int(msg.mode) == OpMode.PASSIVE and int(msg.reason) == ModeReason.THIRD_TRIGGER
                    and not m.approach.beyond_goal and 3 not in m.approach.triggers):
                m.approach_broken("the Nano went PASSIVE but TRIGGER 3 never arrived", out)
        elif isinstance(msg, Distance):
            cm = m.distance_cm
            limit = m.missed_trigger_cm()
            if not m.approach.beyond_goal and len(m.approach.triggers) < 3 and limit is not None and cm < limit:
                got = sorted(m.approach.triggers)
                have = "only TRIGGER " + ", ".join(map(str, got)) if got else "no TRIGGER"
                m.approach_broken(f"the LIDAR reads {cm} cm with {have} of the three: triggers missed", out)
            elif cm / 100.0 < c.emergency_stop_m and (not beyond_goal(m, cm / 100.0) or cm / 100.0 < _floor(c)):
                # (what lies that far beyond the goal line leaves the hull its margin at the goal: fly on to it)
                why = f"{cm} cm from what lies beyond the goal"
                m.approach.broken = m.approach.broken or why
                m.go(State.BRAKE_TO_LAND, why, out)

    def on_approach_broken(self, m, out):
        m.go(State.BRAKE_FOR_RETRY, f"{m.approach.broken}: stop", out)

    def _sighting(self, m, ev: CameraSighting, out):
        """The cruise watch's frame: in the hull's way beside the beam, ``watch_confirmations`` frames in a
        row, before the goal line and before any TRIGGER of this approach: stop and slide clear of it."""
        c = m.cfg
        if ev.cruise_t != m.since or m.approach.triggers:
            return   # a frame of an earlier cruise, or an approach under way: the triggers' obstacle
        if not ev.blocked or ev.nearest_m is None or beyond_goal(m, ev.nearest_m):
            m.sightings = []
            return
        m.sightings.append(ev)
        m.log(out, "sighting", f"the camera sees {ev.points} points in the hull's way {ev.nearest_m:.2f} m ahead, "
              f"{ev.right_m:+.2f} to {ev.left_m:+.2f} m beside the beam (LIDAR {m.distance_cm} cm)",
              points=ev.points, nearest_m=ev.nearest_m, left_m=ev.left_m, right_m=ev.right_m,
              frame_number=ev.frame_number, count=len(m.sightings))
        if len(m.sightings) < c.watch_confirmations:
            return
        left = max(h.left_m for h in m.sightings)     # the inner edges over the frames that saw it
        right = min(h.right_m for h in m.sightings)
        clear = c.hull_radius_m + c.lateral_margin_m
        where = f"{ev.nearest_m:.2f} m ahead, {right:+.2f} to {left:+.2f} m beside the beam"
        if left > 0.0 > right:
            m.approach.broken = (f"the camera sees an obstacle across the way {where} that the LIDAR does not "
                                 f"see (it reads {m.distance_cm} cm)")
            m.go(State.BRAKE_TO_LAND, m.approach.broken, out)
            return
        m.slide_left_m = clear + left if left <= 0.0 else -(clear - right)
        if abs(m.odo.y + m.slide_left_m - m.line_y) > c.max_sidestep_m:
            m.approach.broken = (f"the camera sees an obstacle in the hull's way {where}; sliding clear of it "
                                 f"would end beyond {c.max_sidestep_m:.1f} m from the take-off line")
            m.go(State.BRAKE_TO_LAND, m.approach.broken, out)
            return
        side = "left" if m.slide_left_m > 0 else "right"
        m.go(State.BRAKE_FOR_SIGHTING, f"the camera sees an obstacle in the hull's way beside the beam, {where}: "
             f"stop, then slide {abs(m.slide_left_m):.2f} m to the {side}", out)

    def _trigger(self, m, msg: Trigger, out):
        c = m.cfg
        index = int(msg.index)
        ahead = m.odo.x + c.lidar_offset_m + msg.measured_cm / 100.0
        if index == 1:
            m.new_approach()
            m.approach.beyond_goal = ahead > c.goal_m + c.hull_radius_m + c.lateral_margin_m
        if m.approach.beyond_goal:
            m.log(out, "trigger_ignored", f"TRIGGER {index} at {msg.measured_cm} cm: the obstacle is beyond "
                  f"the goal ({ahead:.2f} m from the take-off point, goal {c.goal_m:.2f} m), ignored",
                  index=index, measured_cm=msg.measured_cm, obstacle_x=ahead)
            return
        m.log(out, "trigger", f"TRIGGER {index} at {msg.measured_cm} cm (threshold {msg.threshold_cm}), "
              f"x = {m.odo.x:.2f} m", index=index, time_ms=msg.time_ms, measured_cm=msg.measured_cm,
              threshold_cm=msg.threshold_cm, x=m.odo.x, y=m.odo.y, cycle=m.approach.number)
        if index != len(m.approach.triggers) + 1:
            expected = len(m.approach.triggers) + 1
            m.approach.broken = m.approach.broken or f"TRIGGER {expected} never arrived (got {index})"
        elif index > 1:
            # The spacing the frames really have: the distances measured when the TRIGGERs were sent
            # (a late TRIGGER carries the later distance, not its threshold).
            prev = m.approach.triggers[index - 1]
            gap_m = (int(prev.measured_cm) - int(msg.measured_cm)) / 100.0
            if not c.spacing_min_m <= gap_m <= c.spacing_max_m:
                m.approach.broken = m.approach.broken or (
                    f"TRIGGER {index - 1} and {index} measured {prev.measured_cm} and {msg.measured_cm} cm: frames "
                    f"{gap_m * 100:.0f} cm apart, the vision needs {c.spacing_min_m * 100:.0f} to "
                    f"{c.spacing_max_m * 100:.0f} cm")
        m.approach.triggers[index] = msg
        if m.approach.broken:
            m.approach_broken(m.approach.broken, out)
            return
        out.append(RequestFrame(index, int(msg.time_ms), int(msg.measured_cm), m.approach.number))
        if index == 3:
            m.approach.third_t, m.approach.third_x = m.t, m.odo.x
            m.go(State.BRAKE_FOR_DECISION, "third trigger: the Nano is PASSIVE, stop and decide", out)

    def on_tick(self, m, out):
        c = m.cfg
        if at_goal(m):
            m.go(State.BRAKE_FOR_GOAL, f"goal reached ({m.odo.x:.2f} m from the take-off point, braking from "
                 f"{m.odo.vx:.2f} m/s to stop on the goal line)", out)
            return
        # Straight ahead only: the way back to the take-off line is RETURN_TO_LINE's, sideways and not
        # forward, so that the next obstacle enters the beam before the drone moves toward it (a drone
        # moving forward while it slides back clipped the second of two obstacles in line with its hull
        # before the beam, on its centre line, ever saw it).
        m.move(m.cruise_speed, 0.0, out)


def _intruder_at_stop(m, event, out) -> None:
    """BRAKE_FOR_DECISION and DECIDE: a DISTANCE or SAFETY nearer than the obstacle of the triggers can be
    is something else in the beam: the approach is broken (DECIDE then backs off to approach again, or
    lands), so that no sidestep is flown on a range or a decision that no longer hold."""
    msg = getattr(event, "message", None)
    a = m.approach
    if not isinstance(msg, (Distance, Safety)) or a.broken or a.third_x is None or 3 not in a.triggers:
        return
    expected_m = a.triggers[3].measured_cm / 100.0 - (m.odo.x - a.third_x)
    cm = int(msg.distance_cm)
    if isinstance(msg, Safety):
        m.log(out, "safety", f"SAFETY: {cm} cm (< {msg.safety_cm}) during {m.state.value}", distance_cm=cm)
    if cm / 100.0 < expected_m - m.cfg.stop_range_tolerance_m:
        a.broken = (f"{'SAFETY' if isinstance(msg, Safety) else 'the LIDAR'} at {cm} cm during {m.state.value}, "
                    f"where the obstacle of the triggers lies at {expected_m * 100:.0f} cm: something else came "
                    "into the beam")
        m.log(out, "intruder", a.broken, distance_cm=cm, expected_cm=round(expected_m * 100.0))


class Brake(Handler):
    """Hover until stopped; where next is the state's own (``stopped``)."""

    def enter(self, m, out):
        out.append(DroneCommand("hover"))

    def on_tick(self, m, out):
        out.append(DroneCommand("hover"))
        if m.odo.speed < m.cfg.brake_speed or m.elapsed() > m.cfg.brake_timeout_s:
            m.manoeuvre = Manoeuvre(stop_x=m.odo.x, stop_y=m.odo.y)   # each stop starts a new one
            self.stopped(m, out)

    def stopped(self, m, out):
        raise NotImplementedError


class BrakeForDecision(Brake):
    state = State.BRAKE_FOR_DECISION
    acts_on_safety = True

    def on_event(self, m, event, out):
        _intruder_at_stop(m, event, out)

    def stopped(self, m, out):
        m.manoeuvre.obstacle_m = m.distance_cm / 100.0 if m.distance_cm else None
        m.go(State.DECIDE, f"stopped at x = {m.odo.x:.2f} m, obstacle at {m.distance_cm} cm", out)


class BrakeForRetry(Brake):
    state = State.BRAKE_FOR_RETRY

    def stopped(self, m, out):
        m.retry_or_land(m.approach.broken, out)


class BrakeForGoal(Brake):
    state = State.BRAKE_FOR_GOAL

    def stopped(self, m, out):
        m.land("goal reached", out, success=True)


class BrakeToLand(Brake):
    state = State.BRAKE_TO_LAND

    def stopped(self, m, out):
        m.land(m.approach.broken or "stopped", out)


class BrakeForSighting(Brake):
    state = State.BRAKE_FOR_SIGHTING

    def stopped(self, m, out):
        m.go(State.SLIDE_CLEAR, f"stopped at x = {m.odo.x:.2f} m: slide {m.slide_left_m:+.2f} m", out)


class SlideClear(Handler):
    """Sideways by ``m.slide_left_m`` from where the brake ended, away from what the camera saw in the
    hull's way; the Nano stays ACTIVE (no TRIGGER came), so the cruise goes on armed. A TRIGGER sent
    meanwhile (something came into the beam) is ignored here and breaks the next approach in CRUISE,
    which backs off and approaches again."""

    state = State.SLIDE_CLEAR
    acts_on_safety = True

    def enter(self, m, out):
        out.append(DroneCommand("hover"))

    def on_event(self, m, event, out):
        msg = getattr(event, "message", None)
        if isinstance(msg, Safety):
            m.land_reason = f"SAFETY at {msg.distance_cm} cm while sliding clear of the camera's sighting"
            m.go(State.BACKOFF_TO_LAND, m.land_reason, out)

    def on_tick(self, m, out):
        c = m.cfg
        target = m.manoeuvre.stop_y + m.slide_left_m
        if abs(target - m.odo.y) <= c.line_tolerance_m:
            m.go(State.CRUISE, f"slid {m.odo.y - m.manoeuvre.stop_y:+.2f} m, clear of the sighting "
                 f"({m.odo.y - m.line_y:+.2f} m beside the take-off line): on toward the goal", out)
            return
        if m.elapsed() > 2.0 * abs(m.slide_left_m) / c.avoid_speed + 2.0:
            m.land(f"the slide of {m.slide_left_m:+.2f} m did not end in {m.elapsed():.1f} s", out)
            return
        m.move(0.0, _toward(m, target, c.avoid_speed), out)


class Decide(Handler):
    """Hover; the vision worker sends its DecisionResult by itself right after frame 3."""

    state = State.DECIDE
    acts_on_safety = True

    def on_event(self, m, event, out):
        _intruder_at_stop(m, event, out)

    def on_tick(self, m, out):
        c = m.cfg
        out.append(DroneCommand("hover"))
        if m.manoeuvre.obstacle_m is None:
            m.approach.broken = m.approach.broken or "no valid LIDAR distance at the stop"
        if m.approach.broken:
            m.retry_or_land(m.approach.broken, out)
            return
        d = m.approach.decision
        if d is None:
            if m.t - (m.approach.third_t or m.since) > c.decide_timeout_s:
                m.land_reason = "no decision in time"
                m.go(State.BACKOFF_TO_LAND, m.land_reason, out)
            return
        if d.side not in ("left", "right") or d.confidence < c.min_confidence:
            why = f"decision {d.side} with confidence {d.confidence:.2f} (< {c.min_confidence:.2f} or no side)"
            if c.lidar_probe and d.probe_side in ("left", "right"):
                m.retries = 0
                m.manoeuvre.probe = True
                m.log(out, "probe", f"{why}: the LIDAR probes the {d.probe_side}", side=d.probe_side)
                m.go(State.SIDESTEP, f"{why}: probe the {d.probe_side} with the LIDAR", out)
                return
            m.land_reason = f"{why}: not guessing into an obstacle"
            m.go(State.BACKOFF_TO_LAND, m.land_reason, out)
            return
        m.retries = 0   # the retry is per obstacle: the next one may need its own
        m.go(State.SIDESTEP, f"avoid to the {d.side}", out)


def _safety_while_avoiding(m, msg: Safety, out) -> None:
    m.manoeuvre.safety_count += 1
    m.log(out, "safety", f"SAFETY: {msg.distance_cm} cm (< {msg.safety_cm}) during {m.state.value}",
          distance_cm=msg.distance_cm, count=m.manoeuvre.safety_count)
    target = State.BACKOFF_TO_LAND if m.manoeuvre.safety_count > m.cfg.safety_limit else State.BACKOFF_SIDESTEP
    m.go(target, f"SAFETY at {msg.distance_cm} cm: stop forward motion, back off", out)


def _stop_front_x(m) -> float:
    """Where (m along the path) the obstacle of the stop stands: its range at the stop, or the default."""
    c, mv = m.cfg, m.manoeuvre
    return mv.stop_x + c.lidar_offset_m + (mv.obstacle_m or c.default_obstacle_m)


def _pass_end_x(m) -> float:
    """Where PASS ends (m along the path): past the front of everything the beam has read in the lane
    (the obstacle of the stop, and what stood behind it or blocked the lane while passing), by an
    obstacle's assumed depth, the hull and the margin."""
    c, mv = m.cfg, m.manoeuvre
    front = _stop_front_x(m)
    if mv.blocked_front_x is not None:
        front = max(front, mv.blocked_front_x)
    return front + c.obstacle_depth_m + c.hull_radius_m + c.lateral_margin_m


def _hit_x(m, cm: int) -> float:
    """Where (m along the path) the beam's reading ``cm`` puts what it hit."""
    return m.odo.x + m.cfg.lidar_offset_m + cm / 100.0


def _in_the_lane(m, cm: int) -> bool:
    """Whether what the beam reads ``cm`` ahead stands in the lane the avoidance will fly: short of where
    PASS ends plus the hull and the margin (the hull's front must stop clear of it), and before the goal.
    The same rule for the camera's side and the LIDAR's probe: "clear" is judged by where the reading puts
    the object, not by how far it is from the stop (after a pass blocked further on, the stop's range
    says nothing)."""
    c = m.cfg
    if beyond_goal(m, cm / 100.0):
        return False
    return _hit_x(m, cm) < _pass_end_x(m) + c.hull_radius_m + c.lateral_margin_m


def _behind_the_obstacle(m, cm: int, out) -> None:
    """SIDESTEP: a reading in the lane that puts its object deeper than the obstacle's front by more than
    ``clear_jump_m / 2`` is something standing behind it (a side box 1.2 m behind the frontal one, read
    while sliding past it): PASS must go past its front too, or the return to the line sweeps the hull
    into it (campaign flight side-4-left-d120 t01 of session 8)."""
    c, mv = m.cfg, m.manoeuvre
    front = _hit_x(m, cm)
    if front <= _stop_front_x(m) + c.clear_jump_m / 2.0:
        return
    if mv.blocked_front_x is None or front > mv.blocked_front_x + 0.05:
        m.log(out, "behind", f"{cm} cm ahead at y = {m.odo.y:+.2f} m, behind the obstacle: pass it too",
              distance_cm=cm, y=m.odo.y, front_x=front)
        mv.blocked_front_x = front if mv.blocked_front_x is None else max(front, mv.blocked_front_x)


class Sidestep(Handler):
    """Sideways with the beam on the obstacle until it reads the lane clear (:func:`_in_the_lane`) for the
    hull's half-width and the margin (the lane found: ``pass_y``), then on past that lane by the hull's
    half-width and ``lane_sweep_margin_m``: the beam is a line, the hull 52 cm wide, and what stands in
    the hull's outer half is only read so (a plain pole 0.1 m beyond the beam, invisible to the camera
    at the stop, was hit in example-cluttered). Anything read in the lane on the way starts the search
    again from there. PASS then flies back to ``pass_y`` while going forward."""

    state = State.SIDESTEP
    acts_on_safety = True

    def enter(self, m, out):
        c = m.cfg
        if m.manoeuvre.side == 0:
            dec = m.approach.decision
            m.manoeuvre.side = 1 if (dec.probe_side if m.manoeuvre.probe else dec.side) == "left" else -1
            m.manoeuvre.side_y0 = m.odo.y
            b = m.approach.decision.bearing_deg
            d = m.manoeuvre.obstacle_m or c.default_obstacle_m
            m.manoeuvre.min_offset = min(c.max_sidestep_m, abs(d * math.tan(math.radians(b)))) if b is not None else 0.0
        m.manoeuvre.clear_from_y = None
        m.manoeuvre.pass_y = None
        m.manoeuvre.swept_y = None

    def on_event(self, m, event, out):
        msg = getattr(event, "message", None)
        if isinstance(msg, Safety):
            _safety_while_avoiding(m, msg, out)
        elif isinstance(msg, Distance):
            mv, cm = m.manoeuvre, m.distance_cm
            if not _in_the_lane(m, cm):
                if mv.clear_from_y is None:
                    mv.clear_from_y = m.odo.y
                    m.log(out, "clear", f"LIDAR clear ({cm} cm) at y = {m.odo.y:+.2f} m", y=m.odo.y,
                          distance_cm=cm)
            else:
                if mv.clear_from_y is not None:
                    where = " beyond the lane found" if mv.pass_y is not None else ""
                    m.log(out, "blocked", f"LIDAR blocked again ({cm} cm) at y = {m.odo.y:+.2f} m{where}",
                          y=m.odo.y, distance_cm=cm)
                    mv.clear_from_y = None
                    mv.pass_y = mv.swept_y = None
                _behind_the_obstacle(m, cm, out)

    def on_tick(self, m, out):
        c, mv = m.cfg, m.manoeuvre
        offset = mv.side * (m.odo.y - mv.side_y0)
        sweep = c.hull_radius_m + c.lane_sweep_margin_m
        if offset > c.max_sidestep_m + (sweep if mv.pass_y is not None else 0.0):   # the lane: within it
            m.land_reason = f"no clear lane within {c.max_sidestep_m:.1f} m to the side"
            m.land(m.land_reason, out)
            return
        if (mv.pass_y is None and mv.clear_from_y is not None
                and mv.side * (m.odo.y - mv.clear_from_y) >= c.hull_radius_m + c.lateral_margin_m
                and offset >= mv.min_offset):
            mv.pass_y = mv.swept_y = m.odo.y
            m.log(out, "lane", f"lane clear at y = {m.odo.y:+.2f} m: the beam sweeps the hull's outer half "
                  "beyond it", y=m.odo.y)
        _note_swept(m)
        if mv.pass_y is not None and mv.side * (m.odo.y - mv.pass_y) >= sweep:
            found = mv.side * (mv.pass_y - mv.side_y0)
            m.go(State.PASS, f"lane clear {found:.2f} m to the {'left' if mv.side > 0 else 'right'}", out)
            return
        m.move(0.0, mv.side * c.avoid_speed, out)


def _note_swept(m) -> None:
    """Keep the farthest y toward the side reached since the lane was found: the beam has read the lane
    clear all the way out to it (anything in the lane would have sent SIDESTEP on, or PASS back to it)."""
    mv = m.manoeuvre
    if mv.pass_y is not None and (mv.swept_y is None or mv.side * (m.odo.y - mv.swept_y) > 0):
        mv.swept_y = m.odo.y


def _pass_lane_y(m) -> float:
    """The y PASS holds: the hull's half-width + ``lane_sweep_margin_m`` inside the farthest y the beam
    swept (the drone drifts on ~0.15 m after the slide, and that strip is read too), never nearer the
    obstacle than the lane found."""
    c, mv = m.cfg, m.manoeuvre
    inside = (mv.swept_y if mv.swept_y is not None else mv.pass_y) - mv.side * (c.hull_radius_m + c.lane_sweep_margin_m)
    return inside if mv.side * (inside - mv.pass_y) > 0 else mv.pass_y


class Pass(Handler):
    """Forward past the obstacle, over to the lane the beam swept (:func:`_pass_lane_y`). A reading in the
    lane (:func:`_in_the_lane`) while the beam is within the hull's width of it: sidestep more."""

    state = State.PASS
    acts_on_safety = True

    def enter(self, m, out):
        mv = m.manoeuvre
        if mv.pass_y is None:
            mv.pass_y = m.odo.y
        mv.pass_target_x = _pass_end_x(m)
        target = mv.pass_target_x
        m.log(out, "pass", f"forward past the obstacle to x = {target:.2f} m, the lane found at y = {mv.pass_y:+.2f} m",
              target_x=target, lane_y=mv.pass_y)

    def on_event(self, m, event, out):
        msg = getattr(event, "message", None)
        if isinstance(msg, Safety):
            _safety_while_avoiding(m, msg, out)
            return
        if not isinstance(msg, Distance):
            return
        c, mv, cm = m.cfg, m.manoeuvre, m.distance_cm
        near = cm / 100.0 < c.pass_stop_m and not beyond_goal(m, cm / 100.0)
        in_lane = _in_the_lane(m, cm) and abs(m.odo.y - _pass_lane_y(m)) <= c.hull_radius_m + c.lane_sweep_margin_m
        if near or in_lane:
            m.log(out, "blocked", f"{cm} cm ahead at y = {m.odo.y:+.2f} m while passing: sidestep more",
                  distance_cm=cm, y=m.odo.y)
            front = _hit_x(m, cm)
            if mv.blocked_front_x is None or front > mv.blocked_front_x:
                mv.blocked_front_x = front
            mv.clear_from_y = None
            m.go(State.SIDESTEP, f"lane ahead blocked at {cm} cm", out)

    def on_tick(self, m, out):
        c, mv = m.cfg, m.manoeuvre
        _note_swept(m)
        if at_goal(m):
            m.go(State.BRAKE_FOR_GOAL, f"goal reached while passing ({m.odo.x:.2f} m from the take-off point, "
                 f"{m.odo.y - m.line_y:+.2f} m beside the line)", out)
            return
        if m.odo.x >= mv.pass_target_x:
            mv.lane_y = m.odo.y
            if c.return_to_line and abs(m.line_y - m.odo.y) > c.line_tolerance_m:
                m.go(State.RETURN_TO_LINE, f"past the obstacle (x = {m.odo.x:.2f} m): back to the take-off line "
                     f"({m.line_y - m.odo.y:+.2f} m), sideways", out)
            else:
                m.go(State.REARM, f"past the obstacle (x = {m.odo.x:.2f} m): re-arm the triggers", out)
            return
        m.move(c.avoid_speed, _toward(m, _pass_lane_y(m), c.return_speed), out)


class ReturnToLine(Handler):
    """Sideways back to the take-off line, not forward, the Nano still PASSIVE: the next obstacle comes
    into the beam here, before the drone moves toward it. On the line with the LIDAR reading far enough
    for the Nano to arm threshold 1 cleanly: re-arm. Nearer (and before the goal line): back to the lane."""

    state = State.RETURN_TO_LINE
    acts_on_safety = True

    def enter(self, m, out):
        out.append(DroneCommand("hover"))

    def on_event(self, m, event, out):
        msg = getattr(event, "message", None)
        if isinstance(msg, Safety):
            m.log(out, "safety", f"SAFETY: {msg.distance_cm} cm (< {msg.safety_cm}) while returning to the line",
                  distance_cm=msg.distance_cm)
            m.go(State.BACK_TO_LANE, f"SAFETY at {msg.distance_cm} cm: back to the lane flown", out)

    def on_tick(self, m, out):
        c = m.cfg
        clear = m.retry_clear_cm()
        cm = m.distance_cm
        if clear is not None and cm < clear and not beyond_goal(m, cm / 100.0):
            m.log(out, "blocked", f"{cm} cm ahead at y = {m.odo.y:+.2f} m while returning: an obstacle too near "
                  f"for three triggers (the Nano arms threshold 1 beyond {clear} cm)", distance_cm=cm, y=m.odo.y)
            m.go(State.BACK_TO_LANE, f"the next obstacle at {cm} cm: keep the lane flown", out)
            return
        if abs(m.line_y - m.odo.y) <= c.line_tolerance_m:
            m.go(State.REARM, f"on the take-off line, the LIDAR reads {cm} cm: re-arm the triggers", out)
            return
        m.move(0.0, _toward(m, m.line_y, c.return_speed), out)


class BackToLane(Handler):
    """Back to the lane PASS flew (free ahead as far as the LIDAR read), then re-arm there; the flight goes
    on beside the take-off line (the goal is reached wherever the drone is laterally)."""

    state = State.BACK_TO_LANE

    def enter(self, m, out):
        out.append(DroneCommand("hover"))

    def on_tick(self, m, out):
        c = m.cfg
        lane = m.manoeuvre.lane_y if m.manoeuvre.lane_y is not None else m.odo.y
        if abs(lane - m.odo.y) <= c.line_tolerance_m:
            m.go(State.REARM, f"back in the lane ({m.odo.y - m.line_y:+.2f} m beside the line): re-arm", out)
            return
        m.move(0.0, _toward(m, lane, c.return_speed), out)


class Backoff(Handler):
    """Backwards along the path just flown (known free)."""

    def enter(self, m, out):
        m.manoeuvre.backoff_from_x = m.odo.x
        out.append(DroneCommand("hover"))

    def backed(self, m) -> float:
        return m.manoeuvre.backoff_from_x - m.odo.x


class BackoffAfterSafety(Backoff):
    """After a SAFETY (or before landing): back off ``backoff_m`` once SAFETY has stopped, then ``done``."""

    def on_tick(self, m, out):
        c = m.cfg
        backed = self.backed(m)
        recent = m.last_safety_t is not None and m.t - m.last_safety_t < c.safety_clear_s
        if backed >= c.backoff_m and not recent:
            self.done(m, backed, out)
            return
        if backed > c.backoff_limit_factor * c.backoff_m:  # still SAFETY after this far: something follows us
            m.land("SAFETY does not clear while backing off", out)
            return
        m.move(-c.backoff_speed, 0.0, out)

    def done(self, m, backed, out):
        raise NotImplementedError


class BackoffSidestep(BackoffAfterSafety):
    state = State.BACKOFF_SIDESTEP

    def done(self, m, backed, out):
        m.go(State.SIDESTEP, f"backed off {backed:.2f} m: sidestep more", out)


class BackoffToLand(BackoffAfterSafety):
    state = State.BACKOFF_TO_LAND

    def done(self, m, backed, out):
        m.land(m.land_reason or "backed off", out)


class BackoffRetry(Backoff):
    """Until the LIDAR reads where the Nano re-arms threshold 1 (from its CONFIG), then approach again."""

    state = State.BACKOFF_RETRY

    def on_tick(self, m, out):
        c = m.cfg
        backed = self.backed(m)
        clear = m.retry_clear_cm()
        if backed >= c.backoff_m and m.lidar_fresh() and m.distance_cm >= clear:
            m.go(State.REARM, f"backed off {backed:.2f} m, the LIDAR reads {m.distance_cm} cm: "
                 "re-arm and approach again", out)
        elif backed >= c.retry_backoff_max_m:
            lidar = f"reads {m.distance_cm} cm" if m.lidar_fresh() else "is not valid"
            m.land(f"no decision: {m.approach.broken}; backed off {backed:.2f} m and the LIDAR {lidar}", out)
        else:
            m.move(-c.backoff_speed, 0.0, out)


class Rearm(Handler):
    state = State.REARM

    def enter(self, m, out):
        m.rearm_tries = 1
        out.append(DroneCommand("hover"))
        out.append(NanoCommand("SET_MODE", "ACTIVE"))

    def on_event(self, m, event, out):
        if not isinstance(event, CommandResult) or event.command != "SET_MODE":
            return
        if event.ok:
            m.nano_mode = int(OpMode.ACTIVE)
            m.new_approach(count=False)
            m.go(State.CRUISE, "re-armed (ACK): on toward the goal", out)
        elif m.rearm_tries < m.cfg.rearm_attempts:
            m.rearm_tries += 1
            out.append(NanoCommand("SET_MODE", "ACTIVE"))
        else:
            m.land("the Nano could not be re-armed: flying on would be blind", out)

    def on_tick(self, m, out):
        out.append(DroneCommand("hover"))
        if m.elapsed() > m.cfg.rearm_timeout_s:
            m.land("no answer to SET_MODE ACTIVE: flying on would be blind", out)


class HoldLidar(Handler):
    """Hover while the LIDAR is not valid; back to ``resume`` when it is, land after lidar_recover_s."""

    def __init__(self, resume: State):
        self.resume = resume
        self.state = HOLD_LIDAR[resume]

    def enter(self, m, out):
        out.append(DroneCommand("hover"))

    def on_tick(self, m, out):
        out.append(DroneCommand("hover"))
        if m.lidar_fresh():
            m.go(self.resume, f"LIDAR valid again ({m.distance_cm} cm)", out)
        elif m.elapsed() > m.cfg.lidar_recover_s:
            m.land(f"LIDAR not valid for {m.elapsed():.1f} s", out)


class HoldVideo(Handler):
    state = State.HOLD_VIDEO

    def enter(self, m, out):
        out.append(DroneCommand("hover"))

    def on_tick(self, m, out):
        c = m.cfg
        out.append(DroneCommand("hover"))
        if m.video_age is not None and m.video_age <= c.video_stall_s:
            m.go(State.CRUISE, "video back", out)
        elif m.elapsed() > c.video_recover_s:
            m.land("video stalled for too long", out)


class HoldLink(Handler):
    state = State.HOLD_LINK

    def enter(self, m, out):
        out.append(DroneCommand("hover"))

    def on_tick(self, m, out):
        out.append(DroneCommand("hover"))
        if m.elapsed() >= m.cfg.failsafe_hover_s:
            m.land("link lost", out)


class Hover(Handler):
    """The operator said hover: hold position until the next operator command, land after a timeout."""

    state = State.HOVER

    def enter(self, m, out):
        out.append(DroneCommand("hover"))

    def on_tick(self, m, out):
        out.append(DroneCommand("hover"))
        if m.elapsed() > m.cfg.operator_hover_timeout_s:
            m.land(f"no operator command for {m.cfg.operator_hover_timeout_s:.0f} s in HOVER", out)


class Land(Handler):
    state = State.LAND

    def enter(self, m, out):
        out.append(DroneCommand("land"))

    def on_tick(self, m, out):
        nav = m.nav
        if nav is not None and nav.control == "LANDED":
            m.go(State.DONE, "landed", out)
            ok = m.success_on_landing
            m.finish("goal reached" if ok else "landed", ok, m.land_reason, out)
        elif m.elapsed() > m.cfg.land_timeout_s:
            m.go(State.DONE, "no LANDED state from the drone", out)
            m.finish("landing not confirmed", False, m.land_reason, out)


class Done(Handler):
    state = State.DONE


class Emergency(Handler):
    state = State.EMERGENCY

    def enter(self, m, out):
        m.finish("emergency", False, m.emergency_reason, out)


HANDLERS = {h.state: h for h in (
    Preflight(), Takeoff(), Cruise(), BrakeForDecision(), BrakeForRetry(), BrakeForGoal(), BrakeToLand(),
    BrakeForSighting(), Decide(), Sidestep(), Pass(), ReturnToLine(), BackToLane(), SlideClear(), BackoffSidestep(),
    BackoffRetry(), BackoffToLand(), Rearm(),
    *(HoldLidar(s) for s in HOLD_LIDAR), HoldVideo(), HoldLink(), Hover(), Land(), Done(), Emergency())}
assert set(HANDLERS) == set(State), "every state has its handler"
