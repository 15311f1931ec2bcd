"""The golden vectors of protocol/vectors/ (also run by the C tests, byte for byte)."""

from __future__ import annotations

import json
import pathlib
import random

import pytest

from groundstation import protocol as p

VECTORS = pathlib.Path(__file__).resolve().parents[2] / "protocol" / "vectors"
FRAMES = json.loads((VECTORS / "frames.json").read_text())
STREAMS = json.loads((VECTORS / "streams.json").read_text())


def as_json(message):
    return {"message": message.NAME, "seq": message.seq,
            "fields": {f[0]: int(getattr(message, f[0])) for f in message.FIELDS}}


def result(decoder, messages):
    return {"messages": [as_json(m) for m in messages], "stats": decoder.stats,
            "pending_bytes": decoder.pending, "peer_version": decoder.peer_version}


def test_vectors_are_of_this_protocol():
    for doc in (FRAMES, STREAMS):
        assert doc["protocol_version"] == p.PROTOCOL_VERSION
        assert doc["layout_hash"] == p.LAYOUT_HASH


def test_every_message_and_edge_has_a_vector():
    names = {v["name"] for v in FRAMES["vectors"]}
    for cls in p.MESSAGES.values():
        assert f"{cls.NAME.lower()}_typical" in names
        assert f"{cls.NAME.lower()}_min" in names
        if cls.FIELDS:
            assert f"{cls.NAME.lower()}_max" in names


def test_vector_set_covers_the_invalid_cases():
    names = {v["name"] for v in STREAMS["vectors"]}
    for needed in ("bad_crc_payload_bit", "truncated_then_frame", "truncated_at_end", "garbage_before",
                   "garbage_between", "garbage_inside_frame", "unknown_msgid", "other_version", "oversize_len_58",
                   "duplicated_frame", "seq_gap", "wrong_len_for_msgid"):
        assert needed in names


@pytest.mark.parametrize("vector", FRAMES["vectors"], ids=lambda v: v["name"])
def test_frame_vector(vector):
    cls = p.MESSAGES_BY_NAME[vector["message"]]
    message = cls(**vector["fields"])
    assert p.encode(message, seq=vector["seq"]).hex() == vector["frame"]
    decoded = p.decode_frame(bytes.fromhex(vector["frame"]))
    assert as_json(decoded) == {"message": vector["message"], "seq": vector["seq"], "fields": vector["fields"]}


@pytest.mark.parametrize("vector", STREAMS["vectors"], ids=lambda v: v["name"])
def test_stream_vector_whole_byte_by_byte_and_in_random_chunks(vector):
    stream = bytes.fromhex(vector["stream"])
    decoder = p.StreamDecoder()
    assert result(decoder, decoder.feed(stream)) == vector["expect"]

    decoder, got = p.StreamDecoder(), []
    for i in range(len(stream)):
        got += decoder.feed(stream[i:i + 1])
    assert result(decoder, got) == vector["expect"]

    rng = random.Random(vector["name"])
    for _ in range(5):
        decoder, got, i = p.StreamDecoder(), [], 0
        while i < len(stream):
            n = rng.randint(1, 20)
            got += decoder.feed(stream[i:i + n])
            i += n
        assert result(decoder, got) == vector["expect"]


SIGNED = json.loads((VECTORS / "signed.json").read_text())


def test_signed_vectors_are_of_this_protocol_and_cover_every_downlink_message():
    assert SIGNED["protocol_version"] == p.PROTOCOL_VERSION and SIGNED["layout_hash"] == p.LAYOUT_HASH
    names = {v["name"] for v in SIGNED["vectors"]}
    for cls in p.MESSAGES.values():
        assert (f"{cls.NAME.lower()}_signed" in names) == (cls.DIRECTION == "downlink")


@pytest.mark.parametrize("vector", SIGNED["vectors"], ids=lambda v: v["name"])
def test_signed_vector(vector):
    key = bytes.fromhex(SIGNED["key"])
    cls = p.MESSAGES_BY_NAME[vector["message"]]
    frame = bytes.fromhex(vector["frame"])
    assert p.encode(cls(**vector["fields"]), seq=vector["seq"], key=key, link_id=vector["link_id"],
                    timestamp=vector["timestamp"]) == frame
    decoded = p.decode_frame(frame)
    assert as_json(decoded) == {"message": vector["message"], "seq": vector["seq"], "fields": vector["fields"]}
    assert decoded.signature == p.Signature(vector["link_id"], vector["timestamp"], bytes.fromhex(vector["mac"]))
    assert p.signature_mac(key, bytes.fromhex(vector["signed_bytes"])).hex() == vector["mac"]
    assert p.verify_signature(frame, key)
    assert not p.verify_signature(frame, bytes(32))
    # a stranger who changes a field and fixes the CRC still fails the mac
    forged = bytearray(frame[:-2])
    forged[5 if cls.LENGTH else 5 + 1] ^= 1
    forged += p.crc16(bytes([cls.CRC_EXTRA]), p.crc16(bytes(forged[1:]))).to_bytes(2, "little")
    assert p.decode_frame(bytes(forged)).signature is not None
    assert not p.verify_signature(bytes(forged), key)


def test_signing_refuses_bad_arguments_naming_them():
    key = bytes(32)
    with pytest.raises(ValueError, match="key"):
        p.encode(p.Ping(), key=b"short", timestamp=1)
    with pytest.raises(ValueError, match="timestamp"):
        p.encode(p.Ping(), key=key, timestamp=1 << 48)
    with pytest.raises(ValueError, match="link_id"):
        p.encode(p.Ping(), key=key, link_id=256, timestamp=1)
    with pytest.raises(ValueError, match="uplink"):
        p.encode(p.Trigger(1, 1, 150, 150), key=key, timestamp=1)
    assert not p.verify_signature(p.encode(p.Ping()), key)
