"""groundstation.protocol: round trips, range errors, sequence numbers, describe, compatibility."""

from __future__ import annotations

import enum
import json
import pathlib
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation import protocol as p
from groundstation.errors import ProtocolError
from groundstation.protocol import codec

ROOT = pathlib.Path(__file__).resolve().parents[2]
SETTINGS = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


def field_strategy(field):
    _name, _type, _code, lo, hi, enum_cls = field
    if enum_cls is None:
        return st.integers(lo, hi)
    if issubclass(enum_cls, enum.IntFlag):
        return st.lists(st.sampled_from(list(enum_cls)), unique=True).map(
            lambda members: enum_cls(sum(int(m) for m in members)))
    return st.sampled_from(list(enum_cls))


def message_strategy(cls):
    return st.builds(cls, **{f[0]: field_strategy(f) for f in cls.FIELDS})


ALL_MESSAGES = st.sampled_from(list(p.MESSAGES.values())).flatmap(message_strategy)


def test_crc_check_value():
    assert p.crc16(b"123456789") == 0x29B1  # the catalogued check value of CRC-16/CCITT-FALSE


def _bitwise_crc16(data, crc=0xFFFF):
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_crc_matches_the_bitwise_definition_with_any_start_value(data, start):
    assert p.crc16(data, start) == _bitwise_crc16(data, start)


def test_every_message_of_the_definition_has_a_class():
    spec = json.loads((ROOT / "protocol" / "messages.json").read_text())
    assert {m["name"]: m["id"] for m in spec["messages"]} == {c.NAME: c.ID for c in p.MESSAGES.values()}
    for m in spec["messages"]:
        cls = p.MESSAGES_BY_NAME[m["name"]]
        assert [f[0] for f in cls.FIELDS] == [f["name"] for f in m["fields"]]
        assert [f[1] for f in cls.FIELDS] == [f["type"] for f in m["fields"]]
    assert p.PROTOCOL_VERSION == spec["version"]


def test_c_header_agrees_with_the_python_module():
    header = (ROOT / "protocol" / "c" / "nl_messages.h").read_text()
    defines = dict(re.findall(r"#define (NL_\w+) +(\w+)", header))
    assert int(defines["NL_PROTOCOL_VERSION"]) == p.PROTOCOL_VERSION
    assert int(defines["NL_LAYOUT_HASH"].rstrip("u"), 16) == p.LAYOUT_HASH
    for cls in p.MESSAGES.values():
        assert int(defines[f"NL_MSG_{cls.NAME}"]) == cls.ID
        assert int(defines[f"NL_{cls.NAME}_LEN"]) == cls.LENGTH
        assert int(defines[f"NL_{cls.NAME}_CRC_EXTRA"]) == cls.CRC_EXTRA
    assert defines["NL_OP_MODE_ACTIVE"] == str(int(p.OpMode.ACTIVE))
    assert defines["NL_TRIGGER_REPEAT"] == str(p.TRIGGER_REPEAT)


def test_every_frame_fits_one_xbee_packet():
    for cls in p.MESSAGES.values():
        assert cls.LENGTH + 7 <= p.MAX_FRAME <= 100
        if cls.DIRECTION == "uplink":
            assert cls.FIELDS[0][0] == "time_ms"


@SETTINGS
@given(message=ALL_MESSAGES, seq=st.integers(0, 255))
def test_round_trip_every_message(message, seq):
    frame = p.encode(message, seq=seq)
    assert len(frame) == type(message).LENGTH + 7
    decoded = p.decode_frame(frame)
    assert decoded == message and decoded.seq == seq and type(decoded) is type(message)
    decoder = p.StreamDecoder()
    assert decoder.feed(frame) == [message]
    assert decoder.stats["frames_ok"] == 1 and decoder.rejected == 0


def test_decoded_enums_are_enum_members():
    m = p.decode_frame(p.encode(p.Mode(time_ms=5, mode=p.OpMode.PASSIVE, reason=p.ModeReason.COMMAND)))
    assert m.mode is p.OpMode.PASSIVE and m.reason is p.ModeReason.COMMAND
    h = p.decode_frame(p.encode(p.Distance(1, 2, 3, 4, p.DistFlag.VALID | p.DistFlag.STALE)))
    assert isinstance(h.flags, p.DistFlag) and h.flags == 3


def test_unknown_enum_value_in_a_valid_frame_decodes_as_int():
    # A peer of the same version cannot send it, but the decoder must not raise on it.
    payload = bytes([0, 0, 0, 0, 9, 0])  # MODE with mode 9
    head = bytes([p.STX, 6, p.PROTOCOL_VERSION, 0, p.Mode.ID]) + payload
    frame = head + codec.frame_crc(head, p.Mode.CRC_EXTRA).to_bytes(2, "little")
    (m,) = p.StreamDecoder().feed(frame)
    assert m.mode == 9 and not isinstance(m.mode, p.OpMode)


@pytest.mark.parametrize("cls", list(p.MESSAGES.values()), ids=lambda c: c.NAME)
def test_out_of_range_values_are_refused_naming_the_field(cls):
    valid = {f[0]: _valid_value(f) for f in cls.FIELDS}
    p.encode(cls(**valid))
    for name, _type, _code, lo, hi, enum_cls in cls.FIELDS:
        for bad in (lo - 1, hi + 1):
            with pytest.raises(ValueError, match=rf"^{cls.NAME}\.{name}: "):
                p.encode(cls(**{**valid, name: bad}))
        with pytest.raises(ValueError, match=rf"^{cls.NAME}\.{name}: expected an integer"):
            p.encode(cls(**{**valid, name: 1.5}))


