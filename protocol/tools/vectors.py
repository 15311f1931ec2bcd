#!/usr/bin/env python3
"""Emit the golden vectors protocol/vectors/*.json with the Python encoder (groundstation.protocol).

One implementation writes them; the C tests (protocol/tests/test_nanolink.cpp) and the Python
tests (groundstation/tests/test_protocol_vectors.py) both check them byte for byte.

- frames.json: one valid frame per message and edge case (every field at its minimum, at its
  maximum, zero where zero is valid, a typical value), with the decoded fields.
- signed.json: signed downlink frames (SPEC.md section 11) with the key, link id and timestamp
  that made them and the mac; the firmware's host tests check the mac with their own SHA-256.
- streams.json: byte streams with garbage, corruption, truncation, foreign versions,
  duplicates and sequence gaps, each with the expected decoder result: the decoded messages in
  order, every counter, and the bytes still held (an unfinished candidate frame).

The expected results below are written from the rules of SPEC.md "Receiver behaviour", not
taken from a decoder, so the vectors test the Python decoder as much as the C one.

Usage: vectors.py [--out DIR] [--check]
"""

from __future__ import annotations

import argparse
import enum
import json
import pathlib
import struct
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "groundstation" / "src"))

from groundstation import protocol as p  # noqa: E402
from groundstation.protocol import codec  # noqa: E402

OUT = ROOT / "protocol" / "vectors"

STATS = codec.STAT_NAMES


def fields_of(message) -> dict:
    return {name: int(getattr(message, name)) for name, *_ in type(message).FIELDS}


def message_json(message) -> dict:
    return {"message": message.NAME, "seq": message.seq, "fields": fields_of(message)}


def enum_values(enum_cls):
    return sorted(m.value for m in enum_cls)


def edge_values(field, which):
    name, _type, _code, lo, hi, enum_cls = field
    if enum_cls is not None:
        values = enum_values(enum_cls)
        if issubclass(enum_cls, enum.IntFlag):
            return {"min": 0, "max": sum(values), "zero": 0}[which]
        return {"min": values[0], "max": values[-1], "zero": 0 if 0 in values else values[0]}[which]
    return {"min": lo, "max": hi, "zero": 0 if lo <= 0 <= hi else lo}[which]


TYPICAL = {
    "BOOT": p.Boot(time_ms=412, fw_major=1, fw_minor=2, fw_patch=3, protocol_version=p.PROTOCOL_VERSION,
                   layout_hash=p.LAYOUT_HASH, reset_cause=p.ResetCause.POWER_ON | p.ResetCause.BROWN_OUT),
    "DISTANCE": p.Distance(time_ms=15_230, distance_cm=153, raw_cm=155, signal=96, flags=p.DistFlag.VALID),
    "TRIGGER": p.Trigger(time_ms=16_020, index=2, threshold_cm=135, measured_cm=134),
    "MODE": p.Mode(time_ms=16_400, mode=p.OpMode.PASSIVE, reason=p.ModeReason.THIRD_TRIGGER),
    "HEALTH": p.Health(time_ms=60_000, i2c_errors=2, sensor_resets=1, invalid_readings=17, measure_rate_hz=98,
                       tx_dropped=0, rx_rejected=3, mode=p.OpMode.ACTIVE, flags=p.DistFlag.VALID, rx_garbage=41,
                       rx_unsigned=5, rx_bad_signature=4, rx_replayed=2, rx_old=1, rx_throttled=6, key_state=p.KeyState.SET,
                       stamp_floor_lo=0x89ABCDEF, stamp_floor_hi=0x0123),
    "SAFETY": p.Safety(time_ms=17_000, distance_cm=42, safety_cm=50),
    "ACK": p.Ack(time_ms=900, cmd_msgid=p.SetMode.ID, cmd_seq=12),
    "NACK": p.Nack(time_ms=901, cmd_msgid=p.SetConfig.ID, cmd_seq=13, reason=p.NackReason.BAD_VALUE),
    "CONFIG": p.Config(time_ms=902, threshold1_cm=150, threshold2_cm=135, threshold3_cm=120, hysteresis_cm=3,
                       safety_cm=50, distance_rate_hz=10),
    "SET_MODE": p.SetMode(mode=p.OpMode.ACTIVE),
    "SET_CONFIG": p.SetConfig(threshold1_cm=150, threshold2_cm=135, threshold3_cm=120, hysteresis_cm=3,
                              safety_cm=50, distance_rate_hz=10),
    "GET_CONFIG": p.GetConfig(),
    "PING": p.Ping(),
    "SET_KEY": p.SetKey(key_0=0x03020100, key_1=0x07060504, key_2=0x0B0A0908, key_3=0x0F0E0D0C,
                        key_4=0x13121110, key_5=0x17161514, key_6=0x1B1A1918, key_7=0x1F1E1D1C),
}

