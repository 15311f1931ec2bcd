"""The mission state machine on scripted event sequences (no I/O, no threads, exact expectations)."""

from __future__ import annotations

import math

import pytest

from groundstation.mission import (Abort, CameraSighting, CommandResult, DecisionResult, DroneCommand, Finished, FrameResult,
                                   LogEvent, MissionConfig, Mission, NanoCommand, NanoMessage, NavSample,
                                   Operator, RequestFrame, State, Tick, max_cruise_speed)
from groundstation.commands.fly import _print_log
from groundstation.mission.config import FACTORY_NANO_CONFIG, NANO_FIELDS
from groundstation.protocol import Boot, Config, Distance, DistFlag, Health, LAYOUT_HASH, Mode, ModeReason, OpMode, \
    PROTOCOL_VERSION, Safety, Trigger

DT = 0.04
SPEED_PER_TILT = 1 / 0.48   # the fake drone settles at this speed (m/s) per unit of tilt command


class Script:
    """The mission with a fake world around it: a point drone whose velocity follows the commanded
    tilt (first order, 0.2 s), a Nano that sends HEALTH each second and DISTANCE at 10 Hz, video
    frames at 15 fps, and answers GET_CONFIG with ``nano_config`` (the factory configuration unless
    told otherwise). Everything the test does not script is quiet and healthy."""

    def __init__(self, config=None, nano_config=None, **overrides):
        self.m = Mission(config or MissionConfig(goal_m=6.0, **overrides))
        self.t = 0.0
        self.actions: list = []
        self.control = "LANDED"
        self.altitude = 0.0
        self.vx = self.vy = 0.0
        self.target = (0.0, 0.0)
        self.battery = 80.0
        self.emergency = False
        self.battery_low = False
        self.distance_cm = 500
        self.dist_flags = DistFlag.VALID
        self.distance_up = True
        self.link_up = True
        self.nav_up = True
        self.video_up = True
        self.stuck = False          # the drone does not move whatever it is told (held by a gust, a tether)
        self.last_frame_t = 0.0
        self.frames = 0
        self.nano_mode = OpMode.ACTIVE
        self.seq = 0
        self._next_health = 0.0
        self._next_distance = 0.0
        self.nano_config = dict(FACTORY_NANO_CONFIG, **(nano_config or {}))
        self.answer_get_config = True
        self.accept_set_config = True
        self.set_configs = []
        self._pending = []
        self._results = []

    # -- feeding ------------------------------------------------------------------------------
    def feed(self, event) -> list:
        out = self.m.step(event)
        self.actions.extend(out)
        for a in out:
            if isinstance(a, DroneCommand):
                self._command(a)
            elif isinstance(a, NanoCommand) and a.command == "GET_CONFIG" and self.answer_get_config:
                self._pending.append(self.config_message())
            elif isinstance(a, NanoCommand) and a.command == "SET_CONFIG":
                self.set_configs.append(a.config)
                if self.accept_set_config:
                    self.nano_config = dict(zip(NANO_FIELDS, a.config))
                self._results.append(CommandResult(self.t, "SET_CONFIG", self.accept_set_config,
                                                   "ack" if self.accept_set_config else "NACK BAD_VALUE"))
        return out

    def config_message(self):
        return Config(time_ms=int(self.t * 1000), **self.nano_config)

    def nano(self, message) -> list:
        return self.feed(NanoMessage(self.t, message))

    def _command(self, a: DroneCommand) -> None:
        if a.command == "takeoff":
            self.control = "TAKING_OFF"
            self._airborne_at = self.t + 1.0
        elif a.command == "land":
            self.control, self.target = "LANDING", (0.0, 0.0)   # the drone lands where it is
            self._landed_at = self.t + 1.0
        elif a.command == "hover":
            self.target = (0.0, 0.0)
        elif a.command == "move":
            self.target = (0.0, 0.0) if self.stuck else (-a.pitch * SPEED_PER_TILT, a.roll * SPEED_PER_TILT)

    def step(self) -> list:
        """One control period: the world moves, then navdata, Nano messages, a tick."""
        self.t = round(self.t + DT, 6)
        k = DT / 0.2
        self.vx += (self.target[0] - self.vx) * k
        self.vy += (self.target[1] - self.vy) * k
        if self.control == "TAKING_OFF" and self.t >= self._airborne_at:
            self.control, self.altitude = "HOVERING", 1.0
        if self.control == "LANDING" and self.t >= self._landed_at:
            self.control, self.altitude, self.vx, self.vy, self.target = "LANDED", 0.0, 0.0, 0.0, (0.0, 0.0)
        out = []
        while self._results and self.link_up:
            out += self.feed(self._results.pop(0))
        while self._pending and self.link_up:
            message = self._pending.pop(0)
            out += self.feed(CommandResult(self.t, "GET_CONFIG", True, "ack"))
            out += self.nano(message)
        if self.nav_up:
            out += self.feed(NavSample(self.t, self.seq, self.control, self.battery, self.altitude,
                                       self.vx, self.vy, 0.0, emergency=self.emergency,
                                       battery_low=self.battery_low))
            self.seq += 1
        if self.link_up:
            if self.t >= self._next_health:
                self._next_health = self.t + 1.0
                out += self.nano(Health(time_ms=int(self.t * 1000), i2c_errors=0, sensor_resets=0,
                                        invalid_readings=0, measure_rate_hz=100, tx_dropped=0, rx_rejected=0,
                                        mode=self.nano_mode, flags=DistFlag.VALID))
            if self.distance_up and self.t >= self._next_distance:
                self._next_distance = self.t + 0.1
                out += self.nano(self.distance(self.distance_cm))
        if self.video_up:
            self.frames += 1
            self.last_frame_t = self.t
        age = None if self.frames == 0 else self.t - self.last_frame_t
        out += self.feed(Tick(self.t, self.frames, age))
        return out

    def distance(self, cm):
        return Distance(time_ms=int(self.t * 1000), distance_cm=cm, raw_cm=cm, signal=100, flags=self.dist_flags)

    def run(self, seconds: float) -> list:
        out = []
        for _ in range(int(round(seconds / DT))):
            out += self.step()
        return out

    def run_until(self, predicate, limit: float = 60.0) -> list:
        out = []
        end = self.t + limit
        while not predicate():
            assert self.t < end, f"not reached in {limit} s; state {self.m.state}"
            out += self.step()
        return out

    def until_state(self, state, limit=60.0):
        return self.run_until(lambda: self.m.state == state, limit)

    # -- scripted parts ------------------------------------------------------------------------
    def boot_and_fly(self):
        self.nano(Boot(time_ms=0, fw_major=1, fw_minor=0, fw_patch=0, protocol_version=PROTOCOL_VERSION,
                       layout_hash=LAYOUT_HASH, reset_cause=1))
        self.until_state(State.CRUISE, 10)

    def trigger(self, index, cm=None):
        cm = cm if cm is not None else {1: 150, 2: 135, 3: 120}[index]
        self.distance_cm = cm
        return self.nano(Trigger(time_ms=int(self.t * 1000), index=index, threshold_cm=cm, measured_cm=cm))

    def approach(self, between=0.5):
        """Three clean TRIGGERs and their frames; the Nano goes PASSIVE, the drone stops at 110 cm."""
        for i in (1, 2, 3):
            self.trigger(i)
            self.feed(FrameResult(self.t, i, True, 10.0, 100 + i))
            if i < 3:
                self.run(between)
        self.nano(Mode(time_ms=int(self.t * 1000), mode=OpMode.PASSIVE, reason=ModeReason.THIRD_TRIGGER))
        self.nano_mode = OpMode.PASSIVE
        self.distance_cm = 110

    def approach_and_decide(self, side="right", confidence=0.9, bearing=-25.0):
        self.approach()
        self.feed(DecisionResult(self.t, side, bearing, confidence, "scripted"))

    def states(self):
        return [a.data["to"] for a in self.actions if isinstance(a, LogEvent) and a.kind == "state"]

    def states_why(self):
        return [a.data["why"] for a in self.actions if isinstance(a, LogEvent) and a.kind == "state"]

    def of(self, cls):
        return [a for a in self.actions if isinstance(a, cls)]


