"""The Nano's configuration as the truth (CONFIG, GET_CONFIG, check_nano_config, the derived distances),
the ``groundstation config`` checks, and the operator's commands (no I/O, exact expectations)."""

from __future__ import annotations

import sys

import pytest

from groundstation.cli import main
from groundstation.mission import (CommandResult, DroneCommand, Finished, FrameResult, MissionConfig, NanoCommand,
                                   Operator, State, check_nano_config)
from groundstation.mission.config import FACTORY_NANO_CONFIG, preflight_clear_cm, retry_clear_cm
from groundstation.mission.events import LogEvent, event_from_dict, event_to_dict
from groundstation.protocol import Mode, ModeReason, OpMode, Trigger

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from test_mission_machine import Script  # noqa: E402

HIGH = {"threshold1_cm": 200, "threshold2_cm": 185, "threshold3_cm": 170}


# --- check_nano_config ------------------------------------------------------------------------------
def test_factory_and_200_185_170_configurations_can_fly():
    assert check_nano_config(MissionConfig(), FACTORY_NANO_CONFIG) == []
    assert check_nano_config(MissionConfig(), dict(FACTORY_NANO_CONFIG, **HIGH)) == []


@pytest.mark.parametrize("fields, problem", [
    ({"threshold1_cm": 150, "threshold2_cm": 148, "threshold3_cm": 120},
     "thresholds 150 148 120 cm: T1-T2 is 2 cm and T2-T3 is 28 cm apart, the vision's distance ratios need "
     "13 to 17 cm"),
    ({"threshold1_cm": 150, "threshold2_cm": 135, "threshold3_cm": 110},
     "thresholds 150 135 110 cm: T2-T3 is 25 cm apart"),
    ({"distance_rate_hz": 4}, "rate 4 Hz: DISTANCE under 5 Hz"),
    ({"distance_rate_hz": 0}, "rate 0 Hz"),
    ({"safety_cm": 120}, "safety 120 cm: not under the last threshold T3 120 cm"),
])
def test_a_configuration_the_mission_cannot_fly_is_named(fields, problem):
    problems = check_nano_config(MissionConfig(), dict(FACTORY_NANO_CONFIG, **fields))
    assert len(problems) == 1 and problems[0].startswith(problem), problems


def test_partial_configurations_check_only_their_rules():
    assert check_nano_config(MissionConfig(), {"distance_rate_hz": 10}) == []
    assert check_nano_config(MissionConfig(), {"safety_cm": 500}) == []          # no T3 given: nothing to compare
    assert len(check_nano_config(MissionConfig(), {"threshold1_cm": 150, "threshold2_cm": 149})) == 1


def test_the_derived_distances_follow_the_thresholds_and_the_hysteresis():
    cfg = MissionConfig()
    assert preflight_clear_cm(cfg, FACTORY_NANO_CONFIG) == 160      # the old fixed PREFLIGHT_CLEAR_CM
    assert retry_clear_cm(cfg, FACTORY_NANO_CONFIG) == 165          # the old fixed retry_clear_cm
    high = dict(FACTORY_NANO_CONFIG, **HIGH, hysteresis_cm=5)
    assert preflight_clear_cm(cfg, high) == 212 and retry_clear_cm(cfg, high) == 217