# The key of the signed vectors (not a key anyone uses) and of the RFC 4231-style checks.
VECTOR_KEY = bytes.fromhex("6e616e6f6c696e6b2d746573742d6b65792d6e6f742d666f722d666c69676874")
assert len(VECTOR_KEY) == p.KEY_BYTES


def frame_vectors() -> list[dict]:
    vectors = []
    for cls in p.MESSAGES.values():
        cases = [("typical", TYPICAL[cls.NAME], 7)]
        for which, seq in (("min", 0), ("max", 255), ("zero", 0)):
            if not cls.FIELDS and which != "min":
                continue
            cases.append((which, cls(**{f[0]: edge_values(f, which) for f in cls.FIELDS}), seq))
        seen = set()
        for which, message, seq in cases:
            frame = p.encode(message, seq=seq)
            if frame in seen:  # "zero" equals "min" for most messages: keep one
                continue
            seen.add(frame)
            vectors.append({
                "name": f"{cls.NAME.lower()}_{which}",
                "message": cls.NAME,
                "msgid": cls.ID,
                "seq": seq,
                "fields": fields_of(message),
                "frame": frame.hex(),
            })
    return vectors


def signed_vectors() -> list[dict]:
    """Every downlink message signed, plus timestamp and link id edges."""
    cases = []
    for cls in p.MESSAGES.values():
        if cls.DIRECTION == "downlink":
            cases.append((f"{cls.NAME.lower()}_signed", TYPICAL[cls.NAME], 9, 1, 0x0002_3B4C_5D6E))
    cases += [
        ("set_mode_stamp_zero", TYPICAL["SET_MODE"], 0, 0, 0),
        ("set_mode_stamp_max", TYPICAL["SET_MODE"], 255, 255, codec.STAMP_MAX),
        ("ping_stamp_carries", p.Ping(), 1, 7, 0x00FF_FFFF_FFFF),
    ]
    out = []
    for name, message, seq, link_id, stamp in cases:
        frame = p.encode(message, seq=seq, key=VECTOR_KEY, link_id=link_id, timestamp=stamp)
        mac_at = len(frame) - 2 - codec.MAC_LEN
        out.append({
            "name": name,
            "message": message.NAME,
            "msgid": message.ID,
            "seq": seq,
            "fields": fields_of(message),
            "link_id": link_id,
            "timestamp": stamp,
            "signed_bytes": frame[1:mac_at].hex(),
            "mac": frame[mac_at:mac_at + codec.MAC_LEN].hex(),
            "frame": frame.hex(),
        })
    return out


# ---------------------------------------------------------------------------------------------
# Streams


def enc(message, seq):
    return p.encode(message, seq=seq)


def with_seq(message, seq):
    return type(message)(**fields_of(message), seq=seq)


def raw_frame(length: int, version: int, seq: int, msgid: int, payload: bytes, crc_extra: int, *, crc_xor: int = 0):
    """A frame built by hand (for foreign versions, wrong lengths, unknown ids)."""
    head = bytes((p.STX, length, version, seq, msgid)) + payload
    return head + struct.pack("<H", codec.frame_crc(head, crc_extra) ^ crc_xor)


def stats(**counts) -> dict:
    out = dict.fromkeys(STATS, 0)
    for key, value in counts.items():
        assert key in out, key
        out[key] = value
    return out


