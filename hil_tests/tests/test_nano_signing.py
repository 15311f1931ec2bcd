"""Signed commands on the compiled firmware (issue 12): the ground station's signed commands work; a
second "radio" writing to the same pty (unsigned, wrongly signed, replayed, old) is refused every
time, counted in HEALTH, never answered, and the approach it tries to disturb goes on; pairing
needs the jumper."""

from __future__ import annotations

import os
import secrets

import pytest

from groundstation import cli
from groundstation import protocol as p
from groundstation.signing import Signer, load_key, timestamp_now
from hilrig.nano import RIG_KEY, Profile, SimNano

from test_nano_triggers import assert_three_triggers


def downlink_frames(log):
    """The frames the Nano received, from simnano's UART log ("d" lines): what a stranger with a
    radio on the same channel records."""
    data = bytes(int(line.split()[2], 16) for line in log.read_text().splitlines() if line.startswith("d "))
    frames, i = [], 0
    while i < len(data):
        assert data[i] == p.STX, "the ground station's downlink has no garbage"
        n = data[i + 1] + 7
        frames.append(data[i:i + n])
        i += n
    return frames


def last_health(flight):
    return flight.messages(p.Health)[-1]


def test_a_second_radio_is_refused_every_time_and_the_approach_goes_on(nano_flight, tmp_path):
    log = tmp_path / "uart.log"
    profile = Profile().noise(1.0).distance(0, 250).approach(250, 80, speed_cm_s=25, start=3.0).hold(1.0)
    flight = nano_flight(profile=profile, uart_log=log)
    flight.run(0.5)

    # the ground station's signed commands work
    assert flight.command(p.SetMode(mode=p.OpMode.PASSIVE)).cmd_msgid == p.SetMode.ID
    assert flight.command(p.SetMode(mode=p.OpMode.ACTIVE)).cmd_msgid == p.SetMode.ID
    flight.run(0.2)
    recorded = downlink_frames(log)
    passive_frame = next(f for f in recorded if p.decode_frame(f) == p.SetMode(mode=p.OpMode.PASSIVE))
    active_frame = recorded[-1]
    assert p.decode_frame(active_frame) == p.SetMode(mode=p.OpMode.ACTIVE)
    assert all(p.verify_signature(f, RIG_KEY) for f in recorded)
    answered_before = len(flight.messages(p.Ack, p.Nack))

    stranger_key = secrets.token_bytes(32)
    stamp = timestamp_now() + 10**7  # a stranger's clock may run ahead: no help without the key
    attacks = {
        "rx_unsigned": lambda i: p.encode(p.SetMode(mode=p.OpMode.PASSIVE), seq=200 + i),
        "rx_bad_signature": lambda i: p.encode(p.SetConfig(200, 180, 160, 3, 60, 10), seq=210 + i, key=stranger_key,
                                               link_id=1, timestamp=stamp + i),
        "rx_replayed": lambda i: active_frame,   # the last accepted command again
        "rx_old": lambda i: passive_frame,       # an older recorded command
    }
    sent = dict.fromkeys(attacks, 0)
    radio = os.open(flight.sim.port, os.O_WRONLY | os.O_NOCTTY)
    try:
        # one stranger frame every 0.15 s of the Nano's time (more than the 0.1 s between mac
        # checks, so none is merely throttled), through the whole approach
        i = 0
        while flight.sim.time < profile.end:
            kind = list(attacks)[i % len(attacks)]
            os.write(radio, attacks[kind](i // len(attacks)))
            sent[kind] += 1
            i += 1
            flight.run(0.15)
    finally:
        os.close(radio)
    flight.run(1.1)

    assert min(sent.values()) >= 10
    health = last_health(flight)
    for kind, n in sent.items():
        assert getattr(health, kind) == n, f"{kind}: {getattr(health, kind)} counted of {n} sent"
    assert health.rx_throttled == 0 and health.key_state == p.KeyState.SET
    # the 24 ms mac checks cost the LIDAR no reading (commands are handled after the sensor's poll)
    assert health.invalid_readings == 0 and health.i2c_errors == 0, health
    assert len(flight.messages(p.Ack, p.Nack)) == answered_before, "a stranger's frame was answered"
    # the approach went on: three triggers, then PASSIVE by the third trigger, never by a command
    assert_three_triggers(flight.messages(p.Trigger), profile)
    modes = [(m.mode, m.reason) for m in flight.messages(p.Mode)]
    assert modes[-1] == (p.OpMode.PASSIVE, p.ModeReason.THIRD_TRIGGER)
    assert modes.count((p.OpMode.PASSIVE, p.ModeReason.COMMAND)) == 1  # the ground station's own
    # and the ground station still commands the Nano
    assert flight.command(p.Ping()).cmd_msgid == p.Ping.ID


def test_a_flood_is_throttled_and_the_triggers_still_come(nano_flight):
    profile = Profile().noise(1.0).distance(0, 250).approach(250, 80, speed_cm_s=25, start=1.0).hold(1.0)
    flight = nano_flight(profile=profile)
    stranger = Signer(secrets.token_bytes(32))
    flood = b"".join(stranger.encode(p.SetMode(mode=p.OpMode.PASSIVE), seq=k) for k in range(200))
    radio = os.open(flight.sim.port, os.O_WRONLY | os.O_NOCTTY)
    try:
        while flight.sim.time < profile.end:
            os.write(radio, flood[:21 * 40])  # 40 frames back to back: the UART is full all the time
            flight.run(0.15)
    finally:
        os.close(radio)
    fed = None
    for _ in range(10):   # until the radio's backlog is all in and a HEALTH came after it
        flight.run(1.1)
        fed, before = flight.sim.stats()["link"]["down_fed"], fed
        if fed == before:
            break
    health = last_health(flight)
    assert health.rx_throttled > 5 * health.rx_bad_signature > 0
    # every byte the UART received is in a frame the Nano counted or in rx_garbage: the bytes its
    # receive ring could not keep while a mac check blocked the loop are counted too (uart_avr.c)
    assert 21 * (health.rx_bad_signature + health.rx_throttled) + health.rx_garbage == fed, (health, fed)
    assert_three_triggers(flight.messages(p.Trigger), profile)
    assert health.measure_rate_hz > 150, "the flood took the loop from the LIDAR"
    assert health.invalid_readings == 0, health


def test_pairing_needs_the_jumper_then_the_new_key_works_and_the_old_does_not(simnano_build, tmp_path):
    key_file = tmp_path / "link.key"
    profile = Profile().distance(0, 250)
    with SimNano(profile=profile, fast=True, paused=False, workdir=tmp_path / "a") as sim:
        code = cli.main(["pair", "--port", sim.port, "--key-file", str(key_file)])
    assert code != 0 and not key_file.exists()

    eeprom = tmp_path / "b" / "eeprom.bin"
    with SimNano(profile=profile, fast=True, paused=False, workdir=tmp_path / "b", eeprom=eeprom,
                 pair_jumper=True) as sim:
        assert cli.main(["pair", "--port", sim.port, "--key-file", str(key_file)]) == 0
    key = load_key(key_file)
    assert key != RIG_KEY and (key_file.stat().st_mode & 0o777) == 0o600

    # after a reset without the jumper: the new key commands the Nano, the old one is refused
    from hilrig.nano import Flight

    with Flight(profile=profile, eeprom=eeprom, workdir=tmp_path / "c", link_key=key) as flight:
        flight.run(0.3)
        assert flight.command(p.GetConfig()).cmd_msgid == p.GetConfig.ID
        radio = os.open(flight.sim.port, os.O_WRONLY | os.O_NOCTTY)
        try:
            os.write(radio, Signer(RIG_KEY).encode(p.SetMode(mode=p.OpMode.PASSIVE), seq=99))
        finally:
            os.close(radio)
        flight.run(1.2)
        h = last_health(flight)
        assert h.rx_bad_signature == 1 and h.key_state == p.KeyState.SET
        assert flight.messages(p.Mode)[-1].mode == p.OpMode.ACTIVE