# --- the cruise speed -----------------------------------------------------------------------------
def test_max_cruise_speed_from_spacing_frame_period_and_timing():
    assert max_cruise_speed() == pytest.approx(0.0375 / (1 / 30 + 0.05))             # 0.45 m/s at 15 fps
    assert max_cruise_speed(frame_period_s=1 / 30) == pytest.approx(0.0375 / (1 / 60 + 0.05))   # 0.5625
    # the paper took the newest frame: its timing error was the whole 400 ms latency
    assert max_cruise_speed(frame_period_s=1 / 15, timing_uncertainty_s=0.4) == pytest.approx(0.0865, abs=1e-4)
    assert MissionConfig().cruise_speed < max_cruise_speed()
    with pytest.raises(ValueError, match="frame_period_s"):
        max_cruise_speed(frame_period_s=0)


def test_config_rejects_bad_values_by_name():
    with pytest.raises(ValueError, match="cruise_speed"):
        MissionConfig(cruise_speed=3.0).validate()
    with pytest.raises(ValueError, match="link_timeout_s"):
        MissionConfig(link_timeout_s=float("nan")).validate()


# --- preflight ------------------------------------------------------------------------------------
def test_preflight_passes_then_takes_off():
    s = Script()
    s.run(0.2)
    assert s.m.state == State.TAKEOFF
    assert s.of(DroneCommand)[0] == DroneCommand("takeoff")
    assert s.states() == ["TAKEOFF"]


def test_preflight_fails_with_every_reason_and_never_takes_off():
    s = Script()
    s.battery, s.video_up = 20.0, False
    s.run(11.0)
    assert s.m.state == State.DONE
    fin = s.of(Finished)
    assert len(fin) == 1 and fin[0].outcome == "preflight failed" and not fin[0].success
    assert "battery 20 % (need 30 %)" in fin[0].reason
    assert "no video frames arriving" in fin[0].reason
    assert not [a for a in s.of(DroneCommand) if a.command == "takeoff"]


def test_preflight_rejects_another_protocol_and_a_near_obstacle():
    s = Script()
    s.nano(Boot(time_ms=0, fw_major=1, fw_minor=0, fw_patch=0, protocol_version=PROTOCOL_VERSION + 1,
                layout_hash=LAYOUT_HASH, reset_cause=1))
    s.distance_cm = 140
    s.run(0.2)
    problems = s.m.preflight_problems()
    assert any("reflash" in p for p in problems)
    assert any("140 cm" in p for p in problems)
    assert s.m.state == State.PREFLIGHT


def test_preflight_rearms_a_passive_nano():
    s = Script()
    s.nano_mode = OpMode.PASSIVE
    s.run(0.2)
    assert [a for a in s.of(NanoCommand) if a.command == "SET_MODE"] == [NanoCommand("SET_MODE", "ACTIVE")]
    assert s.m.state == State.PREFLIGHT
    s.feed(CommandResult(s.t, "SET_MODE", True, "ack"))
    s.nano_mode = OpMode.ACTIVE
    s.run(0.1)
    assert s.m.state == State.TAKEOFF


# --- the nominal flight ---------------------------------------------------------------------------
def test_nominal_flight_state_sequence_and_commands():
    s = Script()
    s.boot_and_fly()
    s.run(2.0)
    moves = [a for a in s.of(DroneCommand) if a.command == "move"]
    assert moves and all(a.pitch < 0 for a in moves[-10:])            # forward
    assert s.m.odo.vx == pytest.approx(0.30, abs=0.02)                  # at the cruise speed
    s.approach_and_decide("right", 0.9, -25.0)
    frames = s.of(RequestFrame)
    assert [(f.index, f.measured_cm, f.cycle) for f in frames] == [(1, 150, 1), (2, 135, 1), (3, 120, 1)]
    assert s.m.state == State.BRAKE_FOR_DECISION
    s.until_state(State.SIDESTEP, 5)
    assert s.m.manoeuvre.obstacle_m == pytest.approx(1.10)
    s.run(0.5)
    rolls = [a.roll for a in s.of(DroneCommand)[-5:] if a.command == "move"]
    assert rolls and all(r > 0 for r in rolls)                            # to the right
    # the LIDAR leaves the obstacle: it must stay clear for the hull's half-width plus the margin
    s.distance_cm = 480
    y_clear_expected = s.m.odo.y
    s.until_state(State.PASS, 10)
    c = s.m.cfg
    assert y_clear_expected - s.m.odo.y >= c.hull_radius_m + c.lateral_margin_m - 0.05
    assert s.m.manoeuvre.side_y0 - s.m.odo.y >= 1.10 * math.tan(math.radians(25.0)) - 0.02
    s.until_state(State.RETURN_TO_LINE, 20)
    assert s.m.odo.x >= s.m.manoeuvre.pass_target_x
    s.until_state(State.REARM, 20)
    assert abs(s.m.odo.y) <= c.line_tolerance_m
    assert s.of(NanoCommand)[-1] == NanoCommand("SET_MODE", "ACTIVE")
    s.run(0.2)
    s.feed(CommandResult(s.t, "SET_MODE", True, "ack seq 1"))
    assert s.m.state == State.CRUISE
    s.until_state(State.DONE, 40)
    assert s.states() == ["TAKEOFF", "CRUISE", "BRAKE_FOR_DECISION", "DECIDE", "SIDESTEP", "PASS", "RETURN_TO_LINE",
                          "REARM", "CRUISE", "BRAKE_FOR_GOAL", "LAND", "DONE"]
    fin = s.of(Finished)
    assert fin == [Finished("goal reached", True, "goal reached")]
    assert s.m.odo.x >= 6.0


def test_left_decision_steps_left():
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("left", 0.8, 20.0)
    s.until_state(State.SIDESTEP, 5)
    s.run(0.6)
    assert s.m.odo.y > 0.05
    assert all(a.roll < 0 for a in s.of(DroneCommand)[-5:] if a.command == "move")


def test_trigger_beyond_the_goal_is_ignored_and_the_goal_is_reached():
    s = Script()
    s.boot_and_fly()
    s.run_until(lambda: s.m.odo.x > 5.0, 30)
    s.trigger(1, 150)    # 5 + 0.15 + 1.5 m: beyond the 6 m goal
    assert not s.of(RequestFrame)
    assert s.m.state == State.CRUISE
    s.until_state(State.DONE, 20)
    assert s.of(Finished)[0].success


def test_missed_triggers_brake_back_off_and_approach_again_then_land():
    # The LIDAR was blind at all three thresholds: under 120 - 10 cm with no TRIGGER, never fly on.
    s = Script()
    s.boot_and_fly()
    s.run(1.0)
    s.distance_cm = 109
    s.run(0.2)
    why = "the LIDAR reads 109 cm with no TRIGGER of the three: triggers missed"
    assert s.m.state == State.BRAKE_FOR_RETRY and s.m.approach.broken == why
    s.until_state(State.BACKOFF_RETRY, 5)
    assert not s.of(RequestFrame)
    s.run(0.6)
    assert all(a.pitch > 0 for a in s.of(DroneCommand)[-5:] if a.command == "move")      # backwards
    assert s.m.state == State.BACKOFF_RETRY             # the LIDAR still reads 109: no re-arm yet
    s.distance_cm = 170                                  # beyond threshold 1 + hysteresis: the Nano can re-arm
    s.until_state(State.REARM, 5)
    assert s.of(NanoCommand)[-1] == NanoCommand("SET_MODE", "ACTIVE")
    s.feed(CommandResult(s.t, "SET_MODE", True, "ack"))
    assert s.m.state == State.CRUISE
    s.run(0.5)
    # the second approach loses TRIGGER 2 and 3: no more retries, back off and land
    s.trigger(1)
    s.run(0.3)
    s.distance_cm = 105
    s.until_state(State.DONE, 20)
    assert s.states() == ["TAKEOFF", "CRUISE", "BRAKE_FOR_RETRY", "BACKOFF_RETRY", "REARM", "CRUISE", "BRAKE_FOR_RETRY",
                          "BACKOFF_TO_LAND", "LAND", "DONE"]
    assert s.of(Finished)[0] == Finished("landed", False, "no decision: the LIDAR reads 105 cm with only "
                                         "TRIGGER 1 of the three: triggers missed")


