"""The transition table: one test per state and one per transition (each source of each row), every one
driving the machine through real events; the table in docs/flying.md is the one the code renders."""

from __future__ import annotations

import pathlib
import sys

import pytest

from groundstation.mission import (CameraSighting, CommandResult, DecisionResult, DroneCommand, Finished, FrameResult, LogEvent,
                                   NanoCommand, Operator, State)
from groundstation.mission.machine import Mission, TransitionError
from groundstation.mission.table import TRANSITIONS, markdown
from groundstation.protocol import DistFlag, Mode, ModeReason, OpMode, Safety

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from test_mission_machine import Script  # noqa: E402

S = State
DOCS = pathlib.Path(__file__).resolve().parents[2] / "docs" / "flying.md"


# --- reaching each state through real events ------------------------------------------------------------
def _approach(s):
    s.approach(between=0.4)


def _safety(s, cm=55):
    s.nano(Safety(time_ms=int(s.t * 1000), distance_cm=cm, safety_cm=60))


def _cruise(s):
    s.boot_and_fly()
    s.run(0.3)


def _decide(s):
    _cruise(s)
    _approach(s)
    s.until_state(S.DECIDE, 5)


def _sidestep(s):
    _decide(s)
    s.feed(DecisionResult(s.t, "right", -10.0, 0.9, "scripted", cycle=s.m.cycle))
    s.until_state(S.SIDESTEP, 2)
    s.run(0.2)


def _pass(s):
    _sidestep(s)
    s.distance_cm = 480
    s.until_state(S.PASS, 10)
    s.run(0.2)


def _return(s):
    _pass(s)
    s.until_state(S.RETURN_TO_LINE, 30)
    s.run(0.8)


def _retry(s):
    _cruise(s)
    _safety(s)
    s.until_state(S.BACKOFF_RETRY, 5)


def _beyond_goal(s):
    _cruise(s)
    s.m.odo.x = 5.0
    s.trigger(1, 150)      # 5 + 0.15 + 1.5 m: beyond the 6 m goal, ignored


def _sighting(s, left=-0.2, right=-0.3, nearest=1.1, times=2):
    """The cruise watch sees points in the hull's way beside the beam, ``times`` frames in a row."""
    for _ in range(times):
        s.feed(CameraSighting(s.t, s.m.since, True, 8, nearest, left, right, 300, 1.5, 1))
        s.run(0.2)


def _slide(s):
    _cruise(s)
    _sighting(s)
    s.until_state(S.SLIDE_CLEAR, 5)
    s.run(0.2)


def _lidar_bad(s):
    s.dist_flags = DistFlag.VALID | DistFlag.STALE
    s.run(0.15)


