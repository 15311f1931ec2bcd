"""Triggers and modes of the compiled firmware on the simulated Nano (issue 4).

The true distance comes from a profile; the assertions are on what the ground station's link
received, as in flight.
"""

from __future__ import annotations

import pytest

from groundstation.protocol import (
    TRIGGER_REPEAT,
    Ack,
    Mode,
    ModeReason,
    OpMode,
    Safety,
    SetMode,
    Trigger,
)
from hilrig.nano import Profile

THRESHOLDS = (150, 135, 120)
SAFETY_CM = 60  # the firmware's default (CONFIG at boot says so; checked below)


def true_at(profile: Profile, t: float) -> float:
    keys = [(float(line.split()[0]), float(line.split()[2])) for line in profile.lines if line.split()[1] == "distance"]
    if t <= keys[0][0]:
        return keys[0][1]
    for (t0, d0), (t1, d1) in zip(keys, keys[1:]):
        if t0 <= t <= t1:
            return d1 if t1 == t0 else d0 + (d1 - d0) * (t - t0) / (t1 - t0)
    return keys[-1][1]


def assert_three_triggers(triggers, profile=None, tolerance_cm=3):
    assert [t.index for t in triggers] == [1, 2, 3], triggers
    assert [t.threshold_cm for t in triggers] == list(THRESHOLDS)
    for t in triggers:
        assert abs(t.measured_cm - t.threshold_cm) <= tolerance_cm, t
        if profile is not None:
            # measured when the true distance was there too (not a lucky noisy reading)
            assert abs(true_at(profile, t.time_ms / 1000.0) - t.threshold_cm) <= tolerance_cm + 1, t
    assert [t.time_ms for t in triggers] == sorted(t.time_ms for t in triggers)


@pytest.mark.parametrize("speed_cm_s", [25, 60, 120])
def test_clean_approach_gives_three_triggers_then_passive(nano_flight, speed_cm_s):
    profile = Profile().noise(1.0).approach(250, 80, speed_cm_s=speed_cm_s, start=1.0).hold(1.0)
    flight = nano_flight(profile=profile)
    flight.run(profile.end)
    triggers = flight.messages(Trigger)
    assert_three_triggers(triggers, profile)
    # every trigger went out TRIGGER_REPEAT times; the link kept the first of each
    assert flight.link.stats["trigger_copies"] == 3 * (TRIGGER_REPEAT - 1)
    modes = flight.messages(Mode)
    assert [(m.mode, m.reason) for m in modes] == [(OpMode.ACTIVE, ModeReason.BOOT),
                                                   (OpMode.PASSIVE, ModeReason.THIRD_TRIGGER)]
    passive = modes[1]
    assert passive.time_ms >= triggers[2].time_ms
    # MODE PASSIVE comes after the third TRIGGER on the wire too
    order = [m for m in flight.messages(Trigger, Mode)]
    assert order.index(passive) > order.index(triggers[2])


def test_safety_in_passive_under_the_safety_distance(nano_flight):
    profile = (Profile().noise(1.0).approach(250, 100, speed_cm_s=60, start=0.5).hold(1.0)
               .move_to(40, speed_cm_s=40).hold(1.0).move_to(100, speed_cm_s=40).hold(1.0))
    flight = nano_flight(profile=profile)
    flight.run(profile.end)
    assert_three_triggers(flight.messages(Trigger), profile)
    safety = flight.messages(Safety)
    assert safety, "no SAFETY while under the safety distance in PASSIVE"
    for s in safety:
        assert s.safety_cm == SAFETY_CM
        assert s.distance_cm < SAFETY_CM
        assert true_at(profile, s.time_ms / 1000.0) < SAFETY_CM + 3, s
    # repeated every SAFETY_REPEAT_MS while under: 40 cm held 1 s plus the way there and back
    assert len(safety) >= 10
    gaps = [b.time_ms - a.time_ms for a, b in zip(safety, safety[1:])]
    # every SAFETY_REPEAT_MS, and not more often (a reading dithering at the boundary is no reason
    # to send more: the link is shared with the triggers)
    assert max(gaps) <= 150 and min(gaps) >= 90, gaps
    # once back above, it stops
    t_back = profile.crossing_times(SAFETY_CM, approaching=False)[0]
    assert max(s.time_ms for s in safety) / 1000.0 <= t_back + 0.2


def test_hovering_at_the_safety_distance_does_not_flood_the_link(nano_flight):
    profile = (Profile().noise(2.5).approach(250, 100, speed_cm_s=80, start=0.5).hold(0.5)
               .move_to(SAFETY_CM, speed_cm_s=40).hold(3.0))
    flight = nano_flight(profile=profile)
    flight.run(profile.end)
    assert_three_triggers(flight.messages(Trigger), profile, tolerance_cm=3)
    hover = [s for s in flight.messages(Safety) if s.time_ms / 1000.0 >= profile.end - 3.0]
    assert hover, "no SAFETY while hovering at the safety distance"
    # at most one SAFETY per SAFETY_REPEAT_MS (100 ms): 3 s of hovering, 31 at most
    gaps = [b.time_ms - a.time_ms for a, b in zip(hover, hover[1:])]
    assert len(hover) <= 31 and min(gaps) >= 90, gaps


def test_no_safety_while_active(nano_flight):
    # ACTIVE mode: the drone has not started its manoeuvre; SAFETY is PASSIVE's job only
    profile = Profile().noise(1.0).distance(0, 40).hold(2.0)
    flight = nano_flight(profile=profile)
    flight.run(profile.end)
    assert not flight.messages(Safety)
    assert not flight.messages(Trigger), "no trigger without an approach through the thresholds"


def test_set_mode_active_rearms_the_triggers(nano_flight):
    profile = Profile().noise(1.0).approach(250, 90, speed_cm_s=60, start=0.5).hold(0.5).move_to(250, speed_cm_s=100).hold(1.0)
    flight = nano_flight(profile=profile)
    flight.run(profile.end)
    assert_three_triggers(flight.messages(Trigger), profile)

    ack = flight.command(SetMode(mode=OpMode.ACTIVE))
    assert isinstance(ack, Ack) and ack.cmd_msgid == SetMode.ID
    flight.run(0.3)
    modes = flight.messages(Mode)
    assert (modes[-1].mode, modes[-1].reason) == (OpMode.ACTIVE, ModeReason.COMMAND)

    # a second approach from here
    flight.sim.ramp(80, (250 - 80) / 60)
    flight.run((250 - 80) / 60 + 1.0)
    triggers = flight.messages(Trigger)
    assert len(triggers) == 6, triggers
    assert_three_triggers(triggers[3:])
    assert triggers[3].time_ms > ack.time_ms
    modes = flight.messages(Mode)
    assert (modes[-1].mode, modes[-1].reason) == (OpMode.PASSIVE, ModeReason.THIRD_TRIGGER)


def test_set_mode_passive_stops_triggers(nano_flight):
    profile = Profile().noise(1.0).distance(0, 250)
    flight = nano_flight(profile=profile)
    flight.run(0.5)
    flight.command(SetMode(mode=OpMode.PASSIVE))
    flight.sim.ramp(80, 3.0)
    flight.run(4.0)
    assert not flight.messages(Trigger)
    assert flight.messages(Mode)[-1].mode == OpMode.PASSIVE