def test_safety_while_cruising_brakes():
    s = Script(approach_retries=0)
    s.boot_and_fly()
    s.run(1.0)
    s.nano(Safety(time_ms=int(s.t * 1000), distance_cm=55, safety_cm=60))
    assert s.m.state == State.BRAKE_FOR_RETRY
    s.until_state(State.DONE, 10)
    assert s.states()[-5:] == ["CRUISE", "BRAKE_FOR_RETRY", "BACKOFF_TO_LAND", "LAND", "DONE"]
    assert s.of(Finished)[0].reason == "no decision: SAFETY at 55 cm while cruising (the Nano is PASSIVE)"


def test_late_bunched_triggers_give_no_decision():
    # The LIDAR was blind while passing 150 and 135 cm: TRIGGER 1 and 2 come late, both at 124 cm.
    s = Script(approach_retries=0)
    s.boot_and_fly()
    s.run(1.0)
    s.distance_cm = 124
    s.nano(Trigger(time_ms=int(s.t * 1000), index=1, threshold_cm=150, measured_cm=124))
    s.nano(Trigger(time_ms=int(s.t * 1000) + 1, index=2, threshold_cm=135, measured_cm=124))
    assert [f.index for f in s.of(RequestFrame)] == [1]       # frame 2 would be 0 cm from frame 1
    assert s.m.state == State.BRAKE_FOR_RETRY
    s.nano(Trigger(time_ms=int(s.t * 1000) + 300, index=3, threshold_cm=120, measured_cm=119))
    assert [f.index for f in s.of(RequestFrame)] == [1]
    s.until_state(State.DONE, 10)
    assert s.of(Finished)[0].reason == ("no decision: TRIGGER 1 and 2 measured 124 and 124 cm: frames 0 cm apart, "
                                        "the vision needs 10 to 20 cm")


@pytest.mark.parametrize("measured, ok", [((150, 138, 128), True), ((150, 140, 120), True),
                                          ((150, 141, 128), False), ((150, 135, 112), False),
                                          ((148, 136, 124), True), ((150, 128, 118), False)])
def test_trigger_spacing_is_judged_on_the_measured_distances(measured, ok):
    s = Script(approach_retries=0)
    s.boot_and_fly()
    for i, (cm, threshold) in enumerate(zip(measured, (150, 135, 120)), 1):
        s.distance_cm = cm
        s.nano(Trigger(time_ms=int(s.t * 1000), index=i, threshold_cm=threshold, measured_cm=cm))
        s.run(0.3) if s.m.state == State.CRUISE else None
    requested = [(f.index, f.measured_cm) for f in s.of(RequestFrame)]
    if ok:
        assert requested == list(zip((1, 2, 3), measured)) and s.m.approach.broken == ""
    else:
        bad = 2 if not 10 <= measured[0] - measured[1] <= 20 else 3
        assert requested == list(zip(range(1, bad), measured))
        assert f"TRIGGER {bad - 1} and {bad} measured" in s.m.approach.broken


def test_broken_approach_retried_then_decided():
    s = Script()
    s.boot_and_fly()
    s.run(1.0)
    s.distance_cm = 124
    s.nano(Trigger(time_ms=int(s.t * 1000), index=1, threshold_cm=150, measured_cm=124))
    s.nano(Trigger(time_ms=int(s.t * 1000), index=2, threshold_cm=135, measured_cm=122))
    s.until_state(State.BACKOFF_RETRY, 5)
    s.run(0.5)
    s.distance_cm = 180
    s.until_state(State.REARM, 5)
    s.feed(CommandResult(s.t, "SET_MODE", True, "ack"))
    s.run(1.0)
    s.approach_and_decide("right", 0.9, -20.0)
    s.until_state(State.SIDESTEP, 5)
    assert s.states() == ["TAKEOFF", "CRUISE", "BRAKE_FOR_RETRY", "BACKOFF_RETRY", "REARM", "CRUISE",
                          "BRAKE_FOR_DECISION", "DECIDE", "SIDESTEP"]
    assert [(f.index, f.cycle) for f in s.of(RequestFrame)] == [(1, 1), (1, 2), (2, 2), (3, 2)]


def test_retry_back_off_is_bounded():
    s = Script()
    s.boot_and_fly()
    s.run(1.0)
    s.distance_cm = 100                       # and it stays there (something follows, or a wall)
    s.until_state(State.BACKOFF_RETRY, 5)
    x0 = s.m.odo.x
    s.until_state(State.DONE, 20)
    assert x0 - min(x for _, x, _, st in s.m.path if st == "BACKOFF_RETRY") <= s.m.cfg.retry_backoff_max_m + 0.05
    assert s.states()[-3:] == ["BACKOFF_RETRY", "LAND", "DONE"]
    assert "the LIDAR reads 100 cm" in s.of(Finished)[0].reason


def test_something_near_beyond_the_goal_still_stops_and_lands():
    s = Script()
    s.boot_and_fly()
    s.run_until(lambda: s.m.odo.x > 5.0, 30)
    s.trigger(1, 150)    # beyond the 6 m goal: ignored
    s.distance_cm = 70
    s.until_state(State.DONE, 10)
    assert s.states()[-4:] == ["CRUISE", "BRAKE_TO_LAND", "LAND", "DONE"]
    assert s.of(Finished)[0].reason == "70 cm from what lies beyond the goal"


# --- the LIDAR --------------------------------------------------------------------------------------
@pytest.mark.parametrize("flags", [DistFlag.VALID | DistFlag.STALE, DistFlag.SENSOR_FAULT, DistFlag(0)])
def test_invalid_lidar_while_cruising_hovers_then_resumes(flags):
    s = Script()
    s.boot_and_fly()
    s.run(1.0)
    s.dist_flags = flags
    s.run(0.15)
    assert s.m.state == State.HOLD_LIDAR_CRUISE
    s.run(0.5)
    assert s.of(DroneCommand)[-1].command == "hover"
    assert s.m.odo.speed < 0.1                          # no forward motion without a valid range
    s.dist_flags = DistFlag.VALID
    s.run(0.2)
    assert s.m.state == State.CRUISE
    assert s.states()[-3:] == ["CRUISE", "HOLD_LIDAR_CRUISE", "CRUISE"]


def test_lidar_fault_that_persists_lands():
    s = Script()
    s.boot_and_fly()
    s.run(1.0)
    s.dist_flags = DistFlag.SENSOR_FAULT
    s.until_state(State.DONE, 10)
    assert s.states()[-4:] == ["CRUISE", "HOLD_LIDAR_CRUISE", "LAND", "DONE"]
    hold = s.m.cfg.lidar_recover_s
    assert s.of(Finished)[0].reason.startswith("LIDAR not valid for ") and hold < 3.2


def test_distance_messages_stop_but_health_goes_on_holds():
    s = Script()
    s.boot_and_fly()
    s.run(1.0)
    s.distance_up = False
    s.run(0.7)
    assert s.m.state == State.HOLD_LIDAR_CRUISE


