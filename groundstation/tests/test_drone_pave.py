"""PaVE framing and H.264 decoding on the real AR.Drone 2.0 captures (64- and 68-byte headers)."""

import pathlib
import struct

import numpy as np
import pytest

from groundstation.cli import main as cli_main
from groundstation.drone.pave import FrameType, PaveParser, pack_header, split_stream
from groundstation.drone.video import HOT_FRAMES, FrameBuffer, H264Decoder, VideoPipeline, decode_file, iter_decode
from groundstation.errors import VideoError

DATA = pathlib.Path(__file__).parent / "data" / "ardrone"
PAVE64 = (DATA / "pave.bin").read_bytes()
PAVE68 = (DATA / "pave-68.bin").read_bytes()


def _offsets(data):
    """Offsets of the frames of a clean capture, walked by header_size + payload_size."""
    offsets, pos = [], 0
    while pos < len(data):
        offsets.append(pos)
        header_size, payload_size = struct.unpack_from("<HI", data, pos + 6)
        pos += header_size + payload_size
    assert pos == len(data)
    return offsets


def test_capture_64_frames_and_mid_gop_start():
    frames, stats = split_stream(PAVE64)
    # 20 frames in the capture; it starts in the middle of a GOP: 3 P-frames before the first IDR.
    assert stats["header_sizes"] == {64: 20}
    assert stats["skipped_until_key"] == 3
    assert len(frames) == 17
    assert frames[0].frame_type == FrameType.IDR and frames[0].frame_number == 17565
    assert [f.frame_number for f in frames] == list(range(17565, 17582))
    assert sum(f.frame_type == FrameType.IDR for f in frames) == 2
    assert all(f.header_size == 64 and f.encoded_height == 368 and f.display_height == 360 for f in frames)
    assert frames[0].payload.startswith(b"\x00\x00\x00\x01\x67")  # SPS first in an IDR frame
    assert stats["garbage_bytes"] == 0 and stats["truncated"] == 0


def test_capture_68_frames():
    frames, stats = split_stream(PAVE68)
    assert stats["header_sizes"] == {68: 5}
    assert [f.frame_number for f in frames] == list(range(245401, 245406))
    assert [f.timestamp_ms for f in frames][:2] == [8015353, 8015385]
    # The payload begins right after the 68-byte header, not at byte 64.
    assert all(f.payload.startswith(b"\x00\x00\x00\x01") for f in frames)


@pytest.mark.parametrize("capture,count", [(PAVE64, 17), (PAVE68, 5)])
def test_every_frame_decodes_to_640x360(capture, count):
    frames, stats = decode_file(capture)
    assert len(frames) == count and stats["decode_errors"] == 0
    for frame in frames:
        image = frame.image
        assert image.shape == (360, 640, 3) and image.dtype == np.uint8
        assert 10 < image.mean() < 245 and image.std() > 5  # a picture, not a flat fill
    # Consecutive frames of a live scene are similar but not identical.
    a, b = frames[0].image.astype(int), frames[1].image.astype(int)
    assert 0 < np.abs(a - b).mean() < 40


def test_released_frames_decode_again_bit_exact():
    fresh = [f.image for f in iter_decode(PAVE64)]  # converted while each was the newest
    frames, _ = decode_file(PAVE64)
    assert sum(not f.is_hot for f in frames) == len(frames) - HOT_FRAMES
    for frame, image in zip(frames, fresh):
        assert np.array_equal(frame.image, image)  # old ones decoded again from their key frame


def test_byte_at_a_time_equals_one_block():
    parser = PaveParser()
    frames = []
    for i in range(len(PAVE68)):
        frames += parser.feed(PAVE68[i:i + 1])
    reference, _ = split_stream(PAVE68)
    assert [f.payload for f in frames] == [f.payload for f in reference]


def test_join_mid_frame_skips_to_the_next_idr():
    offsets = _offsets(PAVE64)
    start = offsets[5] + 1000  # inside a P-frame's payload after the first IDR
    frames, stats = split_stream(PAVE64[start:])
    assert frames[0].frame_number == 17580 and frames[0].frame_type == FrameType.IDR
    assert len(frames) == 2
    assert stats["garbage_bytes"] > 0 and stats["skipped_until_key"] > 0