def flip(frame: bytes, index: int, bit: int = 0) -> bytes:
    b = bytearray(frame)
    b[index] ^= 1 << bit
    return bytes(b)


def assert_no_stx(*chunks):
    for chunk in chunks:
        assert p.STX not in chunk[1:], f"vector design: {chunk.hex()} holds a second STX"


def stream_vectors() -> list[dict]:
    T = TYPICAL
    trig = T["TRIGGER"]
    dist = T["DISTANCE"]
    v = []

    def add(name, doc, chunks, messages, pending=0, peer_version=None, **counts):
        stream = b"".join(chunks)
        v.append({
            "name": name,
            "doc": doc,
            "stream": stream.hex(),
            "expect": {
                "messages": [message_json(m) for m in messages],
                "stats": stats(**counts),
                "pending_bytes": pending,
                "peer_version": peer_version,
            },
        })

    a = enc(dist, 10)
    b = enc(trig, 11)
    c = enc(T["MODE"], 12)
    assert_no_stx(a, b, c)
    add("empty", "No bytes at all.", [], [])
    add("two_frames", "Two valid frames back to back.", [a, b],
        [with_seq(dist, 10), with_seq(trig, 11)], frames_ok=2)
    add("lost_free_wrap", "SEQ 254, 255, 0: the wrap is not a loss.",
        [enc(dist, 254), enc(dist, 255), enc(dist, 0)],
        [with_seq(dist, 254), with_seq(dist, 255), with_seq(dist, 0)], frames_ok=3)
    add("seq_gap", "SEQ 10, 11, then 15: three frames lost.", [a, b, enc(T["MODE"], 15)],
        [with_seq(dist, 10), with_seq(trig, 11), with_seq(T["MODE"], 15)], frames_ok=3, lost=3)
    add("seq_gap_across_wrap", "SEQ 250 then 2: seven frames lost (251..255, 0, 1).",
        [enc(dist, 250), enc(dist, 2)], [with_seq(dist, 250), with_seq(dist, 2)], frames_ok=2, lost=7)
    add("boot_restarts_numbering", "SEQ 40, 41, then BOOT with SEQ 0 (the Nano reset), then 1: nothing lost.",
        [enc(dist, 40), enc(dist, 41), enc(T["BOOT"], 0), enc(dist, 1)],
        [with_seq(dist, 40), with_seq(dist, 41), with_seq(T["BOOT"], 0), with_seq(dist, 1)], frames_ok=4)
    add("duplicated_frame", "The radio repeats a frame (same SEQ, same bytes): delivered once.",
        [a, a, b], [with_seq(dist, 10), with_seq(trig, 11)], frames_ok=2, duplicates=1)
    same_seq_other = enc(p.Distance(time_ms=15_240, distance_cm=152, raw_cm=151, signal=96, flags=1), 10)
    add("same_seq_other_content", "Same SEQ but other bytes is not a duplicate (a 256-frame gap, or a peer reset).",
        [a, same_seq_other], [with_seq(dist, 10), p.decode_frame(same_seq_other)], frames_ok=2, lost=255)
    add("trigger_repeat", "TRIGGER sent TRIGGER_REPEAT times with the same fields and new SEQ: all three are "
        "valid frames (the link keeps the first of each (index, time_ms)).",
        [enc(trig, 20), enc(trig, 21), enc(trig, 22)],
        [with_seq(trig, 20), with_seq(trig, 21), with_seq(trig, 22)], frames_ok=3)

    garbage = b"hello\x00\xff\x13\x37"
    assert p.STX not in garbage
    add("garbage_before", "Bytes without STX before a frame are skipped.", [garbage, a],
        [with_seq(dist, 10)], frames_ok=1, garbage_bytes=len(garbage))
    add("garbage_between", "Garbage between two frames.", [a, garbage, b],
        [with_seq(dist, 10), with_seq(trig, 11)], frames_ok=2, garbage_bytes=len(garbage))
    add("garbage_after", "Garbage after the last frame.", [a, garbage], [with_seq(dist, 10)],
        frames_ok=1, garbage_bytes=len(garbage))
    add("only_garbage", "No STX at all.", [bytes(range(0, 0xA5)), bytes(range(0xA6, 0x100))], [],
        garbage_bytes=255)
    add("stx_then_oversize_len", "A stray STX followed by LEN 0xFF (> 57): rejected at once, the next frame "
        "decodes.", [b"\xa5\xff", a], [with_seq(dist, 10)], frames_ok=1, bad_length=1, garbage_bytes=2)
    add("oversize_len_58", "LEN 58 (one more than the 57 a 64-byte frame allows).",
        [b"\xa5\x3a\x01\x00\x02", a], [with_seq(dist, 10)], frames_ok=1, bad_length=1, garbage_bytes=5)
    wrong_len = raw_frame(p.Trigger.LENGTH + 1, p.PROTOCOL_VERSION, 11, p.Trigger.ID, p.encode_payload(trig) + b"\x00", p.Trigger.CRC_EXTRA)
    add("wrong_len_for_msgid", "TRIGGER with LEN 10 instead of 9 (with a CRC right for those bytes): rejected as "
        "bad_length as soon as MSGID is read.", [wrong_len, b], [with_seq(trig, 11)], frames_ok=1, bad_length=1,
        garbage_bytes=len(wrong_len))
    unknown = raw_frame(0, p.PROTOCOL_VERSION, 5, 0x20, b"", 0)
    assert_no_stx(unknown)
    add("unknown_msgid", "MSGID 0x20 is not a message: rejected when MSGID is read; the next frame decodes.",
        [unknown, a], [with_seq(dist, 10)], frames_ok=1, unknown_msgid=1, garbage_bytes=len(unknown))

    bad = flip(a, 7)
    assert_no_stx(bad)
    add("bad_crc_payload_bit", "One bit of the payload flipped: CRC error; the next frame decodes.", [bad, b],
        [with_seq(trig, 11)], frames_ok=1, crc_errors=1, garbage_bytes=len(bad))
    bad_crc_byte = flip(a, len(a) - 1, 7)
    assert_no_stx(bad_crc_byte)
    add("bad_crc_in_crc", "The last CRC byte corrupted.", [bad_crc_byte, b], [with_seq(trig, 11)], frames_ok=1,
        crc_errors=1, garbage_bytes=len(bad_crc_byte))
    bad_seq = flip(b, 3, 2)
    add("bad_crc_seq_bit", "A bit of SEQ flipped: the CRC covers the header too.", [a, bad_seq, c],
        [with_seq(dist, 10), with_seq(T["MODE"], 12)], frames_ok=2, crc_errors=1, lost=1, garbage_bytes=len(bad_seq))

    # Truncation: the candidate waits for its LEN + 7 bytes, which run into the next frame; the
    # CRC fails, and the rescan from the byte after the rejected STX finds the next frame's STX.
    cut = a[:8]
    add("truncated_then_frame", "A DISTANCE cut after 8 of its 17 bytes, then a TRIGGER: the cut frame's CRC "
        "fails once its 17 bytes are in (9 of them from the TRIGGER), and the TRIGGER is found again.",
        [cut, b], [with_seq(trig, 11)], frames_ok=1, crc_errors=1, garbage_bytes=len(cut))
    add("truncated_at_end", "A frame, then the first 8 bytes of another: those are held, undecided.",
        [b, cut], [with_seq(trig, 11)], pending=len(cut), frames_ok=1)
    add("lone_stx_at_end", "A valid frame then one STX: held.", [a, b"\xa5"], [with_seq(dist, 10)], pending=1,
        frames_ok=1)
    dropped = a[:9] + a[10:]
    add("byte_dropped_inside", "One byte dropped inside a DISTANCE: its candidate borrows the next frame's STX, "
        "fails the CRC, and the next frame still decodes.", [dropped, b], [with_seq(trig, 11)], frames_ok=1,
        crc_errors=1, garbage_bytes=len(dropped))
    inserted = a[:9] + b"\x42\x43" + a[9:]
    add("garbage_inside_frame", "Two bytes inserted inside a DISTANCE: CRC error over the first 17 bytes; the "
        "rest of it is skipped as garbage; the next frame decodes.", [inserted, b], [with_seq(trig, 11)],
        frames_ok=1, crc_errors=1, garbage_bytes=len(inserted))
    h6 = enc(T["HEALTH"], 9)[:6]
    ping, getc = enc(p.Ping(), 10), enc(p.SetMode(mode=p.OpMode.ACTIVE), 11)
    a13 = enc(dist, 13)
    assert_no_stx(h6, ping, getc, a13)
    health_len = p.Health.LENGTH + 7
    add("frames_inside_truncated_candidate", f"A HEALTH cut after 6 bytes (its candidate waits for {health_len}), "
        "then a PING, a SET_MODE, a MODE and a DISTANCE: the first three lie wholly inside those bytes; after the "
        "CRC of the HEALTH candidate fails, the rescan delivers all four.", [h6, ping, getc, c, a13],
        [p.Ping(seq=10), p.SetMode(mode=p.OpMode.ACTIVE, seq=11), with_seq(T["MODE"], 12), with_seq(dist, 13)], frames_ok=4,
        crc_errors=1, garbage_bytes=6)

    # Signed downlink (SPEC.md 11): LEN = the message's length + 13 is a valid frame of a downlink
    # message (the decoder delivers it; the mac is the receiver's business), bad_length on uplink.
    signed_mode = p.encode(T["SET_MODE"], seq=30, key=VECTOR_KEY, link_id=1, timestamp=1_000_000)
    signed_ping = p.encode(p.Ping(), seq=31, key=VECTOR_KEY, link_id=1, timestamp=1_000_001)
    assert_no_stx(signed_mode, signed_ping)
    add("signed_downlink", "A signed SET_MODE then a signed PING: both delivered (the decoder does not check "
        "the mac).", [signed_mode, signed_ping], [with_seq(T["SET_MODE"], 30), p.Ping(seq=31)], frames_ok=2)
    add("signed_and_unsigned_downlink", "A signed PING then an unsigned one: both are valid frames.",
        [signed_ping, enc(p.Ping(), 32)], [p.Ping(seq=31), p.Ping(seq=32)], frames_ok=2)
    uplink_signed_len = raw_frame(p.Trigger.LENGTH + 13, p.PROTOCOL_VERSION, 11, p.Trigger.ID,
                                  p.encode_payload(trig) + bytes(13), p.Trigger.CRC_EXTRA)
    assert_no_stx(uplink_signed_len)
    add("signed_length_on_uplink", "A TRIGGER with LEN 9 + 13: uplink messages carry no signature, bad_length.",
        [uplink_signed_len, b], [with_seq(trig, 11)], frames_ok=1, bad_length=1, garbage_bytes=len(uplink_signed_len))
    bad_mac = flip(signed_ping, len(signed_ping) - 4)
    assert_no_stx(bad_mac)
    add("signed_crc_covers_the_signature", "A bit of the mac flipped in transit: a CRC error like any other.",
        [bad_mac, a], [with_seq(dist, 10)], frames_ok=1, crc_errors=1, garbage_bytes=len(bad_mac))

    # Protocol versions: VER != 1 is rejected at once (version_mismatch). The Python decoder also
    # sets peer_version when the frame's CRC fits some crc_extra (a real frame, not noise); the C
    # decoder has no peer_version.
    old = p.PROTOCOL_VERSION - 1
    v2 = raw_frame(9, old, 3, 3, p.encode_payload(trig), 0x5C)
    assert_no_stx(v2)
    add("other_version", f"A frame of protocol version {old} (its CRC fits a crc_extra): version_mismatch, "
        f"peer_version {old}; the version {p.PROTOCOL_VERSION} frame after it decodes.", [v2, a],
        [with_seq(dist, 10)], peer_version=old, frames_ok=1, version_mismatch=1, garbage_bytes=len(v2))
    crc = codec.crc16(v2[1:-2])
    received = struct.unpack("<H", v2[-2:])[0]
    noisy = None
    for delta in range(1, 256):
        if not codec._crc_fits_some_extra(crc, received ^ delta):
            noisy = v2[:-2] + struct.pack("<H", received ^ delta)
            break
    assert_no_stx(noisy)
    add("other_version_noise", f"VER {old} but a CRC no crc_extra explains: noise after a stray STX; still a "
        "version_mismatch, but no peer_version.", [noisy, a], [with_seq(dist, 10)], frames_ok=1, version_mismatch=1,
        garbage_bytes=len(noisy))
    add("other_version_then_short_frame", f"A version {old} frame cut after its VER byte, then a PING: the PING is "
        "delivered as soon as its last byte is in (the foreign candidate is rejected at its VER byte, not after "
        "LEN + 7 bytes); the cut frame gives no peer_version.", [v2[:3], ping],
        [p.Ping(seq=10)], frames_ok=1, version_mismatch=1, garbage_bytes=3)
    v0 = raw_frame(0, 0, 0, 9, b"", 0x11)
    assert_no_stx(v0, wrong_len)
    add("version_zero_then_ours", f"A version 0 PING-sized frame, then two version {p.PROTOCOL_VERSION} frames.", [v0, a, b],
        [with_seq(dist, 10), with_seq(trig, 11)], peer_version=0, frames_ok=2, version_mismatch=1,
        garbage_bytes=len(v0))

    # STX inside payloads and CRCs: valid frames are not disturbed; a corrupted one is rescanned.
    stx_rich = None
    for t in range(0, 100_000):
        cand = p.Distance(time_ms=0xA5A50000 | t, distance_cm=0xA5, raw_cm=0xA5, signal=0xA5, flags=5)
        frame = enc(cand, 0xA5)
        if frame[-2] == 0xA5 or frame[-1] == 0xA5:
            stx_rich = cand
            break
    f_rich = enc(stx_rich, 0xA5)
    add("stx_inside_valid_frame", "A valid frame whose SEQ, payload and CRC hold 0xA5 bytes.", [f_rich, b],
        [with_seq(stx_rich, 0xA5), with_seq(trig, 11)], frames_ok=2, lost=0xFF & (11 - 0xA5 - 1))
    hidden = p.Distance(time_ms=0x00FFA500, distance_cm=153, raw_cm=155, signal=96, flags=1)
    f_hidden = flip(enc(hidden, 10), 9)
    assert f_hidden.count(p.STX) == 2 and f_hidden[6:8] == b"\xa5\xff"
    add("stx_inside_corrupted_frame", "A corrupted DISTANCE whose time_ms holds the bytes a5 ff: after its CRC error "
        "the rescan tries that 0xA5 as a frame start (LEN 0xFF: bad_length) before the next frame decodes.",
        [f_hidden, b], [with_seq(trig, 11)], frames_ok=1, crc_errors=1, bad_length=1, garbage_bytes=len(f_hidden))
    return v


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    parser.add_argument("--check", action="store_true", help="fail when the checked-in vectors differ")
    args = parser.parse_args(argv)
    files = {
        "frames.json": {"protocol_version": p.PROTOCOL_VERSION, "layout_hash": p.LAYOUT_HASH,
                        "doc": "One valid frame per message and edge case; frame is hex.",
                        "vectors": frame_vectors()},
        "signed.json": {"protocol_version": p.PROTOCOL_VERSION, "layout_hash": p.LAYOUT_HASH,
                        "doc": "Signed downlink frames (SPEC.md 11): key, link_id, timestamp, the bytes the mac "
                               "covers (signed_bytes, LEN up to the mac), the 6-byte mac, the whole frame; hex.",
                        "key": VECTOR_KEY.hex(),
                        "vectors": signed_vectors()},
        "streams.json": {"protocol_version": p.PROTOCOL_VERSION, "layout_hash": p.LAYOUT_HASH,
                         "doc": "Byte streams (hex) and the expected decoder result: messages in order, every "
                                "counter, bytes still held.",
                         "vectors": stream_vectors()},
    }
    stale = []
    for name, content in files.items():
        text = json.dumps(content, indent=1) + "\n"
        path = args.out / name
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(name)
            continue
        args.out.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    for name in stale:
        print(f"vectors.py: protocol/vectors/{name} is out of date: run make -C protocol vectors", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