def test_health_reporting_a_stale_lidar_holds():
    s = Script()
    s.boot_and_fly()
    s.run(1.0)
    s.nano(Health(time_ms=int(s.t * 1000), i2c_errors=3, sensor_resets=1, invalid_readings=5, measure_rate_hz=0,
                  tx_dropped=0, rx_rejected=0, mode=OpMode.ACTIVE, flags=DistFlag.STALE))
    assert s.m.state == State.HOLD_LIDAR_CRUISE


def test_invalid_lidar_while_sidestepping_holds_and_resumes_the_same_side():
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -20.0)
    s.until_state(State.SIDESTEP, 5)
    s.run(0.5)
    s.dist_flags = DistFlag.VALID | DistFlag.STALE
    s.run(0.15)
    assert s.m.state == State.HOLD_LIDAR_SIDESTEP
    s.dist_flags = DistFlag.VALID
    s.run(0.2)
    assert s.m.state == State.SIDESTEP and s.m.manoeuvre.side == -1
    s.run(0.4)
    assert all(a.roll > 0 for a in s.of(DroneCommand)[-3:] if a.command == "move")


def test_preflight_needs_a_valid_range():
    s = Script()
    s.dist_flags = DistFlag.SENSOR_FAULT
    s.nano(Boot(time_ms=0, fw_major=1, fw_minor=0, fw_patch=0, protocol_version=PROTOCOL_VERSION,
                layout_hash=LAYOUT_HASH, reset_cause=1))
    s.run(11.0)
    assert s.m.state == State.DONE and not [a for a in s.of(DroneCommand) if a.command == "takeoff"]
    assert "no valid LIDAR distance (DISTANCE not VALID SENSOR FAULT)" in s.of(Finished)[0].reason


def _passed(s, distance_cm=480):
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -25.0)
    s.until_state(State.SIDESTEP, 5)
    s.run(0.5)
    s.distance_cm = distance_cm
    s.until_state(State.RETURN_TO_LINE, 30)


def test_after_the_avoidance_the_drone_returns_to_the_line_sideways_before_re_arming():
    s = Script(MissionConfig(goal_m=9.0))
    _passed(s)
    x_back = s.m.odo.x
    assert s.m.odo.y < -0.6
    s.run(0.5)
    assert all(a.roll < 0 and a.pitch > -0.02 for a in s.of(DroneCommand)[-3:])  # back to the left, not forward
    s.until_state(State.REARM, 20)
    assert abs(s.m.odo.y) <= s.m.cfg.line_tolerance_m
    assert s.m.odo.x - x_back < 0.1             # the return flew no nearer to what lies ahead
    s.feed(CommandResult(s.t, "SET_MODE", True, "ack"))
    s.run(0.5)
    assert all(a.roll == pytest.approx(0.0, abs=0.02) and a.pitch < 0 for a in s.of(DroneCommand)[-3:])
    s.until_state(State.DONE, 40)
    assert abs(s.m.odo.y) < 0.1 and s.of(Finished)[0].success


def test_the_next_obstacle_entering_the_beam_while_returning_keeps_the_lane():
    s = Script(MissionConfig(goal_m=9.0))
    _passed(s)
    lane = s.m.odo.y
    s.run(1.0)
    s.distance_cm = 120                          # the second obstacle of two in line enters the beam
    s.until_state(State.BACK_TO_LANE, 1)
    s.until_state(State.REARM, 10)
    assert s.m.odo.y == pytest.approx(lane, abs=s.m.cfg.line_tolerance_m)
    assert [e for e in s.of(LogEvent) if e.kind == "blocked" and "while returning" in e.text]
    s.feed(CommandResult(s.t, "SET_MODE", True, "ack"))
    s.distance_cm = 480                          # free ahead in the lane
    s.until_state(State.DONE, 40)
    assert s.of(Finished)[0].success and s.m.odo.y == pytest.approx(lane, abs=0.1)   # the goal, off the line


def test_what_lies_beyond_the_goal_is_not_an_obstacle_to_sidestep():
    # the second avoidance ends near the goal: the front wall ahead is not sidestepped, the goal is reached
    s = Script(MissionConfig(goal_m=2.3))
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -25.0)
    s.until_state(State.SIDESTEP, 5)
    s.run(0.5)
    s.distance_cm = 480
    s.until_state(State.PASS, 20)
    assert s.m.manoeuvre.pass_target_x > s.m.cfg.goal_m    # the goal comes before the pass's end
    s.run_until(lambda: s.m.odo.x > 1.9, 20)
    s.distance_cm = 80                           # the wall: x + 0.15 + 0.8 m is beyond the goal line
    s.run(0.3)
    assert s.m.state == State.PASS
    s.until_state(State.DONE, 30)
    assert "goal reached while passing" in " ".join(e.text for e in s.of(LogEvent) if e.kind == "state")
    assert s.of(Finished)[0].success and s.m.odo.y < -0.5   # wherever the drone is laterally


def test_a_wall_just_past_the_goal_line_does_not_stop_the_flight_short():
    # issue 15: the front wall 0.7 m past the goal line read 72 cm (under emergency_stop_m) 0.17 m short of it
    s = Script(MissionConfig(goal_m=6.0))
    s.boot_and_fly()
    s.m.odo.x = 5.0
    s.trigger(1, 150)                         # the wall: beyond the goal, ignored
    s.m.odo.x = 5.83
    s.distance_cm = 72                        # 5.83 + 0.15 + 0.72 = 6.70 m: the hull keeps 0.44 m at the goal
    s.run(0.2)
    assert s.m.state == State.CRUISE
    s.nano(Safety(time_ms=int(s.t * 1000), distance_cm=59, safety_cm=60))   # the Nano's SAFETY, same wall
    s.run(0.1)
    assert s.m.state == State.CRUISE
    s.until_state(State.DONE, 10)
    assert s.of(Finished)[0].success


def test_cruise_flies_straight_even_off_the_line():
    s = Script(MissionConfig(goal_m=9.0))
    s.boot_and_fly()
    s.m.odo.y = -0.5                          # off the line (a lane kept, say)
    s.run(0.3)
    assert s.of(DroneCommand)[-1].roll == pytest.approx(0.0, abs=0.02)
    s.trigger(1)
    s.run(0.3)
    assert s.of(DroneCommand)[-1].roll == pytest.approx(0.0, abs=0.02)   # straight while the frames are taken


# --- decisions that are not trusted ---------------------------------------------------------------
@pytest.mark.parametrize("side, confidence", [("none", 0.0), ("right", 0.2)])
def test_no_or_weak_decision_backs_off_then_lands(side, confidence):
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide(side, confidence, None if side == "none" else -20.0)
    s.until_state(State.BACKOFF_TO_LAND, 5)
    x0 = s.m.odo.x
    s.until_state(State.DONE, 20)
    assert s.states()[-4:] == ["DECIDE", "BACKOFF_TO_LAND", "LAND", "DONE"]
    assert x0 - min(x for _, x, _, st in s.m.path if st == "BACKOFF_TO_LAND") >= s.m.cfg.backoff_m - 0.05
    assert not [a for a in s.of(DroneCommand) if a.command == "move" and a.roll != 0 and abs(a.roll) > 0.05]
    assert "not guessing into an obstacle" in s.of(Finished)[0].reason


