"""The compiled firmware on the simulated Nano: boot, HEALTH, DISTANCE, PING (issue 4)."""

from __future__ import annotations

from groundstation.protocol import (
    LAYOUT_HASH,
    PROTOCOL_VERSION,
    Boot,
    Config,
    Distance,
    DistFlag,
    Health,
    Mode,
    ModeReason,
    OpMode,
    Ping,
    ResetCause,
    Trigger,
)
from hilrig.nano import Profile


def test_boot_sends_boot_mode_and_config_first(nano_flight):
    flight = nano_flight(profile=Profile().distance(0, 300))
    flight.run(0.5)
    first = flight.messages()[:2]
    assert isinstance(first[0], Boot), flight.messages()[:3]
    boot = first[0]
    assert boot.reset_cause == ResetCause.POWER_ON
    assert (boot.protocol_version, boot.layout_hash) == (PROTOCOL_VERSION, LAYOUT_HASH)
    assert boot.seq == 0
    assert isinstance(first[1], Mode) and first[1].mode == OpMode.ACTIVE and first[1].reason == ModeReason.BOOT
    assert flight.link.session.problem is None


def test_health_every_second_with_the_sensor_rate(nano_flight):
    flight = nano_flight(profile=Profile().distance(0, 300))
    flight.run(5.5)
    health = flight.messages(Health)
    assert len(health) == 5, [h.time_ms for h in health]
    gaps = [b.time_ms - a.time_ms for a, b in zip(health, health[1:])]
    assert all(950 <= g <= 1050 for g in gaps), gaps
    for h in health:
        assert h.mode == OpMode.ACTIVE
        assert h.flags & DistFlag.VALID
        assert h.i2c_errors == 0 and h.invalid_readings == 0 and h.tx_dropped == 0 and h.rx_rejected == 0
    # the issue asks for 100 Hz or more in ACTIVE mode
    assert min(h.measure_rate_hz for h in health[1:]) >= 100
    # and no more than the LIDAR-Lite v3 can do (about 500 Hz at best, 270 Hz at its default
    # acquisition count): a sensor model that let STATUS go idle at once would go far beyond
    assert max(h.measure_rate_hz for h in health) <= 500
    assert not flight.messages(Trigger)
    stats = flight.link.stats
    assert stats["lost"] == 0 and stats["crc_errors"] == 0 and stats["garbage_bytes"] == 0


def test_distance_reports_follow_the_true_distance(nano_flight):
    flight = nano_flight(profile=Profile().noise(1.0).distance(0, 300).distance(1.0, 300).distance(3.0, 200).hold(1.0))
    flight.run(4.0)
    reports = [d for d in flight.messages(Distance) if d.flags & DistFlag.VALID]
    config = flight.messages(Config)[0]
    # at the configured rate (10 Hz by default): about 40 in 4 s
    assert abs(len(flight.messages(Distance)) - 4.0 * config.distance_rate_hz) <= 2
    for d in reports:
        t = d.time_ms / 1000.0
        true_cm = 300 if t <= 1.0 else (300 - 50 * (t - 1.0) if t <= 3.0 else 200)
        # a median filter lags a moving target by a few measurements (3 ms each)
        assert abs(d.distance_cm - true_cm) <= 4, (t, d)


def test_ping_is_acknowledged(nano_flight):
    flight = nano_flight(profile=Profile().distance(0, 300))
    flight.run(0.3)
    for _ in range(3):
        ack = flight.command(Ping())
        assert ack.cmd_msgid == Ping.ID
    assert flight.link.stats["retries"] == 0
