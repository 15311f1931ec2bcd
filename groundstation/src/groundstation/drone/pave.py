"""PaVE (Parrot Video Encapsulation) framing on the TCP video stream (pure: bytes in, frames out).

Each H.264 access unit on TCP 5555 is preceded by a little-endian header (SDK 2.0 Developer Guide,
chapter 7.3; ``parrot_video_encapsulation_t``)::

    0  "PaVE"            4  version u8       5  video_codec u8    6  header_size u16
    8  payload_size u32  12 encoded w u16    14 encoded h u16     16 display w u16   18 display h u16
    20 frame_number u32  24 timestamp u32 (ms, drone clock)       28 total_chunks u8 29 chunk_index u8
    30 frame_type u8     31 control u8       32 stream_byte_position u64              40 stream_id u16
    42 total_slices u8   43 slice_index u8   44 header1_size u8   45 header2_size u8
    48 advertised_size u32                   52 reserved (12 bytes)                   = 64 bytes

Newer firmware sends 68-byte headers; ``header_size`` is honoured, whatever it says (within reason).
The parser resynchronises on the next ``b"PaVE"`` after garbage, a bad header or a truncated frame.
Losing sync is not losing a frame: garbage between two complete frames costs nothing, and the frames
behind it are handed on. Whether a frame really went missing (a truncated frame is dropped) and the
frames that follow refer to it is decided by the decoder from the H.264 ``frame_num`` where the PaVE
numbers jump (``h264.py``, ``video.H264Decoder``); a gap in the PaVE numbers alone is only counted
(``stats["gaps"]``). The parser itself waits for an I or IDR frame only where there is no reference
at all: at the start of a stream and after :meth:`PaveParser.resync` (a reconnect).
"""

from __future__ import annotations

import enum
import re
import struct
from dataclasses import dataclass

SIGNATURE = b"PaVE"
_HEAD = struct.Struct("<4sBBHIHHHHIIBBBBIIHBBBB2sI12s")
assert _HEAD.size == 64
MIN_HEADER_SIZE = 64
MAX_HEADER_SIZE = 256
MAX_PAYLOAD = 4 * 1024 * 1024   # an AR.Drone 720p IDR frame is ~100 KB; anything this big is garbage
MAX_DIMENSION = 4096
SEARCH_SLACK = 32 * 1024        # bytes of a payload left unsearched until its end (or this much) arrives
JUNK_WINDOW = 256               # junk after a frame, up to this long, spares the search of the frame

CODEC_H264 = 4                  # MPEG4-AVC, the AR.Drone 2.0 codec
CONTROL_ADVERTISEMENT = 1 << 0  # header announces a frame sent elsewhere: no payload follows here


class FrameType(enum.IntEnum):
    UNKNOWN = 0
    IDR = 1      # SPS/PPS and an IDR picture: decoding can start here
    I = 2
    P = 3
    HEADERS = 4


KEY_FRAME_TYPES = frozenset({FrameType.IDR, FrameType.I})


@dataclass(slots=True)
class PaveFrame:
    """One PaVE frame: the header fields the ground station uses, and the H.264 payload.

    Treat it as read-only; it is not frozen only because a frozen dataclass is slower to build,
    and one is built for every frame on the video thread.
    """

    frame_number: int
    timestamp_ms: int           # drone clock, milliseconds (uint32, wraps after 49.7 days)
    frame_type: int
    header_size: int
    version: int
    codec: int
    encoded_width: int
    encoded_height: int
    display_width: int
    display_height: int
    payload: bytes
    arrival: float | None = None  # time.monotonic when its last byte arrived (set by the caller)

    @property
    def is_key(self) -> bool:
        return self.frame_type in KEY_FRAME_TYPES


def pack_header(payload_size: int, frame_number: int, timestamp_ms: int, frame_type: int, *,
                header_size: int = 64, width: int = 640, height: int = 360, encoded_height: int | None = None,
                version: int = 2, codec: int = CODEC_H264) -> bytes:
    """A PaVE header (``header_size`` >= 64, padded with zeros), e.g. to replay or fake a stream."""
    if header_size < MIN_HEADER_SIZE:
        raise ValueError(f"header_size: {header_size} is smaller than {MIN_HEADER_SIZE}")
    coded_h = encoded_height if encoded_height is not None else (height + 15) // 16 * 16
    head = _HEAD.pack(SIGNATURE, version, codec, header_size, payload_size, width, coded_h, width, height,
                      frame_number & 0xFFFFFFFF, timestamp_ms & 0xFFFFFFFF, 1, 0, int(frame_type), 0,
                      0, 0, 0, 1, 0, 0, 0, b"\0\0", 0, bytes(12))
    return head + bytes(header_size - MIN_HEADER_SIZE)