@pytest.mark.parametrize("side, confidence, probe", [("none", 0.0, "left"), ("right", 0.2, "right")])
def test_no_or_weak_decision_probes_the_side_with_the_lidar_and_passes_where_it_reads_clear(side, confidence, probe):
    # side-3-right-d0 in the campaign: at the stop the frame shows 0.3 m beside the box, less than the hull:
    # the camera gives no side; the LIDAR's beam, slid along the box's face, finds the lane.
    s = Script()
    s.boot_and_fly()
    s.approach()
    s.feed(DecisionResult(s.t, side, None if side == "none" else -20.0, confidence, "scripted", None, probe))
    s.until_state(State.SIDESTEP, 5)
    sign = 1 if probe == "left" else -1
    assert s.m.manoeuvre.probe and s.m.manoeuvre.side == sign
    assert any(a.kind == "probe" for a in s.actions if isinstance(a, LogEvent))
    c = s.m.cfg
    s.run(1.0)
    s.distance_cm = 170   # a side obstacle behind the frontal one: clear for a sidestep, not for the probe
    s.run(1.5)
    assert s.m.state == State.SIDESTEP and s.m.manoeuvre.clear_from_y is None
    s.distance_cm = 480
    y_clear = s.m.odo.y
    s.until_state(State.PASS, 10)
    assert sign * (s.m.odo.y - y_clear) >= c.hull_radius_m + c.lateral_margin_m - 0.03
    s.until_state(State.REARM, 30)
    s.feed(CommandResult(s.t, "SET_MODE", True, "ack"))
    s.until_state(State.DONE, 90)
    assert s.of(Finished)[0].reason == "goal reached"


def test_what_the_beam_reads_behind_the_obstacle_while_sliding_is_passed_too():
    # campaign flight side-4-left-d120 t01 (session 8): the probe slid past a side box 1.2 m behind the
    # frontal one (read at 227 cm), passed only the frontal box, and the return to the line swept the hull
    # into the side box's flank. PASS must end past what the beam read behind the obstacle.
    s = Script()
    s.boot_and_fly()
    s.approach()
    s.feed(DecisionResult(s.t, "none", None, 0.0, "scripted", None, "left"))
    s.until_state(State.SIDESTEP, 5)
    s.run(1.0)
    s.distance_cm = 227
    x_seen = s.m.odo.x
    s.run(1.5)
    assert any(a.kind == "behind" for a in s.actions if isinstance(a, LogEvent))
    s.distance_cm = 614
    s.until_state(State.PASS, 10)
    c = s.m.cfg
    behind_front = x_seen + c.lidar_offset_m + 2.27
    assert s.m.manoeuvre.pass_target_x >= behind_front + c.obstacle_depth_m + c.hull_radius_m - 0.05
    s.until_state(State.RETURN_TO_LINE, 40)
    assert s.m.odo.x >= behind_front + c.obstacle_depth_m + c.hull_radius_m - 0.05   # past it before turning


def test_no_decision_and_no_probe_side_or_probe_off_lands():
    for kwargs, probe in (({}, "none"), ({"lidar_probe": False}, "left")):
        s = Script(**kwargs)
        s.boot_and_fly()
        s.approach()
        s.feed(DecisionResult(s.t, "none", None, 0.0, "scripted", None, probe))
        s.until_state(State.DONE, 30)
        assert "SIDESTEP" not in s.states()
        assert "not guessing into an obstacle" in s.of(Finished)[0].reason


def test_a_probe_that_finds_no_lane_lands():
    s = Script()
    s.boot_and_fly()
    s.approach()
    s.feed(DecisionResult(s.t, "none", None, 0.0, "scripted", None, "right"))
    s.until_state(State.DONE, 60)       # the LIDAR reads the barrier all the way
    assert s.of(Finished)[0].reason == "no clear lane within 2.5 m to the side"
    assert s.m.manoeuvre.side_y0 - min(y for _, _, y, _ in s.m.path) == pytest.approx(2.5, abs=0.1)


def test_missing_frame_means_no_decision():
    s = Script(approach_retries=0)
    s.boot_and_fly()
    s.trigger(1)
    s.feed(FrameResult(s.t, 1, False, reason="video stalled"))
    s.run(0.5)
    s.trigger(2)
    s.run(0.5)
    s.trigger(3)
    assert [f.index for f in s.of(RequestFrame)] == [1]     # no frames wasted after a broken approach
    s.until_state(State.DONE, 20)
    assert "no decision: no frame for trigger 1: video stalled" == s.of(Finished)[0].reason


def test_missing_third_trigger_when_the_nano_goes_passive():
    s = Script(approach_retries=0)
    s.boot_and_fly()
    s.trigger(1)
    s.run(0.5)
    s.trigger(2)
    s.run(0.5)
    s.nano(Mode(time_ms=int(s.t * 1000), mode=OpMode.PASSIVE, reason=ModeReason.THIRD_TRIGGER))
    assert s.m.state == State.BRAKE_FOR_RETRY
    s.until_state(State.DONE, 20)
    assert s.of(Finished)[0].reason == "no decision: the Nano went PASSIVE but TRIGGER 3 never arrived"


# --- the manoeuvre ---------------------------------------------------------------------------------
def test_safety_during_sidestep_stops_and_backs_off_then_sidesteps_more():
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -10.0)
    s.until_state(State.SIDESTEP, 5)
    s.run(0.4)
    s.nano(Safety(time_ms=int(s.t * 1000), distance_cm=55, safety_cm=60))
    assert s.m.state == State.BACKOFF_SIDESTEP
    assert s.actions[-1] == DroneCommand("hover")                       # forward motion stopped at once
    x0 = s.m.odo.x
    s.run(0.5)
    assert all(a.pitch > 0 for a in s.of(DroneCommand)[-5:] if a.command == "move")   # backwards
    s.until_state(State.SIDESTEP, 10)
    assert x0 - s.m.odo.x >= s.m.cfg.backoff_m
    assert s.states()[-3:] == ["SIDESTEP", "BACKOFF_SIDESTEP", "SIDESTEP"]
    assert s.m.manoeuvre.side == -1                                                   # still to the right


def test_blocked_lane_while_passing_sidesteps_more():
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -10.0)
    s.until_state(State.SIDESTEP, 5)
    s.distance_cm = 480
    s.until_state(State.PASS, 10)
    y_pass = s.m.odo.y
    s.run(0.3)
    s.distance_cm = 80
    s.run(0.2)
    assert s.m.state == State.SIDESTEP
    s.distance_cm = 480
    s.until_state(State.PASS, 10)
    assert s.m.odo.y < y_pass - (s.m.cfg.hull_radius_m + s.m.cfg.lateral_margin_m) + 0.05


def test_the_beam_sweeps_the_hulls_outer_half_beyond_the_lane_before_passing():
    # example-cluttered: the lane found 0.98 m to the left, a plain pole stood 0.1 m beyond it (out of the
    # camera's view at the stop), the beam never on it: PASS flew the hull into it. The sidestep must slide
    # on over the hull's outer half, read the pole there, and find the lane beyond it.
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("left", 0.9, 10.0)
    s.until_state(State.SIDESTEP, 5)
    c = s.m.cfg
    s.distance_cm = 605
    s.run_until(lambda: s.m.manoeuvre.pass_y is not None, 10)
    first_lane = s.m.manoeuvre.pass_y
    assert s.m.state == State.SIDESTEP                   # the lane is found, but not yet passed
    s.run_until(lambda: s.m.odo.y > first_lane + 0.12, 5)
    s.distance_cm = 96                                   # the pole, beyond the lane found
    pole_y = s.m.odo.y
    s.run(0.3)
    assert s.m.state == State.SIDESTEP and s.m.manoeuvre.pass_y is None
    assert any(a.kind == "blocked" and "beyond the lane found" in a.text for a in s.actions if isinstance(a, LogEvent))
    s.run_until(lambda: s.m.odo.y > pole_y + 0.12, 5)
    s.distance_cm = 605                                  # past the pole
    clear_y = s.m.odo.y
    s.until_state(State.PASS, 20)
    lane = s.m.manoeuvre.pass_y
    assert lane >= clear_y + c.hull_radius_m + c.lateral_margin_m - 0.03
    assert s.m.odo.y >= lane + c.hull_radius_m + c.lane_sweep_margin_m - 0.03   # its outer half swept too
    s.until_state(State.RETURN_TO_LINE, 40)
    # PASS flew back inside what the beam swept: the hull's outer edge + lane_sweep_margin_m within it,
    # never nearer the obstacle than the lane found
    swept = s.m.manoeuvre.swept_y
    assert s.m.odo.y >= lane - 0.03
    assert s.m.odo.y + c.hull_radius_m + c.lane_sweep_margin_m <= swept + 0.05
    assert s.m.odo.y - c.hull_radius_m > pole_y + 0.1