# Junk of the kinds a stream can carry between frames: zeros, a torn signature, a signature followed
# by nonsense, every byte value, a lone byte, a reversed signature.
JUNK = [b"\x00" * 7, b"PaV", b"PaVEPaVE" + bytes(100), bytes(range(256)) * 3, b"\xff", b"EVaP" * 3]


def _with_junk(data, junk=JUNK, start=0):
    """``data``'s complete frames from frame ``start`` on, with a piece of junk after every frame."""
    offsets = _offsets(data) + [len(data)]
    pieces = []
    for k, (a, b) in enumerate(zip(offsets[start:], offsets[start + 1:])):
        pieces += [data[a:b], junk[k % len(junk)]]
    return b"".join(pieces)


@pytest.mark.parametrize("garbage", JUNK[:4])
def test_garbage_between_complete_frames_loses_no_frame(garbage):
    offsets = _offsets(PAVE64)
    cut = offsets[8]
    data = PAVE64[:cut] + garbage + PAVE64[cut:]
    frames, stats = split_stream(data)
    assert [f.frame_number for f in frames] == list(range(17565, 17582))  # nothing waits for the IDR
    assert stats["resyncs"] >= 1 and stats["garbage_bytes"] >= len(garbage) - 3
    decoded, dstats = decode_file(data)
    assert len(decoded) == 17 and dstats["decode_errors"] == 0 and dstats["reference_gaps"] == 0


@pytest.mark.parametrize("chunk", [1, 997, 1 << 30])
@pytest.mark.parametrize("capture,start", [(PAVE64, 0), (PAVE64, 3), (PAVE68, 0)])
def test_junk_after_every_frame_decodes_every_frame(capture, start, chunk):
    # pave.bin from frame 0: as recorded, joined mid-GOP (3 P-frames whose references were never
    # received come before the first IDR); from frame 3: from the IDR on. Either way every frame
    # from the first IDR on decodes, to the same pictures as without the junk.
    data = _with_junk(capture, start=start)
    parser, decoder = PaveParser(), H264Decoder()
    frames = []
    for i in range(0, len(data), chunk):
        for pave in parser.feed(data[i:i + chunk]):
            frames += [(pave.frame_number, picture) for picture in decoder.decode(pave)]
    reference, _ = decode_file(capture)
    assert [n for n, _ in frames] == [f.frame_number for f in reference] and len(frames) in (17, 5)
    assert decoder.errors == 0 and decoder.reference_gaps == 0 and parser.stats["resyncs"] >= len(frames) - 1
    for (_, picture), want in zip(frames, reference):
        assert np.array_equal(picture.to_ndarray(format="bgr24")[:360], want.image)


@pytest.mark.parametrize("junk", [b"\x00" * 7, bytes(range(40))])
def test_junk_inside_a_frame_is_a_decode_error_not_smeared_pictures(junk):
    # Junk inside frame 17570's payload: its header still frames it, but its slice is cut short
    # (and its tail is taken for junk between frames). FFmpeg would conceal that silently; the
    # decoder makes it an error and waits for the next IDR, the P-frames behind it never decode.
    offsets = _offsets(PAVE64)
    inside = offsets[8] + 64 + 700
    frames, stats = decode_file(PAVE64[:inside] + junk + PAVE64[inside:])
    assert [f.frame_number for f in frames] == list(range(17565, 17570)) + [17580, 17581]
    assert stats["decode_errors"] == 1 and stats["reference_gaps"] == 0


@pytest.mark.parametrize("chunk", [1, 1460, 1 << 30])
def test_truncated_frame_is_dropped_and_the_decoder_decides(chunk):
    offsets = _offsets(PAVE64)
    # Cut frame 10 (number 17572) short by 500 bytes: its header promises more than precedes frame 11.
    data = PAVE64[:offsets[11] - 500] + PAVE64[offsets[11]:]
    parser, decoder = PaveParser(), H264Decoder()
    frames = [f for i in range(0, len(data), chunk) for f in parser.feed(data[i:i + chunk])]
    assert parser.stats["truncated"] == 1
    numbers = [f.frame_number for f in frames]
    assert numbers == list(range(17565, 17572)) + list(range(17573, 17582))  # only the cut frame is gone
    # 17572 was a reference picture: the H.264 frame_num says so, and the P-frames wait for the IDR.
    decoded = [f.frame_number for f in frames if decoder.decode(f)]
    assert decoded == list(range(17565, 17572)) + [17580, 17581]
    assert decoder.reference_gaps == 1 and decoder.errors == 0