# --- groundstation config: refused before the port is opened ----------------------------------------
@pytest.mark.parametrize("argv, rule", [
    (["--thresholds", "150", "148", "120"], "--thresholds 150 148 120 cm: T1-T2 is 2 cm and T2-T3 is 28 cm apart"),
    (["--thresholds", "200", "185", "150"], "--thresholds 200 185 150 cm: T2-T3 is 35 cm apart"),
    (["--rate", "0"], "--rate 0 Hz: DISTANCE under 5 Hz"),
    (["--rate", "4"], "--rate 4 Hz"),
])
def test_config_command_refuses_what_the_mission_cannot_fly(tmp_path, capsys, argv, rule):
    assert main(["config", str(tmp_path / "ttyNONE"), *argv]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and rule in err[0] and "cannot open" not in err[0], err


def test_config_command_accepts_200_185_170_and_then_needs_the_port(tmp_path, capsys):
    assert main(["config", str(tmp_path / "ttyNONE"), "--thresholds", "200", "185", "170"]) == 1
    err = capsys.readouterr().err
    assert "cannot open" in err and "ttyNONE" in err       # the values passed: the port is what is missing


# --- the mission and the Nano's CONFIG ----------------------------------------------------------------
def test_preflight_asks_for_the_config_and_waits_for_it():
    s = Script()
    s.answer_get_config = False
    s.run(0.2)
    assert s.of(NanoCommand)[0] == NanoCommand("GET_CONFIG")
    assert s.m.state == State.PREFLIGHT
    assert any("no CONFIG from the Nano" in p for p in s.m.preflight_problems())
    s.run(2.0)
    assert [a.command for a in s.of(NanoCommand)].count("GET_CONFIG") == 2          # asked again after 2 s
    s.nano(s.config_message())                          # the CONFIG the Nano sends at boot is as good
    s.run(0.1)
    assert s.m.state == State.TAKEOFF


def test_our_own_command_echoed_is_not_the_nano():
    from groundstation.mission import Mission, NanoMessage
    from groundstation.protocol import GetConfig

    m = Mission()
    out = m.step(NanoMessage(0.0, GetConfig()))
    assert m.link_t is None and out[0].kind == "echo"
    assert "no message from the Nano (powered? XBee paired? right port?)" in m.preflight_problems()


def test_no_config_never_takes_off():
    s = Script()
    s.answer_get_config = False
    s.run(11.0)
    assert s.m.state == State.DONE
    fin = s.of(Finished)
    assert fin[0].outcome == "preflight failed" and "no CONFIG from the Nano (GET_CONFIG unanswered)" in fin[0].reason
    assert not [a for a in s.of(DroneCommand) if a.command == "takeoff"]


def test_150_148_120_is_refused_before_take_off_with_a_one_line_reason():
    s = Script(nano_config={"threshold1_cm": 150, "threshold2_cm": 148, "threshold3_cm": 120})
    s.run(0.5)
    assert s.m.state == State.DONE
    fin = s.of(Finished)
    assert len(fin) == 1 and fin[0].outcome == "preflight failed" and not fin[0].success
    assert fin[0].reason == ("thresholds 150 148 120 cm: T1-T2 is 2 cm and T2-T3 is 28 cm apart, the vision's "
                             "distance ratios need 13 to 17 cm (they assume 15 cm)")
    assert "\n" not in fin[0].reason
    assert not [a for a in s.of(DroneCommand) if a.command == "takeoff"]


@pytest.mark.parametrize("fields, setting", [({"distance_rate_hz": 4}, "rate 4 Hz"),
                                             ({"safety_cm": 125}, "safety 125 cm")])
def test_a_slow_rate_or_a_high_safety_distance_is_refused(fields, setting):
    s = Script(nano_config=fields)
    s.run(0.5)
    assert s.m.state == State.DONE and s.of(Finished)[0].reason.startswith(setting)


def test_200_185_170_preflight_clear_distance_comes_from_the_config():
    s = Script(nano_config=HIGH)
    s.distance_cm = 205          # clear of the factory 160, but inside 200 + 3 + 7
    s.run(0.5)
    assert s.m.state == State.PREFLIGHT
    assert any("the LIDAR reads 205 cm" in p and "need 210 cm" in p for p in s.m.preflight_problems())
    s.distance_cm = 260
    s.run(0.3)
    assert s.m.state == State.TAKEOFF


def test_200_185_170_approach_decides_on_its_triggers():
    s = Script(nano_config=HIGH)
    s.distance_cm = 300
    s.boot_and_fly()
    for i, cm in ((1, 200), (2, 185), (3, 170)):
        s.distance_cm = cm
        s.nano(Trigger(time_ms=int(s.t * 1000), index=i, threshold_cm=cm, measured_cm=cm))
        s.feed(FrameResult(s.t, i, True, 10.0, 100 + i))
        if i < 3:
            s.run(0.5)
    assert s.m.state == State.BRAKE_FOR_DECISION and s.m.approach.broken == ""


def test_200_185_170_missed_triggers_back_off_to_the_right_distance_and_re_arm():
    s = Script(nano_config=HIGH)
    s.distance_cm = 300
    s.boot_and_fly()
    s.run(0.5)
    s.distance_cm = 159          # under T3 170 - 10 with no TRIGGER: missed (the factory 110 would fly on)
    s.run(0.2)
    assert s.m.state == State.BRAKE_FOR_RETRY
    assert s.m.approach.broken == "the LIDAR reads 159 cm with no TRIGGER of the three: triggers missed"
    s.until_state(State.BACKOFF_RETRY, 5)
    assert "back off to 215 cm" in s.states_why()[-1]
    s.distance_cm = 170          # beyond the factory 165, not beyond 200 + 3 + 12: the Nano would not re-arm
    s.run(1.5)
    assert s.m.state == State.BACKOFF_RETRY
    s.distance_cm = 216
    s.until_state(State.REARM, 5)
    assert s.of(NanoCommand)[-1] == NanoCommand("SET_MODE", "ACTIVE")
    s.feed(CommandResult(s.t, "SET_MODE", True, "ack"))
    assert s.m.state == State.CRUISE and s.m.approach.triggers == {} and s.m.approach.broken == ""
    s.run(0.3)
    for i, cm in ((1, 201), (2, 186), (3, 171)):     # the new approach: all three thresholds again
        s.distance_cm = cm
        s.nano(Trigger(time_ms=int(s.t * 1000), index=i, threshold_cm=cm - 1, measured_cm=cm))
        if i < 3:
            s.run(0.3)
    assert s.m.state == State.BRAKE_FOR_DECISION and s.m.cycle == 1 and s.m.approach.broken == ""
    assert s.states() == ["TAKEOFF", "CRUISE", "BRAKE_FOR_RETRY", "BACKOFF_RETRY", "REARM", "CRUISE",
                          "BRAKE_FOR_DECISION"]


def test_a_decision_for_another_approach_is_ignored():
    from groundstation.mission import DecisionResult

    s = Script()
    s.boot_and_fly()
    for i in (1, 2, 3):
        s.trigger(i)
        if i < 3:
            s.run(0.4)
    s.feed(DecisionResult(s.t, "left", 10.0, 0.9, "late", cycle=0))
    assert s.m.approach.decision is None
    s.feed(DecisionResult(s.t, "left", 10.0, 0.9, "this one", cycle=1))
    assert s.m.approach.decision.reason == "this one"


# --- the operator -------------------------------------------------------------------------------------
def test_operator_hover_holds_until_land():
    s = Script()
    s.boot_and_fly()
    s.run(0.5)
    s.feed(Operator(s.t, "hover"))
    assert s.m.state == State.HOVER
    s.run(5.0)
    assert s.m.state == State.HOVER and all(a == DroneCommand("hover") for a in s.of(DroneCommand)[-20:])
    s.nano(Mode(time_ms=int(s.t * 1000), mode=OpMode.PASSIVE, reason=ModeReason.THIRD_TRIGGER))
    s.feed(Operator(s.t, "land"))
    assert s.m.state == State.LAND and s.m.land_reason == "operator: land"
    s.until_state(State.DONE, 5)
    assert s.of(Finished) == [Finished("landed", False, "operator: land")]


def test_operator_hover_times_out_into_a_landing_and_a_new_hover_restarts_the_clock():
    s = Script(operator_hover_timeout_s=2.0)
    s.boot_and_fly()
    s.feed(Operator(s.t, "hover"))
    s.run(1.5)
    s.feed(Operator(s.t, "hover"))
    s.run(1.5)
    assert s.m.state == State.HOVER
    s.until_state(State.LAND, 2)
    assert s.m.land_reason == "no operator command for 2 s in HOVER"


def test_operator_emergency_cuts_the_motors():
    s = Script()
    s.boot_and_fly()
    s.feed(Operator(s.t, "emergency"))
    assert DroneCommand("emergency") in s.actions
    assert s.m.state == State.EMERGENCY
    assert s.of(Finished) == [Finished("emergency", False, "the operator cut the motors (emergency)")]


def test_operator_before_take_off_ends_the_mission_and_a_bad_command_is_refused():
    s = Script()
    s.feed(Operator(0.0, "land"))
    assert s.of(Finished) == [Finished("aborted", False, "operator: land before take-off")]
    with pytest.raises(ValueError, match="command: 'fly' is not one of hover, land, emergency"):
        Operator(0.0, "fly")
    e = Operator(1.5, "hover")
    assert event_from_dict(event_to_dict(e)) == e


# --- the trigger distances follow the cruise speed ----------------------------------------------------
def test_the_stopping_distance_and_the_thresholds_for_each_speed():
    from groundstation.mission.config import stopping_distance_m, threshold3_needed_cm, thresholds_for_speed

    cfg = MissionConfig()
    assert stopping_distance_m(cfg, 0.3) == pytest.approx(0.3 * 0.25 + 0.09 / 3.0)
    assert stopping_distance_m(cfg, 1.0) == pytest.approx(0.25 + 1 / 3.0)
    assert thresholds_for_speed(cfg, FACTORY_NANO_CONFIG) == FACTORY_NANO_CONFIG     # 0.3 m/s: the paper's
    fast = MissionConfig(cruise_speed=1.5)
    assert threshold3_needed_cm(fast, 60) == 60 + 113 + 10
    t = thresholds_for_speed(fast, FACTORY_NANO_CONFIG)
    assert (t["threshold1_cm"], t["threshold2_cm"], t["threshold3_cm"]) == (213, 198, 183)
    assert {k: t[k] for k in ("hysteresis_cm", "safety_cm", "distance_rate_hz")} == {
        "hysteresis_cm": 3, "safety_cm": 60, "distance_rate_hz": 10}
    assert check_nano_config(fast, t) == []
    problems = check_nano_config(fast, FACTORY_NANO_CONFIG)
    assert len(problems) == 1 and problems[0].startswith(
        "thresholds: T3 120 cm is too near for braking at 1.5 m/s: it takes 113 cm, so T3 must be at least 183 cm")
    with pytest.raises(ValueError, match="nano"):
        thresholds_for_speed(fast, {"threshold3_cm": 120})


def test_a_fast_cruise_sets_the_nanos_thresholds_before_take_off():
    s = Script(cruise_speed=1.0, max_tilt=0.6)
    s.run(1.0)
    assert s.set_configs == [(159, 144, 129, 3, 60, 10)]
    assert s.m.nano_config["threshold3_cm"] == 129            # read back from the Nano, not assumed
    assert s.m.state == State.TAKEOFF
    assert [e for e in s.of(LogEvent) if e.kind == "nano_thresholds"]


def test_the_paper_speed_keeps_the_nanos_thresholds_and_a_refused_set_config_is_a_refusal():
    s = Script()
    s.run(0.5)
    assert s.set_configs == [] and s.m.state == State.TAKEOFF
    s = Script(cruise_speed=1.0, max_tilt=0.6)
    s.accept_set_config = False
    s.run(1.0)
    assert s.m.state == State.DONE
    fin = s.of(Finished)[0]
    assert fin.outcome == "preflight failed" and fin.reason.startswith("the Nano refused the thresholds for 1 m/s")


def test_thresholds_that_do_not_follow_the_speed_are_refused_with_the_rule():
    s = Script(cruise_speed=1.0, max_tilt=0.6, thresholds_follow_speed=False)
    s.run(0.5)
    assert s.set_configs == [] and s.m.state == State.DONE
    assert "T3 120 cm is too near for braking at 1 m/s" in s.of(Finished)[0].reason


def test_the_cruise_flies_at_most_what_the_measured_frame_rate_allows():
    from groundstation.mission import max_cruise_speed

    s = Script(cruise_speed=1.0, max_tilt=0.6)            # the fake video: a frame each 40 ms tick, 25 frames/s
    s.boot_and_fly()
    limit = max_cruise_speed(frame_period_s=0.04)
    assert s.m.video_fps == pytest.approx(25.0, rel=0.01)
    assert s.m.cruise_speed == pytest.approx(limit, abs=0.002) and limit < 0.6
    logged = [e for e in s.of(LogEvent) if e.kind == "cruise_limited"]
    assert len(logged) == 1 and "25.0 frames/s" in logged[0].text
    s.run(3.0)
    assert s.vx == pytest.approx(limit, abs=0.03)          # flown, not only said
    free = Script(cruise_speed=1.0, max_tilt=0.6, cruise_limit_from_video=False)
    free.boot_and_fly()
    free.run(3.0)
    assert free.m.cruise_speed == 1.0 and free.vx == pytest.approx(1.0, abs=0.05)
    slow = Script()                          # 0.3 m/s is under the limit: nothing changes
    slow.boot_and_fly()
    assert slow.m.cruise_speed == 0.3 and not [e for e in slow.of(LogEvent) if e.kind == "cruise_limited"]
    # the paper's newest frame is the video's latency old: the limit is the paper's ~0.09 m/s
    paper = Script(frame_selection="newest")
    paper.boot_and_fly()
    assert paper.m.cruise_speed == pytest.approx(max_cruise_speed(frame_period_s=0.04, timing_uncertainty_s=0.4),
                                                 abs=0.002)
    assert 0.08 < paper.m.cruise_speed < 0.1


def test_a_cruise_the_tilt_cannot_fly_is_refused_by_name():
    with pytest.raises(ValueError, match="cruise_speed: 1 m/s needs max_tilt 0.48 or more"):
        MissionConfig(cruise_speed=1.0).validate()
    assert MissionConfig(cruise_speed=2.0, max_tilt=1.0).validate().cruise_speed == 2.0
    with pytest.raises(ValueError, match="cruise_speed"):
        MissionConfig(cruise_speed=2.5, max_tilt=1.0).validate()


def test_the_frame_selection_is_matched_by_default_newest_on_request_and_nothing_else():
    assert MissionConfig().frame_selection == "matched"
    assert MissionConfig(frame_selection="newest").validate().frame_selection == "newest"
    with pytest.raises(ValueError, match="frame_selection: 'latest' is not one of matched, newest"):
        MissionConfig(frame_selection="latest").validate()
    # a logged configuration keeps it; a number there is named
    assert MissionConfig.from_dict({"frame_selection": "newest"}).frame_selection == "newest"
    with pytest.raises(ValueError, match="frame_selection: 1 is not a str"):
        MissionConfig.from_dict({"frame_selection": 1})