def test_a_lane_found_within_max_sidestep_is_swept_beyond_it_and_passed():
    s = Script(MissionConfig(max_sidestep_m=1.0))
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -10.0)
    s.until_state(State.SIDESTEP, 5)
    y0 = s.m.manoeuvre.side_y0
    s.run_until(lambda: y0 - s.m.odo.y > 0.4, 10)
    s.distance_cm = 480                                  # clear from 0.4 m: the lane at 0.91 m, the sweep to 1.27 m
    s.until_state(State.PASS, 10)
    assert y0 - s.m.odo.y > 1.0 and "LAND" not in s.states()


def test_what_the_beam_reads_short_of_the_pass_end_while_passing_sidesteps_more():
    # in example-cluttered the pole read 96 cm ahead while passing, over pass_stop_m (0.9 m): PASS flew on.
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -10.0)
    s.until_state(State.SIDESTEP, 5)
    s.distance_cm = 480
    s.until_state(State.PASS, 10)
    s.run(0.3)
    s.distance_cm = 150                                  # short of the pass's end, over pass_stop_m
    s.run(0.2)
    assert s.m.state == State.SIDESTEP
    s.distance_cm = 480
    s.until_state(State.PASS, 10)
    s.run_until(lambda: s.m.odo.x > s.m.manoeuvre.pass_target_x - 0.5, 20)
    s.distance_cm = 200                                  # the next obstacle, well past the pass's end + the hull
    s.run(0.3)
    assert s.m.state == State.PASS


def test_an_obstacle_that_blocks_the_lane_while_passing_is_passed_too():
    # side-1-left-d120 in the campaign: round the frontal box, the side box 1.2 m behind it blocks the
    # lane; after the second sidestep, PASS must go past that box, not end where the first one ended
    # (the return to the line then clipped the side box's back corner).
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("left", 0.9, 10.0)
    s.until_state(State.SIDESTEP, 5)
    s.distance_cm = 480
    s.until_state(State.PASS, 10)
    first_target = s.m.manoeuvre.pass_target_x
    first_front = first_target - (s.m.cfg.obstacle_depth_m + s.m.cfg.hull_radius_m + s.m.cfg.lateral_margin_m)
    while s.m.odo.x < first_front and s.m.state == State.PASS:   # beside the first box
        s.run(0.1)
    x_seen, cm = s.m.odo.x, 80
    s.distance_cm = cm
    s.run(0.2)
    assert s.m.state == State.SIDESTEP
    s.distance_cm = 480
    s.until_state(State.PASS, 10)
    c = s.m.cfg
    second_front = x_seen + c.lidar_offset_m + cm / 100.0
    assert s.m.manoeuvre.pass_target_x >= second_front + c.obstacle_depth_m + c.hull_radius_m - 0.05
    assert s.m.manoeuvre.pass_target_x > first_target
    s.until_state(State.RETURN_TO_LINE, 30)
    assert s.m.odo.x >= second_front + c.obstacle_depth_m + c.hull_radius_m - 0.05   # past it before turning


@pytest.mark.parametrize("speed", [0.3, 2.0])
def test_the_goal_brake_starts_so_that_the_drone_stops_on_the_goal_line(speed):
    # at 2.0 m/s braking only once on the line slid 0.75 m past it into the room's front wall
    from groundstation.mission.config import stopping_distance_m
    s = Script(cruise_speed=speed, max_tilt=1.0, cruise_limit_from_video=False)
    s.boot_and_fly()
    s.until_state(State.BRAKE_FOR_GOAL, 60)
    c = s.m.cfg
    braked_at, v = s.m.odo.x, s.m.odo.vx
    early = max(0.0, stopping_distance_m(c, v) - c.goal_overrun_m)
    assert braked_at == pytest.approx(c.goal_m - early, abs=0.05 * max(v, 1.0))   # one tick's flight
    s.until_state(State.DONE, 30)
    assert s.of(Finished)[0].reason == "goal reached"
    if early == 0.0:   # the paper's speed: the brake on the line, as before (the script's drone stops fast)
        assert c.goal_m <= s.m.odo.x <= c.goal_m + c.goal_overrun_m


def test_no_clear_lane_within_the_limit_lands():
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -10.0)
    s.until_state(State.DONE, 60)      # the LIDAR never reads clear
    assert s.of(Finished)[0].reason == "no clear lane within 2.5 m to the side"
    assert s.m.manoeuvre.side_y0 - min(y for _, _, y, _ in s.m.path) == pytest.approx(2.5, abs=0.1)


def test_rearm_failure_lands():
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -10.0)
    s.until_state(State.SIDESTEP, 5)
    s.distance_cm = 480
    s.until_state(State.REARM, 30)
    for _ in range(3):
        s.feed(CommandResult(s.t, "SET_MODE", False, "no ACK"))
    # the first and one more attempt (rearm_attempts=2)
    assert len([a for a in s.of(NanoCommand) if a.command == "SET_MODE"]) == 2
    assert s.m.state == State.LAND
    assert s.m.land_reason == "the Nano could not be re-armed: flying on would be blind"


# --- failsafes ------------------------------------------------------------------------------------
def test_link_lost_hovers_then_lands():
    s = Script()
    s.boot_and_fly()
    s.run(1.0)
    s.link_up = False
    lost_at = s.m.link_t
    s.until_state(State.HOLD_LIDAR_CRUISE, 5)
    # no DISTANCE either: the LIDAR is blind first (0.5 s), then the link is lost (1.5 s)
    assert s.t - lost_at == pytest.approx(0.5, abs=DT + 0.001)
    assert s.actions[-1] == DroneCommand("hover")
    s.until_state(State.HOLD_LINK, 5)
    assert s.t - lost_at == pytest.approx(1.5, abs=DT + 0.001)
    assert s.actions[-1] == DroneCommand("hover")
    s.until_state(State.LAND, 5)
    assert s.t - lost_at == pytest.approx(2.5, abs=2 * DT + 0.001)
    s.until_state(State.DONE, 5)
    assert s.of(Finished)[0] == Finished("landed", False, "link lost")


def test_video_stall_hovers_and_resumes():
    s = Script()
    s.boot_and_fly()
    s.run(1.0)
    s.video_up = False
    s.until_state(State.HOLD_VIDEO, 3)
    s.run(1.0)
    assert all(a == DroneCommand("hover") for a in s.of(DroneCommand)[-20:])
    s.video_up = True
    s.until_state(State.CRUISE, 1)
    assert s.states()[-2:] == ["HOLD_VIDEO", "CRUISE"]


def test_video_stall_too_long_lands():
    s = Script()
    s.boot_and_fly()
    s.video_up = False
    s.until_state(State.DONE, 20)
    assert s.of(Finished)[0].reason == "video stalled for too long"


def test_navdata_lost_lands_and_battery_low_lands():
    s = Script()
    s.boot_and_fly()
    s.nav_up = False
    s.run(1.2)
    assert s.m.state == State.LAND and s.m.land_reason == "navdata lost: the drone's state is unknown"
    s2 = Script()
    s2.boot_and_fly()
    s2.battery = 10.0
    s2.run(0.1)
    assert s2.m.state == State.LAND and s2.m.land_reason == "battery low (10 %)"