def _valid_value(field):
    _name, _type, _code, lo, hi, enum_cls = field
    if enum_cls is not None:
        return min(m.value for m in enum_cls)
    return lo


def test_invalid_enum_values_are_refused():
    with pytest.raises(ValueError, match=r"^SET_MODE\.mode: 3 is not a valid OpMode value"):
        p.encode(p.SetMode(mode=3))
    with pytest.raises(ValueError, match=r"^SET_MODE\.mode: 0 "):
        p.encode(p.SetMode(mode=0))
    with pytest.raises(ValueError, match=r"^DISTANCE\.flags: 0x10 has bits outside DistFlag"):
        p.encode(p.Distance(0, 0, 0, 0, 0x10))


def test_bad_seq_and_non_messages_are_refused():
    for seq in (-1, 256, True, 1.0):
        with pytest.raises(ValueError, match=r"^seq: "):
            p.encode(p.Ping(), seq=seq)
    with pytest.raises(ValueError, match=r"^message: "):
        p.encode("PING")
    with pytest.raises(ValueError, match=r"^first_seq: "):
        p.Encoder(first_seq=300)


def test_encoder_numbers_frames_and_wraps():
    enc = p.Encoder(first_seq=254)
    frames = [enc.encode(p.Ping()) for _ in range(3)]
    assert [f[3] for f in frames] == [254, 255, 0]
    decoder = p.StreamDecoder()
    assert [m.seq for m in decoder.feed(b"".join(frames))] == [254, 255, 0]
    assert decoder.stats["lost"] == 0


def test_seq_is_not_part_of_equality():
    assert p.Ping(seq=1) == p.Ping(seq=2)
    assert p.Trigger(1, 1, 150, 149, seq=3) != p.Trigger(1, 2, 150, 149, seq=3)


def test_describe_is_one_readable_line():
    line = p.describe(p.Health(1000, 2, 0, 5, 98, 0, 1, p.OpMode.ACTIVE, p.DistFlag.VALID | p.DistFlag.STALE,
                               7, 1, 2, 3, 4, 6, p.KeyState.SET, 5, 0, seq=4))
    assert line == ("HEALTH seq=4 time_ms=1000 i2c_errors=2 sensor_resets=0 invalid_readings=5 measure_rate_hz=98 "
                    "tx_dropped=0 rx_rejected=1 mode=ACTIVE flags=VALID|STALE rx_garbage=7 rx_unsigned=1 "
                    "rx_bad_signature=2 rx_replayed=3 rx_old=4 rx_throttled=6 key_state=SET stamp_floor_lo=5 stamp_floor_hi=0")
    assert p.describe(p.Ack(5, p.SetMode.ID, 9)) == "ACK seq=0 time_ms=5 cmd_msgid=SET_MODE cmd_seq=9"
    assert p.describe(p.Distance(5, 0, 0, 0, 0)).endswith("flags=0")
    assert "\n" not in p.describe(p.Ping())


def test_decode_frame_says_why():
    frame = p.encode(p.Ping())
    with pytest.raises(ProtocolError, match="crc_errors"):
        p.decode_frame(frame[:-1] + bytes([frame[-1] ^ 1]))
    with pytest.raises(ProtocolError, match="truncated"):
        p.decode_frame(frame[:-1])
    with pytest.raises(ProtocolError, match="bytes outside a frame"):
        p.decode_frame(frame + b"x")


def test_boot_of_another_layout_is_reported_to_the_user():
    good = p.Boot(1, 1, 0, 0, p.PROTOCOL_VERSION, p.LAYOUT_HASH, p.ResetCause.POWER_ON)
    decoder = p.StreamDecoder()
    decoder.feed(p.encode(good))
    assert decoder.compatibility_problem is None and decoder.peer_boot == good
    other = p.Boot(1, 1, 0, 0, p.PROTOCOL_VERSION, p.LAYOUT_HASH ^ 0x0101, p.ResetCause.POWER_ON)
    decoder.feed(p.encode(other, seq=0))
    assert "layout" in decoder.compatibility_problem and "flash" in decoder.compatibility_problem


def test_frames_of_another_version_are_counted_and_reported():
    head = bytes([p.STX, 1, 1, 0, 64, 1])  # a version 1 frame (before signing)
    frame = head + codec.frame_crc(head, 0x33).to_bytes(2, "little")
    decoder = p.StreamDecoder()
    assert decoder.feed(frame + p.encode(p.Ping(), seq=1)) == [p.Ping()]
    assert decoder.peer_version == 1 and decoder.stats["version_mismatch"] == 1
    assert "version 1" in decoder.compatibility_problem


def test_feed_refuses_non_bytes_loudly():
    with pytest.raises(TypeError):
        p.StreamDecoder().feed("text")


def test_worked_example_of_the_spec_is_right():
    spec = (ROOT / "protocol" / "SPEC.md").read_text()
    frame = p.encode(p.Trigger(time_ms=16020, index=2, threshold_cm=135, measured_cm=134), seq=7)
    assert frame.hex(" ") == "a5 09 02 07 03 94 3e 00 00 02 87 00 86 00 e8 f6"
    assert "a5 09 02 07 03 | 94 3e 00 00 | 02 | 87 00 | 86 00 | e8 f6" in spec
    assert p.crc16(frame[1:-2]) == 0x296B and "0x296B" in spec
    assert "**0xF6E8**" in spec
    text = "TRIGGER u32 time_ms u8 index u16 threshold_cm u16 measured_cm "
    assert p.crc16(text.encode()) == 0x66A9 and f'"{text}"' in spec
    assert p.Trigger.CRC_EXTRA == 0x66 ^ 0xA9 == 207
    assert f"0x{p.LAYOUT_HASH:04X}" in spec
