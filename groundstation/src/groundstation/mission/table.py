"""The mission's states and every transition between them, as a table a reader can take in at a glance.

:class:`~groundstation.mission.machine.Mission` refuses a state change that is not a row here
(it would be a bug), so the table is the truth about the flight logic; :func:`markdown` prints it
into docs/flying.md (a test checks that the document is up to date).

``on`` says what the machine was handling when the transition happened: ``tick`` (the 25 Hz
control loop, where the failsafes are checked), a Nano message (TRIGGER, SAFETY, MODE, DISTANCE,
CONFIG), or another event (FrameResult, DecisionResult, CommandResult, NavSample, Operator).
"""

from __future__ import annotations

import dataclasses
import enum


class State(str, enum.Enum):
    """Every state of the flight: one value, no sub-state elsewhere."""

    PREFLIGHT = "PREFLIGHT"                     # on the ground: checks, the Nano's CONFIG
    TAKEOFF = "TAKEOFF"
    CRUISE = "CRUISE"                           # forward along the take-off heading, triggers armed
    BRAKE_FOR_DECISION = "BRAKE_FOR_DECISION"   # TRIGGER 3: stop, then decide
    BRAKE_FOR_RETRY = "BRAKE_FOR_RETRY"         # a broken approach: stop, then back off (retry or land)
    BRAKE_FOR_GOAL = "BRAKE_FOR_GOAL"           # the goal is reached: stop, then land
    BRAKE_TO_LAND = "BRAKE_TO_LAND"             # something near outside an approach: stop, then land
    BRAKE_FOR_SIGHTING = "BRAKE_FOR_SIGHTING"   # the camera sees something in the hull's way beside the beam
    DECIDE = "DECIDE"                           # hover until the vision's decision (or its timeout)
    SIDESTEP = "SIDESTEP"                       # sideways to the decided side until the lane is clear
    PASS = "PASS"                               # forward past the obstacle
    RETURN_TO_LINE = "RETURN_TO_LINE"           # sideways back to the take-off line, not forward, Nano PASSIVE
    BACK_TO_LANE = "BACK_TO_LANE"               # the next obstacle came into the beam: back to the lane flown
    SLIDE_CLEAR = "SLIDE_CLEAR"                 # sideways away from the camera's sighting, Nano still ACTIVE
    BACKOFF_SIDESTEP = "BACKOFF_SIDESTEP"       # SAFETY while avoiding: back off, then sidestep more
    BACKOFF_RETRY = "BACKOFF_RETRY"             # back off until the Nano can re-arm, approach again
    BACKOFF_TO_LAND = "BACKOFF_TO_LAND"         # no usable decision: back off, then land
    REARM = "REARM"                             # SET_MODE ACTIVE, acknowledged, before cruising on
    HOLD_LIDAR_CRUISE = "HOLD_LIDAR_CRUISE"     # the LIDAR is not valid: hover, resume CRUISE
    HOLD_LIDAR_SIDESTEP = "HOLD_LIDAR_SIDESTEP"  # ... resume SIDESTEP
    HOLD_LIDAR_PASS = "HOLD_LIDAR_PASS"         # ... resume PASS
    HOLD_LIDAR_RETURN = "HOLD_LIDAR_RETURN"     # ... resume RETURN_TO_LINE
    HOLD_VIDEO = "HOLD_VIDEO"                   # the video stalled in cruise: hover, resume CRUISE
    HOLD_LINK = "HOLD_LINK"                     # the Nano is silent: hover, then land
    HOVER = "HOVER"                             # the operator said hover: hold until told otherwise
    LAND = "LAND"
    DONE = "DONE"
    EMERGENCY = "EMERGENCY"

    @property
    def family(self) -> str:
        """The state's name before the sub-states became states (BRAKE, BACKOFF, HOLD), for old logs."""
        for prefix in ("BRAKE", "BACKOFF", "HOLD"):
            if self.value.startswith(prefix + "_"):
                return prefix
        return self.value


S = State
BRAKES = (S.BRAKE_FOR_DECISION, S.BRAKE_FOR_RETRY, S.BRAKE_FOR_GOAL, S.BRAKE_TO_LAND, S.BRAKE_FOR_SIGHTING)
BACKOFFS = (S.BACKOFF_SIDESTEP, S.BACKOFF_RETRY, S.BACKOFF_TO_LAND)
HOLD_LIDAR = {S.CRUISE: S.HOLD_LIDAR_CRUISE, S.SIDESTEP: S.HOLD_LIDAR_SIDESTEP, S.PASS: S.HOLD_LIDAR_PASS,
              S.RETURN_TO_LINE: S.HOLD_LIDAR_RETURN}