def test_cut_short_frame_followed_closely_by_a_header_is_still_found():
    # Frame 100's header promises 100 bytes more than it has: frames 101 and 102 (84 bytes each)
    # lie inside that extent, and frame 103's header just after it, where junk would sit. Only the
    # header of frame 101 there would prove frame 100 whole.
    real = split_stream(PAVE64)[0][0]
    tiny = [pack_header(20, n, n, FrameType.I) + bytes(range(20)) for n in (101, 102, 103, 104)]
    data = pack_header(len(real.payload) + 100, 100, 100, FrameType.IDR) + real.payload + b"".join(tiny)
    frames, stats = split_stream(data)
    assert stats["truncated"] == 1 and [f.frame_number for f in frames] == [101, 102, 103, 104]


def test_header_with_a_huge_size_does_not_hold_back_the_stream():
    # A corrupt header that promises 4 MB: the frames behind it must come out long before 4 MB arrive.
    bogus = pack_header(4 * 1024 * 1024 - 1, 1, 1, FrameType.P)
    data = bogus + bytes(100) + PAVE64
    parser = PaveParser()
    frames = []
    for i in range(0, len(data), 1460):
        frames += parser.feed(data[i:i + 1460])
    assert [f.frame_number for f in frames] == list(range(17565, 17582))
    assert parser.stats["truncated"] == 1 and parser.buffered < 70_000


def test_truncated_end_of_stream_is_kept_for_more_data():
    frames, stats = split_stream(PAVE68[:-100])
    assert len(frames) == 4 and stats["leftover_bytes"] > 0


def test_unknown_header_sizes_are_honoured():
    # A hypothetical 80-byte header: the payload must be found at byte 80.
    frames, _ = split_stream(PAVE68)
    data = b"".join(pack_header(len(f.payload), f.frame_number, f.timestamp_ms, f.frame_type, header_size=80)
                    + f.payload for f in frames)
    again, stats = split_stream(data)
    assert stats["header_sizes"] == {80: 5}
    assert [f.payload for f in again] == [f.payload for f in frames]


def test_implausible_header_is_skipped():
    frames, _ = split_stream(PAVE68)
    bogus = bytearray(pack_header(10, 1, 1, FrameType.IDR))
    struct.pack_into("<H", bogus, 6, 20)  # header_size 20 is impossible
    data = bytes(bogus) + PAVE68
    again, stats = split_stream(data)
    assert len(again) == 5 and stats["garbage_bytes"] >= 4


def test_pipeline_decodes_on_its_own_thread():
    buffer = FrameBuffer(capacity=12)
    seen = []
    pipeline = VideoPipeline(buffer, on_pave=seen.append).start()
    try:
        for i in range(0, len(PAVE64), 1460):
            pipeline.feed(PAVE64[i:i + 1460], arrival=float(i))
        assert pipeline.drain(10.0)
    finally:
        pipeline.stop()
    assert buffer.total == 17 and len(buffer) == 12  # the ring keeps the newest 12
    assert [f.frame_number for f in buffer.snapshot()] == list(range(17570, 17582))
    assert len(seen) == 17 and all(f.arrival is not None for f in seen)
    assert [f.is_hot for f in buffer.snapshot()] == [False] * (12 - HOT_FRAMES) + [True] * HOT_FRAMES
    assert buffer.snapshot()[0].image.shape == (360, 640, 3)
    latest = buffer.latest()
    assert latest.image.shape == (360, 640, 3) and latest.decoded_at >= 0


def test_decode_file_rejects_non_video():
    with pytest.raises(VideoError, match="no decodable"):
        decode_file(b"hello" * 1000)


def test_cli_video_writes_pngs(tmp_path, capsys):
    src = tmp_path / "capture.bin"
    src.write_bytes(PAVE64)
    assert cli_main(["video", str(src), "--out", str(tmp_path / "out")]) == 0
    pngs = sorted((tmp_path / "out").glob("*.png"))
    assert len(pngs) == 17
    out = capsys.readouterr().out
    assert "17 frames" in out and "skipped before a key frame 3" in out


def test_cli_video_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"\x00" * 300)
    assert cli_main(["video", str(bad), "--out", str(tmp_path / "o")]) == 1
    assert cli_main(["video", str(tmp_path / "missing.bin"), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("groundstation video: error:") for line in err)
