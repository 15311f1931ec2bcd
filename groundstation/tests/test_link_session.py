"""The pure session: bytes in, messages out, fed byte by byte with made-up arrival times."""

import pytest

from groundstation.errors import LinkError
from groundstation.link import Session
from groundstation.protocol import (LAYOUT_HASH, PROTOCOL_VERSION, Boot, Config, Distance, DistFlag, Encoder,
                                    ResetCause, Trigger, TRIGGER_REPEAT)


def boot(time_ms=0, **kw):
    return Boot(time_ms=time_ms, fw_major=1, fw_minor=0, fw_patch=0,
                protocol_version=kw.get("version", PROTOCOL_VERSION), layout_hash=LAYOUT_HASH,
                reset_cause=kw.get("cause", ResetCause.POWER_ON))


def trigger(index, time_ms):
    cm = (150, 135, 120)[index - 1]
    return Trigger(time_ms=time_ms, index=index, threshold_cm=cm, measured_cm=cm)


def dist(time_ms, cm=200):
    return Distance(time_ms=time_ms, distance_cm=cm, raw_cm=cm, signal=90, flags=DistFlag.VALID)


def feed_bytewise(session, data, arrival):
    out = []
    for i in range(len(data)):
        out += session.feed(data[i:i + 1], arrival)
    return out


def test_each_message_comes_out_exactly_once_with_garbage_before_inside_and_after():
    enc = Encoder()
    s = Session()
    a, b = enc.encode(dist(10)), enc.encode(dist(20, 190))
    broken = bytearray(enc.encode(dist(15)))
    broken[6] ^= 0xFF
    stream = b"\x00garbage\xa5" + a + bytes(broken) + b"\xa5\x01" + b + b"tail"
    got = feed_bytewise(s, stream, 5.0)
    assert [r.message.time_ms for r in got] == [10, 20]
    assert s.stats["frames_ok"] == 2 and s.stats["crc_errors"] >= 1
    assert s.stats["bytes_in"] == len(stream)


def test_trigger_copies_are_dropped_and_a_boot_starts_again():
    enc = Encoder()
    s = Session()
    out = s.feed(enc.encode(boot()), 1.0)
    for _ in range(TRIGGER_REPEAT):
        out += feed_bytewise(s, enc.encode(trigger(1, 3000)), 4.0)
    out += s.feed(enc.encode(trigger(1, 9000)), 10.0)         # the same index later: a new one
    out += s.feed(enc.encode(boot(cause=ResetCause.WATCHDOG)), 11.0)
    out += s.feed(enc.encode(trigger(1, 3000)), 14.0)          # same key after a reboot: new
    assert [type(r.message).__name__ for r in out] == ["Boot", "Trigger", "Trigger", "Boot", "Trigger"]
    assert s.stats["trigger_copies"] == TRIGGER_REPEAT - 1
    assert s.last_boot.reset_cause == ResetCause.WATCHDOG


def test_sequence_gaps_are_counted_as_lost():
    enc = Encoder()
    s = Session()
    frames = [enc.encode(dist(10 * k)) for k in range(6)]
    for k in (0, 1, 4, 5):                     # frames 2 and 3 never arrive
        s.feed(frames[k], 1.0 + k)
    assert s.stats["lost"] == 2


def test_each_message_carries_the_local_time_of_its_nano_time():
    enc = Encoder()
    s = Session()
    with pytest.raises(LinkError, match="clock is unknown"):
        s.nano_to_local(0)
    first = s.feed(enc.encode(boot(0)), 100.004)[0]            # 4 ms on the way
    late = s.feed(enc.encode(dist(500)), 100.530)[0]           # 30 ms on the way
    trig = s.feed(enc.encode(trigger(1, 1000)), 101.010)[0]    # 10 ms on the way
    assert first.local_time == pytest.approx(100.004)
    assert late.local_time == pytest.approx(100.504)           # the smallest delay anchors the estimate
    assert trig.local_time == pytest.approx(101.004) and trig.arrival == 101.010
    assert s.nano_to_local(2000) == pytest.approx(102.004)


def test_a_reboot_forgets_the_old_clock():
    enc = Encoder()
    s = Session()
    s.feed(enc.encode(dist(50_000)), 10.0)
    s.feed(enc.encode(boot(0)), 20.0)
    assert s.nano_to_local(1000) == pytest.approx(21.0)


def test_the_last_config_is_kept():
    enc = Encoder()
    s = Session()
    cfg = Config(time_ms=5, threshold1_cm=200, threshold2_cm=185, threshold3_cm=170, hysteresis_cm=5, safety_cm=60,
                 distance_rate_hz=10)
    (item,) = feed_bytewise(s, enc.encode(cfg), 1.0)
    assert item.message == cfg and s.last_config == cfg


def test_a_nano_of_another_protocol_is_named():
    enc = Encoder()
    s = Session()
    s.feed(enc.encode(boot(version=PROTOCOL_VERSION + 1)), 1.0)
    assert s.problem and "firmware" in s.problem