HOLDS = (*HOLD_LIDAR.values(), S.HOLD_VIDEO, S.HOLD_LINK)
# In the air (the motors run): the operator's commands and the drone's emergency apply.
RETURNS = (S.RETURN_TO_LINE, S.BACK_TO_LANE, S.SLIDE_CLEAR)
FLYING = (S.TAKEOFF, S.CRUISE, *BRAKES, S.DECIDE, S.SIDESTEP, S.PASS, *RETURNS, *BACKOFFS, S.REARM, *HOLDS,
          S.HOVER)
# Moving forward or sideways toward where the LIDAR looks: never without a valid range.
LIDAR_WATCHED = tuple(HOLD_LIDAR)
# The states that rely on the Nano (its triggers, SAFETY, DISTANCE): a silent link ends them.
LINK_WATCHED = (S.CRUISE, *BRAKES, S.DECIDE, S.SIDESTEP, S.PASS, *RETURNS, *BACKOFFS, S.REARM,
                *HOLD_LIDAR.values())
# Airborne after the take-off: navdata lost or a low battery lands.
NAVDATA_WATCHED = tuple(s for s in FLYING if s != S.TAKEOFF)

GROUPS = {FLYING: "every flying state", FLYING + (S.LAND,): "every flying state, LAND",
          tuple(s for s in FLYING if s != S.HOVER): "every flying state but HOVER",
          NAVDATA_WATCHED: "every flying state but TAKEOFF",
          LINK_WATCHED: "every state that relies on the Nano (CRUISE to REARM, HOLD_LIDAR_*)",
          tuple(HOLD_LIDAR.values()): "HOLD_LIDAR_*"}


@dataclasses.dataclass(frozen=True)
class Transition:
    """One row: in any of ``sources``, on ``on``, when ``when``: go to ``target``."""

    sources: tuple
    on: str
    target: State
    when: str

    @property
    def source_text(self) -> str:
        return GROUPS.get(self.sources) or ", ".join(s.value for s in self.sources)


def _t(sources, on, target, when) -> Transition:
    return Transition(sources if isinstance(sources, tuple) else (sources,), on, target, when)