def _plausible(fields) -> bool:
    # Indexed rather than unpacked: this runs for every frame (fields: _HEAD's order).
    ew, eh = fields[5], fields[6]
    return (fields[0] == SIGNATURE and 1 <= fields[1] <= 15 and fields[2] <= 16
            and MIN_HEADER_SIZE <= fields[3] <= MAX_HEADER_SIZE and fields[4] <= MAX_PAYLOAD
            and 0 < ew <= MAX_DIMENSION and 0 < eh <= MAX_DIMENSION and 0 < fields[7] <= ew and 0 < fields[8] <= eh)


_SIGNATURE_SEARCH = re.compile(re.escape(SIGNATURE)).search  # twice as fast as bytearray.find here


def _find_signature(buf, start: int, end: int = MAX_PAYLOAD * 2):
    """Offset of the next ``PaVE`` in ``buf[start:end]``, or None."""
    match = _SIGNATURE_SEARCH(buf, start, end)
    return None if match is None else match.start()


def _header_at(buf, pos):
    """Decoded header fields at ``pos`` when they look like a PaVE header, else None."""
    if len(buf) - pos < MIN_HEADER_SIZE:
        return None
    fields = _HEAD.unpack_from(buf, pos)
    return fields if _plausible(fields) else None


def _whole_before_junk(buf, end: int, size: int, number: int) -> bool:
    """True when the header of frame ``number + 1`` starts within JUNK_WINDOW bytes after ``end``.

    A frame cut short has the next frame's header inside its extent, so the first header after its
    end carries a later number; junk between two complete frames leaves the numbers consecutive.
    """
    found = _find_signature(buf, end, min(size, end + JUNK_WINDOW + 4))
    if found is None:
        return False
    fields = _header_at(buf, found)
    return fields is not None and fields[9] == (number + 1) & 0xFFFFFFFF