REACH = {
    S.PREFLIGHT: lambda s: s.step(),
    S.TAKEOFF: lambda s: s.until_state(S.TAKEOFF, 5),
    S.CRUISE: _cruise,
    S.BRAKE_FOR_DECISION: lambda s: (_cruise(s), _approach(s)),
    S.BRAKE_FOR_RETRY: lambda s: (_cruise(s), _safety(s)),
    S.BRAKE_FOR_GOAL: lambda s: (_cruise(s), setattr(s.m.odo, "x", 6.05), s.step()),
    S.BRAKE_TO_LAND: lambda s: (_beyond_goal(s), setattr(s, "distance_cm", 70), s.run(0.2)),
    S.BRAKE_FOR_SIGHTING: lambda s: (_cruise(s), _sighting(s, times=1), s.feed(
        CameraSighting(s.t, s.m.since, True, 8, 1.1, -0.2, -0.3, 300, 1.5, 2))),
    S.SLIDE_CLEAR: _slide,
    S.DECIDE: _decide,
    S.SIDESTEP: _sidestep,
    S.PASS: _pass,
    S.RETURN_TO_LINE: _return,
    S.BACK_TO_LANE: lambda s: (_return(s), setattr(s, "distance_cm", 120), s.until_state(S.BACK_TO_LANE, 1)),
    S.BACKOFF_SIDESTEP: lambda s: (_sidestep(s), _safety(s)),
    S.BACKOFF_RETRY: _retry,
    S.BACKOFF_TO_LAND: lambda s: (_decide(s), s.feed(DecisionResult(s.t, "none", None, 0.0, "no", cycle=s.m.cycle)),
                                  s.until_state(S.BACKOFF_TO_LAND, 2)),
    S.REARM: lambda s: (_retry(s), setattr(s, "distance_cm", 170), s.until_state(S.REARM, 5)),
    S.HOLD_LIDAR_CRUISE: lambda s: (_cruise(s), _lidar_bad(s)),
    S.HOLD_LIDAR_SIDESTEP: lambda s: (_sidestep(s), _lidar_bad(s)),
    S.HOLD_LIDAR_PASS: lambda s: (_pass(s), _lidar_bad(s)),
    S.HOLD_LIDAR_RETURN: lambda s: (_return(s), _lidar_bad(s)),
    S.HOLD_VIDEO: lambda s: (_cruise(s), setattr(s, "video_up", False), s.until_state(S.HOLD_VIDEO, 3)),
    S.HOLD_LINK: lambda s: (_cruise(s), setattr(s, "link_up", False), s.until_state(S.HOLD_LINK, 3)),
    S.HOVER: lambda s: (_cruise(s), s.feed(Operator(s.t, "hover"))),
    S.LAND: lambda s: (_cruise(s), s.feed(Operator(s.t, "land"))),
    S.DONE: lambda s: (_cruise(s), s.feed(Operator(s.t, "land")), s.until_state(S.DONE, 5)),
    S.EMERGENCY: lambda s: (_cruise(s), setattr(s, "emergency", True), s.step()),
}

# what each state commands when it is entered (the handler's enter)
ENTRY = {
    S.PREFLIGHT: NanoCommand("GET_CONFIG"), S.TAKEOFF: DroneCommand("takeoff"), S.LAND: DroneCommand("land"),
    S.REARM: NanoCommand("SET_MODE", "ACTIVE"),
    **{st: DroneCommand("hover") for st in (S.BRAKE_FOR_DECISION, S.BRAKE_FOR_RETRY, S.BRAKE_FOR_GOAL, S.BRAKE_TO_LAND,
                                            S.BRAKE_FOR_SIGHTING, S.SLIDE_CLEAR,
                                            S.BACKOFF_SIDESTEP, S.BACKOFF_RETRY, S.BACKOFF_TO_LAND,
                                            S.HOLD_LIDAR_CRUISE, S.HOLD_LIDAR_SIDESTEP, S.HOLD_LIDAR_PASS,
                                            S.RETURN_TO_LINE, S.BACK_TO_LANE, S.HOLD_LIDAR_RETURN,
                                            S.HOLD_VIDEO, S.HOLD_LINK, S.HOVER)},
}


def _moves(s):
    return [a for a in s.of(DroneCommand) if a.command == "move"][-3:]


# what each state does while it lasts, checked on the commands after one more period
WHILE = {
    S.CRUISE: lambda s: _moves(s) and all(a.pitch < 0 for a in _moves(s)),
    S.SIDESTEP: lambda s: _moves(s) and all(a.roll > 0 for a in _moves(s)),             # to the right
    S.PASS: lambda s: all(a.pitch < 0 for a in _moves(s)),
    # sideways back to the left (the sidestep went right), not forward
    S.RETURN_TO_LINE: lambda s: _moves(s) and all(a.roll < 0 and a.pitch > -0.02 for a in _moves(s)),
    S.BACK_TO_LANE: lambda s: s.of(DroneCommand)[-1].command == "move" and s.of(DroneCommand)[-1].roll > 0,
    # away from the sighting on the right (roll < 0: to the left), not forward
    S.SLIDE_CLEAR: lambda s: _moves(s) and all(a.roll < 0 and a.pitch > -0.02 for a in _moves(s)),
    S.BACKOFF_SIDESTEP: lambda s: s.of(DroneCommand)[-1].command == "move" and s.of(DroneCommand)[-1].pitch > 0,
    S.BACKOFF_RETRY: lambda s: s.of(DroneCommand)[-1].command == "move" and s.of(DroneCommand)[-1].pitch > 0,
    S.BACKOFF_TO_LAND: lambda s: s.of(DroneCommand)[-1].command == "move" and s.of(DroneCommand)[-1].pitch > 0,
    S.DONE: lambda s: s.of(Finished)[0].outcome == "landed",
    S.EMERGENCY: lambda s: s.of(Finished)[0].outcome == "emergency",
}


