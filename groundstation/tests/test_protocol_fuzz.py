"""StreamDecoder under hypothesis: random streams, and valid frames with bit flips, drops, insertions.

Properties:
- feed never raises, whatever the bytes and however they are split;
- every delivered message, encoded again, is a valid frame that really is in the stream; when
  the corruption is 1 to 3 flipped bits in SEQ, payload or CRC (where CRC-16/CCITT, Hamming distance
  4, guarantees detection) it is one of the frames sent;
- resynchronisation: a frame sent after a corrupted one is decoded, at the latest once the
  bytes of the longest frame (25) have arrived after its start (here: padding at the end).
Every run is derandomized (the same examples each time) so the suite is reproducible.
"""

from __future__ import annotations

import enum

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation import protocol as p

SETTINGS = settings(max_examples=300, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def field_strategy(field):
    _name, _type, _code, lo, hi, enum_cls = field
    if enum_cls is None:
        return st.integers(lo, hi)
    if issubclass(enum_cls, enum.IntFlag):
        return st.integers(0, sum(int(m) for m in enum_cls)).map(enum_cls)
    return st.sampled_from(list(enum_cls))


LONGEST_FRAME = max(cls.LENGTH for cls in p.MESSAGES.values()) + 7

MESSAGES = st.sampled_from(list(p.MESSAGES.values())).flatmap(
    lambda cls: st.builds(cls, **{f[0]: field_strategy(f) for f in cls.FIELDS}))


@st.composite
def frame_lists(draw, min_size=1, max_size=8):
    messages = draw(st.lists(MESSAGES, min_size=min_size, max_size=max_size))
    first = draw(st.integers(0, 255))
    return [p.encode(m, seq=(first + i) & 0xFF) for i, m in enumerate(messages)]


def feed_in_chunks(decoder, stream, cuts):
    out, last = [], 0
    for cut in sorted(c % (len(stream) + 1) for c in cuts) + [len(stream)]:
        out += decoder.feed(stream[last:cut])
        last = max(last, cut)
    return out


def assert_real_frames(messages, stream):
    for m in messages:
        assert p.encode(m, seq=m.seq) in stream, f"{p.describe(m)} is not a frame of the stream"


@SETTINGS
@given(stream=st.binary(max_size=600), cuts=st.lists(st.integers(0, 600), max_size=8))
def test_random_bytes_never_raise_and_account_for_every_byte(stream, cuts):
    decoder = p.StreamDecoder()
    messages = feed_in_chunks(decoder, stream, cuts)
    assert_real_frames(messages, stream)
    s = decoder.stats
    assert decoder.pending < p.MAX_FRAME
    assert s["frames_ok"] == len(messages)
    delivered = sum((type(m).SIGNED_LENGTH if getattr(m, "signature", None) else type(m).LENGTH) + 7 for m in messages)
    if s["duplicates"] == 0:
        assert s["garbage_bytes"] + delivered + decoder.pending == len(stream)


@SETTINGS
@given(stream=st.lists(st.sampled_from([0xA5, 0x00, 0x01, 0x02, 0x03, 0x09, 0x40, 0x41, 0xFF]), max_size=400))
def test_stx_heavy_streams_never_raise(stream):
    # Mostly STX, small lengths, versions 1 and 2 and known ids: the header checks are exercised hard.
    stream = bytes(stream)
    decoder = p.StreamDecoder()
    assert_real_frames(decoder.feed(stream), stream)


@SETTINGS
@given(frames=frame_lists(), cuts=st.lists(st.integers(0, 400), max_size=6))
def test_clean_frames_all_decode_however_split(frames, cuts):
    decoder = p.StreamDecoder()
    got = feed_in_chunks(decoder, b"".join(frames), cuts)
    assert [p.encode(m, seq=m.seq) for m in got] == frames
    assert decoder.rejected == 0 and decoder.stats["lost"] == 0 and decoder.pending == 0


@st.composite
def corrupted(draw):
    """(frames sent, stream, index of the corrupted frame, whether only 1..3 CRC-covered bits flipped)."""
    frames = draw(frame_lists(min_size=2))
    k = draw(st.integers(0, len(frames) - 2))
    bad = bytearray(frames[k])
    kind = draw(st.sampled_from(["flip", "flip_anywhere", "drop", "insert", "truncate", "mixed"]))
    if kind in ("flip", "flip_anywhere", "mixed"):
        lo = 1 if kind != "flip" else 5
        bits = draw(st.lists(st.integers(lo * 8, len(bad) * 8 - 1), min_size=1, max_size=3, unique=True))
        if kind == "flip" and draw(st.booleans()):
            bits = [24 + b % 8 for b in bits[:1]] + bits[1:]  # SEQ is covered too
            bits = list(dict.fromkeys(bits))
        for b in bits:
            bad[b // 8] ^= 1 << (b % 8)
    if kind in ("drop", "mixed"):
        del bad[draw(st.integers(0, len(bad) - 1))]
    if kind in ("insert", "mixed"):
        at = draw(st.integers(0, len(bad)))
        bad[at:at] = draw(st.binary(min_size=1, max_size=8))
    if kind == "truncate":
        bad = bad[:draw(st.integers(0, len(bad) - 1))]
    stream = b"".join(frames[:k]) + bytes(bad) + b"".join(frames[k + 1:])
    return frames, stream, k, kind == "flip"


@SETTINGS
@given(case=corrupted(), cuts=st.lists(st.integers(0, 400), max_size=6))
def test_corrupted_frame_is_never_accepted_and_the_next_one_is_decoded(case, cuts):
    frames, stream, k, flips_only = case
    stream += bytes(LONGEST_FRAME)  # the link goes on: every candidate gets decided
    decoder = p.StreamDecoder()
    got = feed_in_chunks(decoder, stream, cuts)
    got_frames = [p.encode(m, seq=m.seq) for m in got]
    assert_real_frames(got, stream)
    if flips_only:
        assert all(f in frames for f in got_frames), "a frame with 1..3 flipped bits was accepted"
        assert frames[k] not in got_frames
    # Resync: every frame after the corrupted one is decoded, in order.
    after = frames[k + 1:]
    assert got_frames[len(got_frames) - len(after):] == after
    assert frames[:k] == got_frames[:k]


@SETTINGS
@given(frames=frame_lists(min_size=3), data=st.data())
def test_lost_frames_are_counted_from_seq_gaps(frames, data):
    keep = data.draw(st.lists(st.booleans(), min_size=len(frames), max_size=len(frames)))
    keep[0] = keep[-1] = True
    sent = [f for f, k in zip(frames, keep) if k]
    decoder = p.StreamDecoder()
    got = decoder.feed(b"".join(sent))
    assert len(got) == len(sent)
    # BOOT restarts the count (the sender reset); only gaps before non-BOOT frames are losses.
    expected = sum(1 for f, k in zip(frames[1:], keep[1:]) if not k)
    boots_after_gap = 0
    gap = 0
    for f, k in zip(frames[1:], keep[1:]):
        if not k:
            gap += 1
        else:
            if f[4] == p.Boot.ID:
                boots_after_gap += gap
            gap = 0
    assert decoder.stats["lost"] == expected - boots_after_gap


@SETTINGS
@given(frames=frame_lists(max_size=6), repeats=st.lists(st.integers(1, 3), min_size=6, max_size=6))
def test_radio_duplicates_are_dropped_and_counted(frames, repeats):
    stream = b"".join(f * r for f, r in zip(frames, repeats))
    decoder = p.StreamDecoder()
    got = decoder.feed(stream)
    assert [p.encode(m, seq=m.seq) for m in got] == frames
    assert decoder.stats["duplicates"] == sum(r - 1 for r in repeats[:len(frames)])