TRANSITIONS = (
    # -- on the ground --------------------------------------------------------------------------------
    _t(S.PREFLIGHT, "tick", S.TAKEOFF, "every preflight check passes, the Nano's CONFIG included"),
    _t(S.PREFLIGHT, "CONFIG", S.DONE, "the Nano's configuration cannot work with the mission: refused (a T3 too "
       "near for braking at cruise_speed is first raised with SET_CONFIG, thresholds_follow_speed)"),
    _t(S.PREFLIGHT, "CommandResult", S.DONE, "the Nano refused the SET_CONFIG of the thresholds for cruise_speed"),
    _t(S.PREFLIGHT, "tick", S.DONE, "a check still fails after preflight_timeout_s"),
    _t(S.PREFLIGHT, "Operator", S.DONE, "any operator command (or Abort) before take-off"),
    _t(S.TAKEOFF, "tick", S.CRUISE, "airborne for settle_s"),
    _t(S.TAKEOFF, "tick", S.LAND, "not airborne after takeoff_timeout_s"),
    # -- the approach ---------------------------------------------------------------------------------
    _t(S.CRUISE, "tick", S.BRAKE_FOR_GOAL, "the goal line within the stopping distance"),
    _t(S.CRUISE, "TRIGGER", S.BRAKE_FOR_DECISION, "TRIGGER 3 of a clean approach (the Nano is PASSIVE)"),
    _t(S.CRUISE, "TRIGGER", S.BRAKE_FOR_RETRY,
       "a TRIGGER skipped, or two measured outside spacing_min_m..spacing_max_m"),
    _t(S.CRUISE, "FrameResult", S.BRAKE_FOR_RETRY, "no frame for a trigger"),
    _t(S.CRUISE, "SAFETY", S.BRAKE_FOR_RETRY,
       "SAFETY while cruising, unless from beyond the goal line with the hull's margin kept there"),
    _t(S.CRUISE, "MODE", S.BRAKE_FOR_RETRY, "PASSIVE after the third trigger, but TRIGGER 3 never came"),
    _t(S.CRUISE, "DISTANCE", S.BRAKE_FOR_RETRY,
       "under the Nano's T3 - missed_trigger_margin_cm with fewer than three TRIGGERs"),
    _t(S.CRUISE, "DISTANCE", S.BRAKE_TO_LAND,
       "under emergency_stop_m outside an approach (beyond the goal), unless the goal line comes first with "
       "the hull and its margin (but always under hull + margin)"),
    _t(S.CRUISE, "CameraSighting", S.BRAKE_FOR_SIGHTING,
       "watch_confirmations sightings in a row of points in the hull's way beside the beam (within "
       "hull_radius_m + watch_margin_m of it, nearer than T1 and than the LIDAR's reading / watch_lidar_factor, "
       "before the goal), all on one side of the beam"),
    _t(S.CRUISE, "CameraSighting", S.BRAKE_TO_LAND, "the same, on both sides of the beam (something across the "
       "way that the LIDAR does not see), or a slide that would end beyond max_sidestep_m from the take-off line"),
    _t(S.BRAKE_FOR_DECISION, "tick", S.DECIDE, "stopped (under brake_speed, or brake_timeout_s)"),
    _t(S.BRAKE_FOR_RETRY, "tick", S.BACKOFF_RETRY, "stopped; approach_retries left for this obstacle"),
    _t(S.BRAKE_FOR_RETRY, "tick", S.BACKOFF_TO_LAND, "stopped; no retry left"),
    _t(S.BRAKE_FOR_GOAL, "tick", S.LAND, "stopped: success"),
    _t(S.BRAKE_TO_LAND, "tick", S.LAND, "stopped"),
    _t(S.BRAKE_FOR_SIGHTING, "tick", S.SLIDE_CLEAR, "stopped"),
    _t(S.SLIDE_CLEAR, "tick", S.CRUISE, "slid away from the sighting until its inner edge is hull_radius_m + "
       "lateral_margin_m beside the beam (the Nano still ACTIVE: its triggers armed)"),
    _t(S.SLIDE_CLEAR, "tick", S.LAND, "not there after twice the slide's time at avoid_speed, and 2 s"),
    _t(S.SLIDE_CLEAR, "SAFETY", S.BACKOFF_TO_LAND, "SAFETY while sliding"),
    # -- the decision and the avoidance ---------------------------------------------------------------
    _t(S.DECIDE, "tick", S.SIDESTEP, "a side with confidence >= min_confidence"),
    _t(S.DECIDE, "tick", S.BACKOFF_RETRY, "the approach was broken (or no range at the stop, or a DISTANCE or "
       "SAFETY since TRIGGER 3 nearer than its obstacle by stop_range_tolerance_m); a retry left"),
    _t(S.DECIDE, "tick", S.BACKOFF_TO_LAND, "the approach was broken (the same); no retry left"),
    _t(S.DECIDE, "tick", S.SIDESTEP, "side none, or confidence under min_confidence; the vision names a probe "
       "side (one where it saw no side obstacle) and lidar_probe: the LIDAR probes it"),
    _t(S.DECIDE, "tick", S.BACKOFF_TO_LAND, "side none, or confidence under min_confidence; no probe side "
       "(or lidar_probe off)"),
    _t(S.DECIDE, "tick", S.BACKOFF_TO_LAND, "no decision within decide_timeout_s of TRIGGER 3"),
    _t(S.SIDESTEP, "tick", S.PASS, "the beam read the lane clear (nothing short of the pass's end) for hull_radius_m + "
       "lateral_margin_m, the decided bearing reached, then hull_radius_m + lane_sweep_margin_m beyond it"),
    _t(S.SIDESTEP, "tick", S.LAND, "farther than max_sidestep_m without a lane (its outer-half sweep may go beyond)"),
    _t((S.SIDESTEP, S.PASS), "SAFETY", S.BACKOFF_SIDESTEP, "at most safety_limit SAFETY episodes"),
    _t((S.SIDESTEP, S.PASS), "SAFETY", S.BACKOFF_TO_LAND, "more than safety_limit SAFETY episodes"),
    _t(S.PASS, "tick", S.BRAKE_FOR_GOAL, "the goal line within the stopping distance: the goal is reached wherever the drone is laterally"),
    _t(S.PASS, "tick", S.REARM, "past the obstacle's assumed depth, on the take-off line (or keep_offset)"),
    _t(S.PASS, "tick", S.RETURN_TO_LINE, "past the obstacle's assumed depth, off the take-off line"),
    _t(S.RETURN_TO_LINE, "tick", S.REARM,
       "on the take-off line, the LIDAR reading retry_clear_cm or more (or what lies beyond the goal)"),
    _t(S.RETURN_TO_LINE, "tick", S.BACK_TO_LANE,
       "the LIDAR reads under retry_clear_cm, before the goal: the next obstacle, too near for three triggers"),
    _t(S.RETURN_TO_LINE, "SAFETY", S.BACK_TO_LANE, "SAFETY while returning"),
    _t(S.BACK_TO_LANE, "tick", S.REARM, "back in the lane PASS flew (known free ahead): re-arm there"),
    _t(S.PASS, "DISTANCE", S.SIDESTEP, "something under pass_stop_m ahead, or short of the pass's end with the beam within the hull's width of the lane, before the goal line"),
    _t(S.BACKOFF_SIDESTEP, "tick", S.SIDESTEP, "backoff_m flown back, no SAFETY for safety_clear_s"),
    _t(S.BACKOFF_TO_LAND, "tick", S.LAND, "backoff_m flown back, no SAFETY for safety_clear_s"),
    _t((S.BACKOFF_SIDESTEP, S.BACKOFF_TO_LAND), "tick", S.LAND, "SAFETY still after backoff_limit_factor x backoff_m"),
    _t(S.BACKOFF_RETRY, "tick", S.REARM, "backoff_m flown back and the LIDAR reads T1 + hysteresis + retry_margin_cm"),
    _t(S.BACKOFF_RETRY, "tick", S.LAND, "retry_backoff_max_m flown back without that reading"),
    _t(S.REARM, "CommandResult", S.CRUISE, "SET_MODE ACTIVE acknowledged"),
    _t(S.REARM, "CommandResult", S.LAND, "SET_MODE ACTIVE failed rearm_attempts times"),
    _t(S.REARM, "tick", S.LAND, "no answer for rearm_timeout_s"),
    # -- failsafes --------------------------------------------------------------------------------------
    _t(S.CRUISE, "tick", S.HOLD_LIDAR_CRUISE, "LIDAR not valid (flags, or no valid DISTANCE for lidar_timeout_s)"),
    _t(S.SIDESTEP, "tick", S.HOLD_LIDAR_SIDESTEP, "LIDAR not valid"),
    _t(S.PASS, "tick", S.HOLD_LIDAR_PASS, "LIDAR not valid"),
    _t(S.HOLD_LIDAR_CRUISE, "tick", S.CRUISE, "LIDAR valid again"),
    _t(S.HOLD_LIDAR_SIDESTEP, "tick", S.SIDESTEP, "LIDAR valid again"),
    _t(S.HOLD_LIDAR_PASS, "tick", S.PASS, "LIDAR valid again"),
    _t(S.RETURN_TO_LINE, "tick", S.HOLD_LIDAR_RETURN, "LIDAR not valid"),
    _t(S.HOLD_LIDAR_RETURN, "tick", S.RETURN_TO_LINE, "LIDAR valid again"),
    _t(tuple(HOLD_LIDAR.values()), "tick", S.LAND, "LIDAR not valid for lidar_recover_s"),
    _t(S.CRUISE, "tick", S.HOLD_VIDEO, "no new video frame for video_stall_s"),
    _t(S.HOLD_VIDEO, "tick", S.CRUISE, "video back"),
    _t(S.HOLD_VIDEO, "tick", S.LAND, "stalled for video_recover_s"),
    _t(LINK_WATCHED, "tick", S.HOLD_LINK, "nothing from the Nano for link_timeout_s"),
    _t(S.HOLD_LINK, "tick", S.LAND, "after failsafe_hover_s"),
    _t(NAVDATA_WATCHED, "tick", S.LAND, "navdata lost (navdata_timeout_s), or the battery low"),
    _t(FLYING + (S.LAND,), "NavSample", S.EMERGENCY, "the drone reports an emergency (collision, motors cut)"),
    # -- the operator -----------------------------------------------------------------------------------
    _t(tuple(s for s in FLYING if s != S.HOVER), "Operator", S.HOVER, "hover"),
    _t(S.HOVER, "tick", S.LAND, "no further operator command for operator_hover_timeout_s"),
    _t(FLYING, "Operator", S.LAND, "land (or Abort)"),
    _t(FLYING + (S.LAND,), "Operator", S.EMERGENCY, "emergency: the motors are cut"),
    # -- the end ------------------------------------------------------------------------------------------
    _t(S.LAND, "tick", S.DONE, "the drone reports LANDED, or land_timeout_s"),
)

ALLOWED = frozenset((s, t.target) for t in TRANSITIONS for s in t.sources)


def allowed(source: State, target: State) -> bool:
    """Whether the table has a row from ``source`` to ``target``."""
    return (source, target) in ALLOWED


def markdown() -> str:
    """The transition table as a Markdown table (printed into docs/flying.md)."""
    lines = ["| from | on | when | to |", "|---|---|---|---|"]
    for t in TRANSITIONS:
        lines.append(f"| {t.source_text} | {t.on} | {t.when} | {t.target.value} |")
    return "\n".join(lines) + "\n"