@pytest.mark.parametrize("state", list(State), ids=lambda st: st.value)
def test_each_state_is_reached_and_does_its_job(state):
    s = Script()
    REACH[state](s)
    assert s.m.state == state
    n = len(s.actions)
    entered = [i for i, a in enumerate(s.actions) if isinstance(a, LogEvent) and a.kind == "state"
               and a.data["to"] == state.value]
    start = entered[-1] if entered else 0
    if state in ENTRY:
        assert ENTRY[state] in s.actions[start:], s.actions[start:start + 5]
    s.step()
    if state in WHILE:
        assert WHILE[state](s), s.actions[n:]
    if state in (S.DONE, S.EMERGENCY):
        assert not [a for a in s.actions[n:] if isinstance(a, (DroneCommand, NanoCommand))]


# --- firing each transition -------------------------------------------------------------------------------
def _stopped_link(s):
    s.link_up = False
    s.run_until(lambda: s.m.state != s.source, 3)


def _until(target, limit=15):
    return lambda s: s.until_state(target, limit)


def _rearm_refused(s):
    for _ in range(2):
        s.feed(CommandResult(s.t, "SET_MODE", False, "no ACK"))


def _persistent_safety(s):
    while s.m.state in (S.BACKOFF_SIDESTEP, S.BACKOFF_TO_LAND, S.SIDESTEP):
        _safety(s, 50)
        s.run(0.1)
        assert s.t < 60


def _broken_in_decide(s):
    s.feed(FrameResult(s.t, 1, False, reason="late failure"))
    s.step()