class PaveParser:
    """Byte-stream to :class:`PaveFrame` list; never raises on stream content.

    ``feed(data, arrival)`` returns the complete frames that are ready to decode. ``stats`` counts
    ``frames`` (returned), ``garbage_bytes`` (skipped while searching a header), ``resyncs``,
    ``truncated`` (a frame cut short by the next header, dropped), ``skipped_until_key`` (frames
    dropped while waiting for the first I/IDR frame, or the first after :meth:`resync`),
    ``advertisements``, ``gaps`` (jumps in the PaVE numbers), ``header_sizes`` (size -> count).
    ``wait_for_key=False`` hands on every frame from the first one (for tools that look at headers).
    """

    def __init__(self, *, wait_for_key: bool = True) -> None:
        self._buf = bytearray()
        self._scanned = 0  # bytes of the current frame already searched for an inner header
        self._head = None  # header fields of the frame at the buffer's start, once validated
        self._end = 0      # that frame's header_size + payload_size
        self._need_key = wait_for_key
        self._wait_for_key = wait_for_key
        self._last_number: int | None = None
        self.stats = {"frames": 0, "garbage_bytes": 0, "resyncs": 0, "truncated": 0,
                      "skipped_until_key": 0, "advertisements": 0, "gaps": 0, "header_sizes": {}}

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def resync(self) -> None:
        """Forget the partial frame (e.g. after a reconnect) and wait for a key frame again.

        A new connection may start anywhere in the drone's stream, so unlike garbage inside one
        stream (see :meth:`_lost_sync`) this waits for an I or IDR frame.
        """
        if self._buf:
            self.stats["garbage_bytes"] += len(self._buf)
        self._buf.clear()
        self._scanned = 0
        self._head = None
        self._lost_sync()
        if self._wait_for_key:
            self._need_key = True

    def _lost_sync(self) -> None:
        # Counted only. Waiting for a key frame here would drop a whole GOP after a few junk bytes
        # between complete frames, although nothing was lost; when a frame was lost (truncated and
        # dropped), the PaVE numbers jump and the decoder checks the H.264 frame_num.
        self.stats["resyncs"] += 1

    def _skip_to_signature(self, start: int) -> None:
        """Drop bytes up to the next possible ``PaVE`` at or after ``start``."""
        buf = self._buf
        found = buf.find(SIGNATURE, start)
        if found < 0:
            # Keep the last 3 bytes: they may be the start of a signature split across reads.
            keep = min(len(buf), len(SIGNATURE) - 1)
            cut = len(buf) - keep
            while keep and not SIGNATURE.startswith(bytes(buf[cut:])):
                cut += 1
                keep -= 1
            found = cut
        self.stats["garbage_bytes"] += found
        del buf[:found]
        self._scanned = 0
        self._head = None

    def feed(self, data: bytes, arrival: float | None = None) -> list[PaveFrame]:
        buf = self._buf
        if self._head is not None:
            # The common case, a read in the middle of a payload: keep it for the search at the
            # frame's end (see _parse), unless a long stretch is still unsearched, so that a header
            # whose size is garbage cannot hold back the frames behind it for long.
            buf += data
            if len(buf) < self._end:
                if len(buf) - self._scanned < SEARCH_SLACK:
                    return []
                start = self._scanned - 3 if self._scanned > 7 else 4
                if _SIGNATURE_SEARCH(buf, start) is None:
                    self._scanned = len(buf)
                    return []
        else:
            buf += data
        return self._parse(arrival)

    def _parse(self, arrival) -> list[PaveFrame]:
        buf = self._buf
        frames: list[PaveFrame] = []
        while True:
            if self._head is not None:
                fields = self._head  # the header at the buffer's start, checked on an earlier read
            else:
                if len(buf) < len(SIGNATURE):
                    break
                if buf[:4] != SIGNATURE:
                    self._skip_to_signature(0)
                    self._lost_sync()
                    continue
                if len(buf) < MIN_HEADER_SIZE:
                    break
                fields = _HEAD.unpack_from(buf, 0)
                if not _plausible(fields):
                    self._skip_to_signature(1)  # "PaVE" followed by nonsense: not a header
                    self._lost_sync()
                    continue
                self._head = fields
                self._end = fields[3] + fields[4]
                self._scanned = 4
            header_size, end = fields[3], self._end
            # A header inside this frame's extent means the frame was cut short (a truncated
            # write, a lost segment): drop it and restart at the inner header. Only the bytes not
            # yet searched are (scanning the whole payload on every read is quadratic). When the
            # next frame's "PaVE" already sits exactly where this one ends, the frame is whole: a
            # cut-short frame would need the missing bytes to equal exactly the size of the frames
            # behind it. That skips the search, the parser's main cost, whenever frames arrive
            # faster than they are parsed (a burst after a stall), which is when the cost matters.
            # A frame still incomplete is searched only once SEARCH_SLACK bytes of it are unsearched.
            # So is a frame followed by a few junk bytes and then the header of the next number.
            size = len(buf)
            limit = end if end < size else size
            if size < end and size - self._scanned < SEARCH_SLACK:
                break
            if size >= end + 4 and buf[end:end + 4] == SIGNATURE:
                inner = None
            elif size >= end + MIN_HEADER_SIZE + 4 and _whole_before_junk(buf, end, size, fields[9]):
                inner = None
            else:
                start = self._scanned - 3 if self._scanned > 7 else 4
                inner = _find_signature(buf, start, limit)
            while inner is not None and len(buf) - inner >= MIN_HEADER_SIZE and _header_at(buf, inner) is None:
                inner = _find_signature(buf, inner + 1, limit)
            if inner is not None:
                if len(buf) - inner < MIN_HEADER_SIZE:
                    self._scanned = inner  # a signature whose header is incomplete: look again later
                    break
                self.stats["truncated"] += 1
                self.stats["garbage_bytes"] += inner
                del buf[:inner]
                self._head = None
                self._lost_sync()
                continue
            if len(buf) < end:
                self._scanned = limit
                break
            with memoryview(buf) as view:
                payload = bytes(view[header_size:end])
            frame = self._frame(fields, payload, arrival)
            del buf[:end]
            self._head = None
            if frame is not None:
                frames.append(frame)
        return frames

    def _frame(self, fields, payload: bytes, arrival) -> PaveFrame | None:
        header_size, number, frame_type = fields[3], fields[9], fields[13]
        stats = self.stats
        sizes = stats["header_sizes"]
        sizes[header_size] = sizes.get(header_size, 0) + 1
        if fields[14] & CONTROL_ADVERTISEMENT or not payload:
            stats["advertisements"] += 1
            return None
        last = self._last_number
        if last is not None and number != (last + 1) & 0xFFFFFFFF:
            # Counted only: a gap in the drone's numbering does not say whether a picture that the
            # next P-frame refers to is missing (the drone may skip a capture before encoding it).
            # The decoder decides that exactly, from the H.264 frame_num (video.H264Decoder).
            self.stats["gaps"] += 1
        self._last_number = number
        if self._need_key:
            if frame_type not in KEY_FRAME_TYPES:
                stats["skipped_until_key"] += 1
                return None
            self._need_key = False
        stats["frames"] += 1
        # Positional, in the field order of PaveFrame: this runs for every frame.
        return PaveFrame(number, fields[10], frame_type, header_size, fields[1], fields[2], fields[5], fields[6],
                         fields[7], fields[8], payload, arrival)


def split_stream(data: bytes) -> tuple[list[PaveFrame], dict]:
    """All decodable frames of a recorded PaVE byte stream, and the parser's counters."""
    parser = PaveParser()
    frames = parser.feed(data)
    leftover = parser.buffered
    stats = dict(parser.stats, header_sizes=dict(parser.stats["header_sizes"]), leftover_bytes=leftover)
    return frames, stats