def test_operator_abort_lands_and_abort_before_takeoff_finishes():
    s = Script()
    s.boot_and_fly()
    s.feed(Abort(s.t))
    assert s.m.state == State.LAND and s.actions[-1] == DroneCommand("land")
    s2 = Script()
    s2.feed(Abort(0.0, "operator abort"))
    assert s2.of(Finished) == [Finished("aborted", False, "operator abort before take-off")]


def _answers(out):
    """The operator records (and aborts) among ``out``: (outcome, why, state the command came in)."""
    return [(a.data["outcome"], a.data["why"], a.data["state"]) for a in out
            if isinstance(a, LogEvent) and a.kind in ("operator", "abort")]


def test_an_obeyed_operator_command_is_answered_accepted_ahead_of_what_it_causes():
    s = Script()
    s.boot_and_fly()
    out = s.feed(Operator(s.t, "hover"))
    assert _answers(out) == [("accepted", "", "CRUISE")] and s.m.state == State.HOVER
    assert out[0].kind == "operator" and out[0].text == "operator: hover: accepted" and out[1].kind == "state"
    assert _answers(s.feed(Operator(s.t, "hover"))) == [("accepted", "", "HOVER")]   # the hover's clock restarts


@pytest.mark.parametrize("command, why", [
    ("hover", "landing: HOVER is not obeyed once the drone lands"),
    ("land", "landing: the drone is landing already, the landing goes on")])
def test_a_command_not_obeyed_while_landing_is_answered_refused_and_changes_nothing(command, why, capsys):
    s = Script()
    s.boot_and_fly()
    s.feed(Abort(s.t, "operator abort"))
    assert s.m.state == State.LAND
    since, reason = s.m.since, s.m.land_reason
    out = s.feed(Operator(s.t + 0.01, command))
    assert _answers(out) == [("refused", why, "LAND")] and len(out) == 1
    assert out[0].text == f"operator: {command}: refused: {why}"
    _print_log(s.t, out[0])     # the console's line (groundstation fly, the rig's sim)
    assert capsys.readouterr().out.endswith(f"operator: {command}: refused: {why}\n")
    assert (s.m.state, s.m.since, s.m.land_reason) == (State.LAND, since, reason)
    s.until_state(State.DONE, 5)
    assert s.of(Finished) == [Finished("landed", False, "operator abort")]


@pytest.mark.parametrize("end", ["DONE", "EMERGENCY"])
def test_every_command_after_the_flight_ended_is_answered_refused(end):
    s = Script()
    s.boot_and_fly()
    s.feed(Operator(s.t, "land" if end == "DONE" else "emergency"))
    s.until_state(State[end], 5)
    why = {"DONE": "done: the flight is over, the mission commands the drone no more",
           "EMERGENCY": "emergency: the motors are cut, the flight is over"}[end]
    for event in (Operator(s.t, "hover"), Operator(s.t, "land"), Operator(s.t, "emergency"), Abort(s.t)):
        out = s.feed(event)
        assert _answers(out) == [("refused", why, end)] and len(out) == 1, event
    assert s.m.state == State[end] and len(s.of(Finished)) == 1


def test_emergency_stops_everything():
    s = Script()
    s.boot_and_fly()
    s.emergency = True
    s.step()
    assert s.m.state == State.EMERGENCY
    assert s.of(Finished) == [Finished("emergency", False, "the drone reported an emergency (collision or motors cut)")]
    n = len(s.actions)
    s.run(0.5)
    assert len(s.actions) == n          # nothing more is commanded


def test_events_round_trip_through_json():
    from groundstation.mission.events import event_from_dict, event_to_dict

    events = [Tick(1.0, 3, 0.05), NanoMessage(1.1, Trigger(time_ms=5, index=2, threshold_cm=135, measured_cm=134)),
              NavSample(1.2, 7, "FLYING", 80.0, 1.0, 0.3, 0.0, 0.0), FrameResult(1.3, 1, True, 12.0, 99),
              DecisionResult(1.4, "left", 12.5, 0.8, "r"), CommandResult(1.5, "SET_MODE", True), Abort(1.6),
              CameraSighting(1.7, 1.0, True, 9, 1.2, -0.15, -0.35, 240, 1.5, 77),
              CameraSighting(1.8, 1.0, False, 0)]
    for e in events:
        assert event_from_dict(event_to_dict(e)) == e
    with pytest.raises(ValueError, match="event"):
        event_from_dict({"event": "Nope"})


def test_a_frame_failure_while_braking_for_the_goal_still_lands_at_the_goal():
    s = Script()
    s.boot_and_fly()
    s.run_until(lambda: s.m.odo.x > 4.8, 30)
    s.trigger(1, 150)           # an obstacle 4.8 + 0.15 + 1.5 m ahead: not beyond the goal (6 + 0.51 m)
    assert [f.index for f in s.of(RequestFrame)] == [1]
    s.run_until(lambda: s.m.state == State.BRAKE_FOR_GOAL, 10)
    s.feed(FrameResult(s.t, 1, False, reason="video stalled"))
    s.until_state(State.DONE, 10)
    assert s.of(Finished)[0] == Finished("goal reached", True, "goal reached")


def test_the_drones_low_battery_bit_lands():
    s = Script()
    s.boot_and_fly()
    s.battery_low = True                   # 40 % shown, but the drone says low (a cold or worn pack)
    s.battery = 40.0
    s.run(0.1)
    assert s.m.state == State.LAND and s.m.land_reason == "battery low (40 %)"


def test_no_decision_in_time_backs_off_and_lands():
    s = Script()
    s.boot_and_fly()
    for i in (1, 2, 3):
        s.trigger(i)
        s.feed(FrameResult(s.t, i, True, 10.0, 100 + i))
        if i < 3:
            s.run(0.5)
    third = s.t
    s.distance_cm = 110
    s.until_state(State.BACKOFF_TO_LAND, 15)        # the vision never answers
    assert s.t - third == pytest.approx(s.m.cfg.decide_timeout_s, abs=2 * DT)
    s.until_state(State.DONE, 20)
    assert s.of(Finished)[0].reason == "no decision in time"
    assert not [a for a in s.of(DroneCommand) if a.command == "move" and abs(a.roll) > 0.05]   # never sideways


def test_too_many_safety_episodes_land():
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -10.0)
    s.until_state(State.SIDESTEP, 5)
    for episode in range(s.m.cfg.safety_limit + 1):
        s.run(0.3)
        s.nano(Safety(time_ms=int(s.t * 1000), distance_cm=50, safety_cm=60))
        assert s.m.state == (State.BACKOFF_SIDESTEP if episode < s.m.cfg.safety_limit else State.BACKOFF_TO_LAND)
        if episode < s.m.cfg.safety_limit:
            s.until_state(State.SIDESTEP, 10)
    s.until_state(State.DONE, 20)
    assert s.states().count("BACKOFF_SIDESTEP") == s.m.cfg.safety_limit
    assert s.states()[-3:] == ["BACKOFF_TO_LAND", "LAND", "DONE"]


def test_safety_that_follows_the_back_off_lands():
    s = Script()
    s.boot_and_fly()
    s.approach_and_decide("right", 0.9, -10.0)
    s.until_state(State.SIDESTEP, 5)
    s.run(0.3)
    start = s.m.odo.x
    while s.m.state in (State.BACKOFF_SIDESTEP, State.SIDESTEP):
        s.nano(Safety(time_ms=int(s.t * 1000), distance_cm=50, safety_cm=60))   # every 100 ms, as the Nano does
        s.run(0.1)
        assert s.t < 60
    assert s.m.state == State.LAND and s.m.land_reason == "SAFETY does not clear while backing off"
    assert start - s.m.odo.x == pytest.approx(3 * s.m.cfg.backoff_m, abs=0.05)