# (on, target, when) -> (overrides of MissionConfig, how to fire it from the source, expected why or reason)
SCENARIOS = {
    ("tick", S.TAKEOFF, "every preflight check passes, the Nano's CONFIG included"):
        ({}, _until(S.TAKEOFF, 5), "preflight passed"),
    ("CONFIG", S.DONE, "the Nano's configuration cannot work with the mission: refused (a T3 too "
     "near for braking at cruise_speed is first raised with SET_CONFIG, thresholds_follow_speed)"):
        ({}, lambda s: (s.nano_config.update(distance_rate_hz=2), s.nano(s.config_message())), "rate 2 Hz"),
    ("CommandResult", S.DONE, "the Nano refused the SET_CONFIG of the thresholds for cruise_speed"):
        ({"cruise_speed": 1.0, "max_tilt": 0.6}, lambda s: (setattr(s, "accept_set_config", False), s.nano(s.config_message()),
                                           s.step()), "the Nano refused the thresholds for 1 m/s"),
    ("tick", S.DONE, "a check still fails after preflight_timeout_s"):
        ({"preflight_timeout_s": 1.0}, lambda s: (setattr(s, "battery", 20.0), s.until_state(S.DONE, 3)),
         "battery 20 %"),
    ("Operator", S.DONE, "any operator command (or Abort) before take-off"):
        ({}, lambda s: s.feed(Operator(s.t, "hover")), "operator: hover"),
    ("tick", S.CRUISE, "airborne for settle_s"): ({}, _until(S.CRUISE, 5), "airborne at 1.00 m"),
    ("tick", S.LAND, "not airborne after takeoff_timeout_s"):
        ({"takeoff_timeout_s": 0.5}, lambda s: (setattr(s, "_airborne_at", 1e9), s.until_state(S.LAND, 2)),
         "the drone did not take off"),
    ("tick", S.BRAKE_FOR_GOAL, "the goal line within the stopping distance"):
        ({}, lambda s: (setattr(s.m.odo, "x", 6.05), s.step()), "goal reached (6."),
    ("TRIGGER", S.BRAKE_FOR_DECISION, "TRIGGER 3 of a clean approach (the Nano is PASSIVE)"):
        ({}, _approach, "third trigger"),
    ("TRIGGER", S.BRAKE_FOR_RETRY, "a TRIGGER skipped, or two measured outside spacing_min_m..spacing_max_m"):
        ({}, lambda s: (s.trigger(1), s.run(0.2), s.trigger(2, 148)), "TRIGGER 1 and 2 measured 150 and 148 cm"),
    ("FrameResult", S.BRAKE_FOR_RETRY, "no frame for a trigger"):
        ({}, lambda s: (s.trigger(1), s.feed(FrameResult(s.t, 1, False, reason="video stalled"))),
         "no frame for trigger 1: video stalled"),
    ("SAFETY", S.BRAKE_FOR_RETRY, "SAFETY while cruising, unless from beyond the goal line with the hull's margin "
     "kept there"): ({}, _safety, "SAFETY at 55 cm while cruising"),
    ("MODE", S.BRAKE_FOR_RETRY, "PASSIVE after the third trigger, but TRIGGER 3 never came"):
        ({}, lambda s: (s.trigger(1), s.run(0.3), s.trigger(2), s.run(0.3),
                        s.nano(Mode(time_ms=int(s.t * 1000), mode=OpMode.PASSIVE, reason=ModeReason.THIRD_TRIGGER))),
         "the Nano went PASSIVE but TRIGGER 3 never arrived"),
    ("DISTANCE", S.BRAKE_FOR_RETRY, "under the Nano's T3 - missed_trigger_margin_cm with fewer than three TRIGGERs"):
        ({}, lambda s: (setattr(s, "distance_cm", 109), s.run(0.2)), "the LIDAR reads 109 cm with no TRIGGER"),
    ("DISTANCE", S.BRAKE_TO_LAND,
     "under emergency_stop_m outside an approach (beyond the goal), unless the goal line comes first with "
     "the hull and its margin (but always under hull + margin)"):
        ({}, lambda s: (s.m.odo.__setattr__("x", 5.0), s.trigger(1, 150), setattr(s, "distance_cm", 70), s.run(0.2)),
         "70 cm from what lies beyond the goal"),
    ("CameraSighting", S.BRAKE_FOR_SIGHTING,
     "watch_confirmations sightings in a row of points in the hull's way beside the beam (within "
     "hull_radius_m + watch_margin_m of it, nearer than T1 and than the LIDAR's reading / watch_lidar_factor, "
     "before the goal), all on one side of the beam"):
        ({}, _sighting, "slide 0.31 m to the left"),
    ("CameraSighting", S.BRAKE_TO_LAND, "the same, on both sides of the beam (something across the "
     "way that the LIDAR does not see), or a slide that would end beyond max_sidestep_m from the take-off line"):
        ({}, lambda s: _sighting(s, left=0.1, right=-0.2), "across the way"),
    ("tick", S.SLIDE_CLEAR, "stopped"): ({}, _until(S.SLIDE_CLEAR, 5), "slide +0.31 m"),
    ("tick", S.CRUISE, "slid away from the sighting until its inner edge is hull_radius_m + "
     "lateral_margin_m beside the beam (the Nano still ACTIVE: its triggers armed)"):
        ({}, _until(S.CRUISE, 10), "clear of the sighting"),
    ("tick", S.LAND, "not there after twice the slide's time at avoid_speed, and 2 s"):
        ({}, lambda s: (setattr(s, "stuck", True), s.until_state(S.LAND, 10)), "did not end"),
    ("SAFETY", S.BACKOFF_TO_LAND, "SAFETY while sliding"): ({}, _safety, "SAFETY at 55 cm while sliding"),
    ("tick", S.DECIDE, "stopped (under brake_speed, or brake_timeout_s)"):
        ({}, _until(S.DECIDE, 5), "obstacle at 110 cm"),
    ("tick", S.BACKOFF_RETRY, "stopped; approach_retries left for this obstacle"):
        ({}, _until(S.BACKOFF_RETRY, 5), "retry 1 of 1"),
    ("tick", S.BACKOFF_TO_LAND, "stopped; no retry left"):
        ({"approach_retries": 0}, _until(S.BACKOFF_TO_LAND, 5), "no decision: SAFETY at 55 cm"),
    ("tick", S.LAND, "stopped: success"): ({}, _until(S.LAND, 5), "goal reached"),
    ("tick", S.LAND, "stopped"): ({}, _until(S.LAND, 5), "70 cm from what lies beyond the goal"),
    ("tick", S.SIDESTEP, "a side with confidence >= min_confidence"):
        ({}, lambda s: (s.feed(DecisionResult(s.t, "left", 10.0, 0.9, "ok", cycle=s.m.cycle)), s.step()),
         "avoid to the left"),
    ("tick", S.BACKOFF_RETRY, "the approach was broken (or no range at the stop, or a DISTANCE or SAFETY since "
     "TRIGGER 3 nearer than its obstacle by stop_range_tolerance_m); a retry left"):
        ({}, _broken_in_decide, "no frame for trigger 1: late failure: back off to 165 cm"),
    ("tick", S.BACKOFF_TO_LAND, "the approach was broken (the same); no retry left"):
        ({"approach_retries": 0}, _broken_in_decide, "no decision: no frame for trigger 1: late failure"),
    ("tick", S.BACKOFF_TO_LAND, "side none, or confidence under min_confidence; no probe side (or lidar_probe off)"):
        ({}, lambda s: (s.feed(DecisionResult(s.t, "right", -10.0, 0.2, "weak", cycle=s.m.cycle)), s.step()),
         "not guessing into an obstacle"),
    ("tick", S.SIDESTEP, "side none, or confidence under min_confidence; the vision names a probe side (one where "
                         "it saw no side obstacle) and lidar_probe: the LIDAR probes it"):
        ({}, lambda s: (s.feed(DecisionResult(s.t, "none", None, 0.0, "hover", cycle=s.m.cycle, probe_side="left")),
                        s.step()), "probe the left with the LIDAR"),
    ("tick", S.BACKOFF_TO_LAND, "no decision within decide_timeout_s of TRIGGER 3"):
        ({"decide_timeout_s": 2.0}, _until(S.BACKOFF_TO_LAND, 5), "no decision in time"),
    ("tick", S.PASS, "the beam read the lane clear (nothing short of the pass's end) for hull_radius_m + "
                     "lateral_margin_m, the decided bearing reached, then hull_radius_m + lane_sweep_margin_m beyond it"):
        ({}, lambda s: (setattr(s, "distance_cm", 480), s.until_state(S.PASS, 10)), "lane clear"),
    ("tick", S.LAND, "farther than max_sidestep_m without a lane (its outer-half sweep may go beyond)"):
        ({"max_sidestep_m": 0.5}, _until(S.LAND, 10), "no clear lane within 0.5 m to the side"),
    ("SAFETY", S.BACKOFF_SIDESTEP, "at most safety_limit SAFETY episodes"): ({}, _safety, "SAFETY at 55 cm"),
    ("SAFETY", S.BACKOFF_TO_LAND, "more than safety_limit SAFETY episodes"):
        ({"safety_limit": 0}, _safety, "SAFETY at 55 cm"),
    ("tick", S.BRAKE_FOR_GOAL, "the goal line within the stopping distance: the goal is reached wherever the drone is laterally"):
        ({}, lambda s: (setattr(s.m.odo, "x", 6.05), s.step()), "goal reached while passing"),
    ("tick", S.REARM, "past the obstacle's assumed depth, on the take-off line (or keep_offset)"):
        ({"return_to_line": False}, _until(S.REARM, 30), "past the obstacle"),
    ("tick", S.RETURN_TO_LINE, "past the obstacle's assumed depth, off the take-off line"):
        ({}, _until(S.RETURN_TO_LINE, 30), "back to the take-off line"),
    ("tick", S.REARM, "on the take-off line, the LIDAR reading retry_clear_cm or more (or what lies beyond the goal)"):
        ({}, _until(S.REARM, 20), "on the take-off line, the LIDAR reads 480 cm"),
    ("tick", S.BACK_TO_LANE,
     "the LIDAR reads under retry_clear_cm, before the goal: the next obstacle, too near for three triggers"):
        ({}, lambda s: (setattr(s, "distance_cm", 120), s.run(0.2)), "the next obstacle at 120 cm"),
    ("SAFETY", S.BACK_TO_LANE, "SAFETY while returning"): ({}, _safety, "SAFETY at 55 cm"),
    ("tick", S.REARM, "back in the lane PASS flew (known free ahead): re-arm there"):
        ({}, _until(S.REARM, 20), "back in the lane"),
    ("DISTANCE", S.SIDESTEP, "something under pass_stop_m ahead, or short of the pass's end with the beam within "
                             "the hull's width of the lane, before the goal line"):
        ({}, lambda s: (setattr(s, "distance_cm", 150), s.run(0.2)), "lane ahead blocked at 150 cm"),
    ("tick", S.SIDESTEP, "backoff_m flown back, no SAFETY for safety_clear_s"):
        ({}, _until(S.SIDESTEP, 10), "sidestep more"),
    ("tick", S.LAND, "backoff_m flown back, no SAFETY for safety_clear_s"):
        ({}, _until(S.LAND, 10), "decision none with confidence 0.00"),
    ("tick", S.LAND, "SAFETY still after backoff_limit_factor x backoff_m"):
        ({}, _persistent_safety, "SAFETY does not clear while backing off"),
    ("tick", S.REARM, "backoff_m flown back and the LIDAR reads T1 + hysteresis + retry_margin_cm"):
        ({}, lambda s: (setattr(s, "distance_cm", 166), s.until_state(S.REARM, 5)), "the LIDAR reads 166 cm"),
    ("tick", S.LAND, "retry_backoff_max_m flown back without that reading"):
        ({}, lambda s: (setattr(s, "distance_cm", 164), s.until_state(S.LAND, 10)), "the LIDAR reads 164 cm"),
    ("CommandResult", S.CRUISE, "SET_MODE ACTIVE acknowledged"):
        ({}, lambda s: s.feed(CommandResult(s.t, "SET_MODE", True, "ack")), "re-armed (ACK)"),
    ("CommandResult", S.LAND, "SET_MODE ACTIVE failed rearm_attempts times"):
        ({}, _rearm_refused, "the Nano could not be re-armed"),
    ("tick", S.LAND, "no answer for rearm_timeout_s"):
        ({}, _until(S.LAND, 6), "no answer to SET_MODE ACTIVE"),
    ("tick", S.HOLD_LIDAR_CRUISE, "LIDAR not valid (flags, or no valid DISTANCE for lidar_timeout_s)"):
        ({}, lambda s: (setattr(s, "distance_up", False), s.run(0.6)), "no valid DISTANCE for 0.5 s"),
    ("tick", S.HOLD_LIDAR_SIDESTEP, "LIDAR not valid"):
        ({}, lambda s: (setattr(s, "distance_up", False), s.run(0.6)), "no valid DISTANCE for 0.5 s"),
    ("tick", S.HOLD_LIDAR_PASS, "LIDAR not valid"):
        ({}, lambda s: (setattr(s, "distance_up", False), s.run(0.6)), "no valid DISTANCE for 0.5 s"),
    ("tick", S.CRUISE, "LIDAR valid again"):
        ({}, lambda s: (setattr(s, "dist_flags", DistFlag.VALID), s.run(0.2)), "LIDAR valid again"),
    ("tick", S.SIDESTEP, "LIDAR valid again"):
        ({}, lambda s: (setattr(s, "dist_flags", DistFlag.VALID), s.run(0.2)), "LIDAR valid again"),
    ("tick", S.PASS, "LIDAR valid again"):
        ({}, lambda s: (setattr(s, "dist_flags", DistFlag.VALID), s.run(0.2)), "LIDAR valid again"),
    ("tick", S.HOLD_LIDAR_RETURN, "LIDAR not valid"):
        ({}, lambda s: (setattr(s, "distance_up", False), s.run(0.6)), "no valid DISTANCE for 0.5 s"),
    ("tick", S.RETURN_TO_LINE, "LIDAR valid again"):
        ({}, lambda s: (setattr(s, "dist_flags", DistFlag.VALID), s.run(0.2)), "LIDAR valid again"),
    ("tick", S.LAND, "LIDAR not valid for lidar_recover_s"): ({}, _until(S.LAND, 5), "LIDAR not valid for 3."),
    ("tick", S.HOLD_VIDEO, "no new video frame for video_stall_s"):
        ({}, lambda s: (setattr(s, "video_up", False), s.until_state(S.HOLD_VIDEO, 2)), "video stalled"),
    ("tick", S.CRUISE, "video back"): ({}, lambda s: (setattr(s, "video_up", True), s.step()), "video back"),
    ("tick", S.LAND, "stalled for video_recover_s"): ({}, _until(S.LAND, 8), "video stalled for too long"),
    # the Nano falls silent in every state that relies on it: the range stays "fresh" longer than the link
    # (lidar_timeout_s), and no brake ends before the link is judged lost (brake_speed 0: brake_timeout_s)
    ("tick", S.HOLD_LINK, "nothing from the Nano for link_timeout_s"):
        ({"link_timeout_s": 0.3, "lidar_timeout_s": 1.0, "brake_speed": 0.0}, _stopped_link, "link to the Nano lost"),
    ("tick", S.LAND, "after failsafe_hover_s"): ({}, _until(S.LAND, 3), "link lost"),
    ("tick", S.LAND, "navdata lost (navdata_timeout_s), or the battery low"):
        ({"navdata_timeout_s": 0.2, "brake_speed": 0.0, "failsafe_hover_s": 3.0},
         lambda s: (setattr(s, "nav_up", False), s.run(0.3)), "navdata lost: the drone's state is unknown"),
    ("NavSample", S.EMERGENCY, "the drone reports an emergency (collision, motors cut)"):
        ({}, lambda s: (setattr(s, "emergency", True), s.step()), "the drone is in emergency"),
    ("Operator", S.HOVER, "hover"): ({}, lambda s: s.feed(Operator(s.t, "hover")), "operator: hover"),
    ("tick", S.LAND, "no further operator command for operator_hover_timeout_s"):
        ({"operator_hover_timeout_s": 1.0}, _until(S.LAND, 2), "no operator command for 1 s in HOVER"),
    ("Operator", S.LAND, "land (or Abort)"): ({}, lambda s: s.feed(Operator(s.t, "land")), "operator: land"),
    ("Operator", S.EMERGENCY, "emergency: the motors are cut"):
        ({}, lambda s: s.feed(Operator(s.t, "emergency")), "operator: emergency"),
    ("tick", S.DONE, "the drone reports LANDED, or land_timeout_s"): ({}, _until(S.DONE, 5), "landed"),
}

CASES = [pytest.param(t, source, id=f"{source.value}-{t.on}-{t.target.value}-{k}")
         for k, t in enumerate(TRANSITIONS) for source in t.sources]


def test_every_row_has_a_scenario_and_the_keys_are_unique():
    keys = [(t.on, t.target, t.when) for t in TRANSITIONS]
    assert len(set(keys)) == len(keys)
    assert set(keys) == set(SCENARIOS), set(keys) ^ set(SCENARIOS)


@pytest.mark.parametrize("row, source", CASES)
def test_each_transition_of_the_table(row, source):
    overrides, fire, why = SCENARIOS[(row.on, row.target, row.when)]
    s = Script(**overrides)
    REACH[source](s)
    assert s.m.state == source
    s.source = source
    n = len(s.actions)
    fire(s)
    changes = [a.data for a in s.actions[n:] if isinstance(a, LogEvent) and a.kind == "state"]
    assert changes, f"no state change from {source.value}"
    assert (changes[0]["from"], changes[0]["to"]) == (source.value, row.target.value), changes
    assert why in changes[0]["why"], changes[0]["why"]


def test_a_change_the_table_does_not_have_is_refused():
    m = Mission()
    m.t = 0.0
    with pytest.raises(TransitionError, match="PREFLIGHT -> SIDESTEP is not in the transition table"):
        m.go(S.SIDESTEP, "a bug", [])


def test_docs_flying_md_shows_the_table_the_code_renders():
    text = DOCS.read_text(encoding="utf-8")
    assert markdown() in text, "docs/flying.md is out of date: paste groundstation.mission.table.markdown() in it"