def test_keep_offset_flies_straight_on():
    s = Script(MissionConfig(goal_m=9.0, return_to_line=False))
    s.boot_and_fly()
    s.m.odo.y = -0.8
    s.run(1.0)
    assert all(a.roll == pytest.approx(0.0, abs=0.02) for a in s.of(DroneCommand)[-10:])
    assert s.m.odo.y == pytest.approx(-0.8, abs=0.02)


# --- something else in the beam at the stop (the fault campaign's SAFETY at the worst moment) -----------
def test_safety_from_something_nearer_during_the_brake_voids_the_decision_and_approaches_again():
    s = Script()
    s.boot_and_fly()
    s.approach()
    assert s.m.state == State.BRAKE_FOR_DECISION
    s.run(0.2)
    s.distance_cm = 40                                 # a hand in the beam, 70 cm nearer than the obstacle
    s.nano(Safety(time_ms=int(s.t * 1000), distance_cm=40, safety_cm=60))
    s.feed(DecisionResult(s.t, "right", -20.0, 0.9, "scripted"))   # taken on frames without it
    s.until_state(State.BACKOFF_RETRY, 5)
    assert "SIDESTEP" not in s.states()
    assert s.states()[-3:] == ["BRAKE_FOR_DECISION", "DECIDE", "BACKOFF_RETRY"]
    assert "something else came into the beam" in s.states_why()[-1]
    intruder = [a for a in s.of(LogEvent) if a.kind == "intruder"]
    assert len(intruder) == 1 and intruder[0].data["distance_cm"] == 40
    assert 100 <= intruder[0].data["expected_cm"] <= 120
    # it leaves: back off to where the Nano re-arms, approach again, and avoid on the new decision
    s.distance_cm = 180
    s.until_state(State.REARM, 10)
    s.feed(CommandResult(s.t, "SET_MODE", True, "ack"))
    s.run(0.5)
    s.approach_and_decide("right", 0.9, -20.0)
    s.until_state(State.SIDESTEP, 5)


def test_the_obstacle_itself_nearer_after_an_overshoot_is_not_an_intruder():
    # thresholds near the safety distance: braking takes the drone under it, toward the obstacle measured
    # (thresholds the mission would not fly at its speed: braking assumed instant for this test)
    s = Script(nano_config={"threshold1_cm": 100, "threshold2_cm": 85, "threshold3_cm": 70, "safety_cm": 60},
               brake_reaction_s=0.0, brake_margin_cm=0, thresholds_follow_speed=False)
    s.boot_and_fly()
    for i, cm in ((1, 100), (2, 85), (3, 70)):
        s.trigger(i, cm)
        s.feed(FrameResult(s.t, i, True, 10.0, 100 + i))
        s.run(0.5 if i < 3 else 0.2)
    a = s.m.approach
    expected_cm = a.triggers[3].measured_cm - (s.m.odo.x - a.third_x) * 100.0
    near = int(expected_cm - 100 * s.m.cfg.stop_range_tolerance_m + 3)   # nearer, within the tolerance
    assert near < 60
    s.distance_cm = near
    s.nano(Safety(time_ms=int(s.t * 1000), distance_cm=near, safety_cm=60))
    s.feed(DecisionResult(s.t, "left", 20.0, 0.9, "scripted"))
    s.until_state(State.SIDESTEP, 5)
    assert not [e for e in s.of(LogEvent) if e.kind == "intruder"]
    assert [e for e in s.of(LogEvent) if e.kind == "safety"]   # logged all the same


def test_something_nearer_while_deciding_with_no_retry_left_backs_off_and_lands():
    s = Script(approach_retries=0)
    s.boot_and_fly()
    s.approach()
    s.until_state(State.DECIDE, 5)
    s.distance_cm = 50                                  # DISTANCE alone (above no safety distance): the same
    s.run(0.3)
    s.feed(DecisionResult(s.t, "left", 20.0, 0.9, "scripted"))
    s.until_state(State.DONE, 20)
    assert s.states()[-4:] == ["DECIDE", "BACKOFF_TO_LAND", "LAND", "DONE"]
    assert "something else came into the beam" in s.of(Finished)[0].reason


# --- the camera's cruise watch ----------------------------------------------------------------------------
def _sight(s, blocked=True, nearest=1.1, left=-0.2, right=-0.3, cruise_t=None):
    s.feed(CameraSighting(s.t, s.m.since if cruise_t is None else cruise_t, blocked, 8 if blocked else 1,
                          nearest, left, right, 300, 1.5, 1))
    s.run(0.2)


def test_the_watch_acts_on_two_sightings_in_a_row_of_this_cruise_before_the_goal_only():
    s = Script()
    s.boot_and_fly()
    s.run(0.3)
    _sight(s)
    _sight(s, blocked=False)                 # a frame that saw nothing in the way: start counting again
    _sight(s)
    _sight(s, cruise_t=s.m.since - 1.0)      # a frame of an earlier cruise: not this one's, and not counted
    assert s.m.state == State.CRUISE
    _sight(s)
    assert s.m.state in (State.BRAKE_FOR_SIGHTING, State.SLIDE_CLEAR)
    assert [e.data["count"] for e in s.of(LogEvent) if e.kind == "sighting"] == [1, 1, 2]


def test_what_the_watch_sees_beyond_the_goal_line_is_the_goals():
    s = Script()
    s.boot_and_fly()
    s.run(0.3)
    s.m.odo.x = 5.0
    for _ in range(3):
        _sight(s, nearest=1.4)   # 5 + 0.15 + 1.4 m: beyond the 6 m goal with the hull and its margin
    assert s.m.state == State.CRUISE and not [e for e in s.of(LogEvent) if e.kind == "sighting"]


def test_once_the_triggers_have_come_the_watch_is_the_approachs_business():
    s = Script()
    s.boot_and_fly()
    s.run(0.3)
    s.trigger(1, 150)
    for _ in range(3):
        _sight(s)
    assert s.m.state == State.CRUISE and not [e for e in s.of(LogEvent) if e.kind == "sighting"]


@pytest.mark.parametrize("left, right, slide", [(-0.2, -0.3, 0.31), (0.45, 0.12, -0.39)])
def test_the_slide_goes_away_from_the_sighting_until_its_inner_edge_clears_the_hull_then_cruises_on(
        left, right, slide):
    s = Script()
    s.boot_and_fly()
    s.run(0.3)
    _sight(s, left=left, right=right)
    _sight(s, left=left, right=right)
    s.until_state(State.SLIDE_CLEAR, 5)
    y0 = s.m.manoeuvre.stop_y
    assert s.m.slide_left_m == pytest.approx(slide)   # hull 0.26 + margin 0.25 from the inner edge
    s.until_state(State.CRUISE, 10)
    assert s.m.odo.y - y0 == pytest.approx(slide, abs=0.06)
    assert s.m.nano_mode == int(OpMode.ACTIVE) and not [a for a in s.of(NanoCommand) if a.command == "SET_MODE"]
    s.run_until(lambda: s.m.finished is not None, 60)
    assert s.m.finished.success


def test_a_slide_beyond_max_sidestep_lands_instead():
    s = Script(max_sidestep_m=0.2)
    s.boot_and_fly()
    s.run(0.3)
    _sight(s)
    _sight(s)
    assert s.m.state == State.BRAKE_TO_LAND
    s.until_state(State.DONE, 10)
    assert "beyond 0.2 m from the take-off line" in s.m.finished.reason


def test_the_watch_can_be_turned_off():
    s = Script(camera_watch=False)
    s.boot_and_fly()
    s.run(0.3)
    assert s.m.watch_limits() is None
    s2 = Script()
    s2.boot_and_fly()
    s2.run(0.3)
    assert s2.m.watch_limits() == (1.5, pytest.approx(0.36))
    s2.m.odo.vx = 0.5 * s2.m.cruise_speed    # accelerating: the odometry's steps are not the camera's
    assert s2.m.watch_limits() is None
