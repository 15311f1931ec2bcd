"""Video ingest: PaVE frames -> H.264 decoding on its own thread -> a ring buffer of decoded frames.

FFmpeg's demuxers do not know PaVE, so the payloads go straight into a PyAV codec context
(``av.CodecContext.create("h264", "r")``); each PaVE payload is one access unit. Decoded pictures
stay in FFmpeg's YUV form until someone asks for ``frame.image`` (BGR, cropped to the display
size): conversion costs more than decoding a P-frame, and only the few frames picked for a
trigger are ever looked at.

:class:`VideoClient` is the TCP transport: it connects to port 5555, feeds the pipeline with the
arrival time of every read, and reconnects after about a second without data.
"""

from __future__ import annotations

import logging
import queue
import socket
import threading
import time
from collections import deque

import av
import numpy as np

from ..errors import VideoError
from .h264 import find_sps, references_present
from .pave import CODEC_H264, KEY_FRAME_TYPES, FrameType, PaveFrame, PaveParser
from .worker import Worker

log = logging.getLogger(__name__)

#: Decoder errors are logged as one line per this many seconds at most (a broken stream errs per frame).
DECODE_ERROR_LOG_S = 5.0

RING_CAPACITY = 90           # 3 s at 30 fps: a trigger is served well within that
HOT_FRAMES = 2               # newest frames whose pictures are held; frame_for picks the newest or the one before
MAX_BACKLOG = 60             # frames waiting for the decoder before it skips to the next key frame
SILENCE_S = 1.0


class DecodedFrame:
    """A decoded picture with its PaVE identity and its times on the laptop's monotonic clock.

    While the frame is among the newest few (``HOT_FRAMES``) it holds FFmpeg's picture; after that
    only the H.264 packets from its key frame on are kept (a few kB each), and ``image`` decodes them
    again on request. Holding every picture of the ring would make the decoder write each new one to
    cold memory, slowing ingest by measurably (docs/benchmarks/video.md), for frames that are
    almost never looked at.
    """

    __slots__ = ("frame_number", "timestamp_ms", "frame_type", "arrival", "decoded_at",
                 "display_width", "display_height", "_av_frame", "_gop", "_gop_len", "_image")

    def __init__(self, av_frame, pave: PaveFrame, decoded_at: float, gop=(), gop_len: int | None = None) -> None:
        self.frame_number = pave.frame_number
        self.timestamp_ms = pave.timestamp_ms
        self.frame_type = pave.frame_type
        self.arrival = pave.arrival
        self.decoded_at = decoded_at
        width, height = av_frame.width, av_frame.height
        self.display_width = pave.display_width if pave.display_width < width else width
        self.display_height = pave.display_height if pave.display_height < height else height
        self._av_frame = av_frame
        # The packets from the last key frame up to this one: the first ``gop_len`` of ``gop``, a
        # list that the decoder thread only ever appends to (so it is shared, not copied, per frame).
        self._gop = gop or (pave,)
        self._gop_len = len(self._gop) if gop_len is None else gop_len
        self._image = None

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.display_height, self.display_width, 3)

    @property
    def is_hot(self) -> bool:
        """True while the decoded picture is still held (no re-decoding needed for ``image``)."""
        return self._av_frame is not None or self._image is not None

    def release(self) -> None:
        """Drop the decoded picture; ``image`` will decode the packets again if ever asked."""
        # No lock: ``image`` reads the attribute once into a local, which keeps the picture alive.
        self._av_frame = None

    @property
    def image(self) -> np.ndarray:
        """(H, W, 3) uint8 BGR, cropped to the display size (640x368 coded -> 640x360 shown)."""
        image = self._image
        if image is None:
            # Two threads asking at once both convert (the same result); that is rarer and cheaper
            # than a lock per frame taken on the decoder thread.
            av_frame = self._av_frame
            if av_frame is None:
                av_frame = self._redecode()
            bgr = av_frame.to_ndarray(format="bgr24")
            image = np.ascontiguousarray(bgr[: self.display_height, : self.display_width])
            self._image = image
            self._av_frame = None
        return image

    def _redecode(self):
        decoder = H264Decoder()
        picture = None
        for packet in self._gop[: self._gop_len]:
            for picture in decoder.decode(packet):
                pass
        if picture is None:
            raise VideoError(f"frame {self.frame_number} cannot be decoded again from its key frame")
        return picture

    def __repr__(self) -> str:
        return (f"DecodedFrame(frame_number={self.frame_number}, timestamp_ms={self.timestamp_ms}, "
                f"arrival={self.arrival}, shape={self.shape})")


class H264Decoder:
    """H.264 access units in, PyAV frames out.

    A decode error, or a missing reference picture, makes it wait for the next key frame: FFmpeg
    would conceal the hole and return smeared pictures without an error. A damaged slice (junk
    inside a frame) is made a decode error (``err_detect=explode``). Where the PaVE frame
    numbers jump, the H.264 ``frame_num`` of the two access units decides whether a reference is
    really missing (``h264.references_present``): a capture the drone skipped before encoding loses
    nothing, and waiting for the next IDR would throw away up to a GOP of good frames.
    ``reference_gaps`` counts the real losses, ``harmless_gaps`` the others, ``errors`` the decode
    errors, ``skipped`` the access units dropped while waiting for a key frame.
    """

    def __init__(self) -> None:
        self._ctx = self._new_context()
        self._need_key = False
        self._last_number: int | None = None
        self._previous: bytes | None = None  # payload of the last access unit decoded
        self._sps = None                     # of the last key frame, parsed when first needed
        self._sps_source: bytes | None = None
        self.errors = 0
        self._error_logged_at: float | None = None
        self.skipped = 0
        self.reference_gaps = 0
        self.harmless_gaps = 0

    @staticmethod
    def _new_context():
        ctx = av.CodecContext.create("h264", "r")
        # One thread, no FFmpeg worker threads: frame threading would hold back one picture per
        # thread, and slice threads gain nothing on the drone's one-slice frames (pave.bin:
        # total_slices 1) while their per-frame wake-ups cost CPU (~3 %, hilrig.bench video) and make
        # CPU-time figures noisy. 640x360 decodes in 0.2-0.5 ms on one core.
        ctx.thread_count = 1
        # "explode": a slice that does not parse to its end is an error, not a concealed picture.
        # Junk inside a frame (rather than between frames) leaves the framing intact but cuts the
        # slice short; without this FFmpeg conceals it silently and smears every frame up to the
        # next IDR. The real captures decode without a single such error.
        ctx.options = {"err_detect": "explode"}
        return ctx

    def reset(self) -> None:
        self._ctx = self._new_context()
        self._last_number = self._previous = None

    def decode(self, frame: PaveFrame) -> list:
        if frame.codec != CODEC_H264:
            self.errors += 1
            return []
        last, number = self._last_number, frame.frame_number
        self._last_number = number
        if frame.frame_type in KEY_FRAME_TYPES:
            self._need_key = False
            if frame.frame_type == FrameType.IDR:
                self._sps_source, self._sps = frame.payload, None
        elif self._need_key:
            self.skipped += 1
            return []
        elif last is not None and number != (last + 1) & 0xFFFFFFFF and not self._follows(frame.payload):
            self.reference_gaps += 1
            self.skipped += 1
            self._need_key = True
            return []
        self._previous = frame.payload
        try:
            return self._ctx.decode(av.Packet(frame.payload))
        except av.error.FFmpegError as exc:
            self.errors += 1
            self._need_key = True
            now = time.monotonic()
            if self._error_logged_at is None or now - self._error_logged_at >= DECODE_ERROR_LOG_S:
                log.warning("video: H.264 decoder error on frame %d (%s); %d decoder errors so far, waiting "
                            "for a key frame", frame.frame_number, exc, self.errors)
                self._error_logged_at = now
            return []

    def _follows(self, payload: bytes) -> bool:
        """After a jump in the PaVE numbers: True when no reference picture is missing."""
        if self._previous is None:
            return False
        if self._sps is None and self._sps_source is not None:
            self._sps = find_sps(self._sps_source)
        present = references_present(self._sps, self._previous, payload)
        if present:
            self.harmless_gaps += 1
        return bool(present)  # None (cannot tell): assume the worst, as a smeared frame is worse


class FrameBuffer:
    """Thread-safe ring of the last ``capacity`` decoded frames, oldest first."""

    def __init__(self, capacity: int = RING_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError(f"capacity: {capacity!r} must be >= 1")
        self._frames: deque[DecodedFrame] = deque(maxlen=capacity)
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._waiters = 0  # threads in wait_for: notify only then (Condition.notify_all is costly)
        self.total = 0

    def append(self, frame: DecodedFrame) -> None:
        with self._lock:
            self._frames.append(frame)
            self.total += 1
            if self._waiters:
                self._cond.notify_all()

    def latest(self) -> DecodedFrame | None:
        with self._cond:
            return self._frames[-1] if self._frames else None

    def snapshot(self) -> list[DecodedFrame]:
        with self._cond:
            return list(self._frames)

    def __len__(self) -> int:
        with self._cond:
            return len(self._frames)

    def wait_for(self, predicate, timeout: float) -> bool:
        """Wait until ``predicate(frames)`` is true (frames: oldest first); False after ``timeout``."""
        deadline = time.monotonic() + timeout
        with self._cond:
            self._waiters += 1
            try:
                while not predicate(self._frames):
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        return False
                    self._cond.wait(remaining)
                return True
            finally:
                self._waiters -= 1

    def wait_total(self, count: int, timeout: float) -> bool:
        """Wait until ``count`` frames have been appended in all (not only those still held)."""
        return self.wait_for(lambda _frames: self.total >= count, timeout)


class VideoPipeline:
    """PaVE parsing in the caller's thread, decoding on a thread of its own, frames into a buffer.

    ``feed(data, arrival)`` is cheap (framing only), so the socket reader never waits for the
    decoder. ``on_pave(frame)`` is called for every parsed frame, e.g. to update clock estimates
    from arrival times that are not distorted by decoding.
    """

    def __init__(self, buffer: FrameBuffer | None = None, *, on_pave=None, clock=time.monotonic,
                 max_backlog: int = MAX_BACKLOG, hot_frames: int = HOT_FRAMES) -> None:
        self.buffer = buffer if buffer is not None else FrameBuffer()
        self.parser = PaveParser()
        self.decoder = H264Decoder()
        self.on_pave = on_pave
        self.clock = clock
        self.max_backlog = max_backlog
        self.hot_frames = max(1, hot_frames)
        self.dropped_backlog = 0
        self._queue: queue.SimpleQueue = queue.SimpleQueue()  # C-implemented, cheaper per frame than queue.Queue
        self._thread: threading.Thread | None = None
        self._skip_to_key = False
        self._closed = False
        # Frames fed (written by the feeding thread only) and finished (by the decoder thread only):
        # plain counters instead of a condition taken twice per frame; drain() waits for equality.
        self._fed = 0
        self._finished = 0
        self._drain_waiters = 0
        self._drain_cond = threading.Condition()

    def start(self) -> "VideoPipeline":
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="ardrone-video-decode", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=5.0)
            self._thread = None

    def feed(self, data: bytes, arrival: float | None = None) -> int:
        """Parse ``data``; return the number of frames handed to the decoder (call from one thread)."""
        frames = self.parser.feed(data, self.clock() if arrival is None else arrival)
        if frames:
            on_pave, put = self.on_pave, self._queue.put
            for frame in frames:
                if on_pave is not None:
                    on_pave(frame)
                self._fed += 1
                put(frame)
        return len(frames)

    def resync(self) -> None:
        """The byte stream was interrupted (reconnect): restart framing and decoding at a key frame."""
        self.parser.resync()

    def drain(self, timeout: float = 5.0) -> bool:
        """Wait until every frame fed so far is decoded (for tools and tests)."""
        with self._drain_cond:
            self._drain_waiters += 1
            try:
                return self._drain_cond.wait_for(lambda: self._finished >= self._fed, timeout)
            finally:
                self._drain_waiters -= 1

    def _run(self) -> None:
        # Every attribute used per frame is bound to a local once: this loop's own cost is what the
        # ingest benchmark compares with decoding alone.
        hot: deque[DecodedFrame] = deque()
        gop: list[PaveFrame] = []
        get, qsize = self._queue.get, self._queue.qsize
        decode, append, clock = self.decoder.decode, self.buffer.append, self.clock
        max_backlog, hot_frames = self.max_backlog, self.hot_frames
        while True:
            frame = get()
            if frame is None:
                break
            key = frame.frame_type in KEY_FRAME_TYPES
            if self._skip_to_key or qsize() > max_backlog:
                # The decoder cannot keep up (slow laptop): jump to the next key frame rather than
                # serve ever older pictures.
                if key and qsize() <= max_backlog:
                    self._skip_to_key = False
                else:
                    self._skip_to_key = True
                    self.dropped_backlog += 1
                    gop = []
                    self._mark_idle()
                    continue
            if key:
                gop = []
            gop.append(frame)
            for av_frame in decode(frame):
                decoded = DecodedFrame(av_frame, frame, clock(), gop, len(gop))
                append(decoded)
                hot.append(decoded)
                if len(hot) > hot_frames:
                    hot.popleft()._av_frame = None  # DecodedFrame.release, without the call
            self._finished += 1  # _mark_idle, inlined
            if self._drain_waiters and self._finished >= self._fed:
                with self._drain_cond:
                    self._drain_cond.notify_all()

    def _mark_idle(self) -> None:
        self._finished += 1
        if self._drain_waiters and self._finished >= self._fed:
            with self._drain_cond:
                self._drain_cond.notify_all()

    @property
    def stats(self) -> dict:
        stats = dict(self.parser.stats, header_sizes=dict(self.parser.stats["header_sizes"]))
        stats.update(decoded=self.buffer.total, decode_errors=self.decoder.errors,
                     reference_gaps=self.decoder.reference_gaps, harmless_gaps=self.decoder.harmless_gaps,
                     dropped_backlog=self.dropped_backlog)
        return stats


class VideoClient:
    """TCP client of the drone's video port: reads, timestamps, feeds a :class:`VideoPipeline`.

    Reconnects after ``silence`` seconds without data (the drone's encoder restarts, Wi-Fi drops)
    and after any socket error; ``record`` (an open binary file) receives the raw stream too.
    """

    def __init__(self, address: str, port: int = 5555, pipeline: VideoPipeline | None = None, *,
                 silence: float = SILENCE_S, connect_timeout: float = 1.0, record=None,
                 clock=time.monotonic) -> None:
        self.destination = (address, port)
        self.pipeline = pipeline if pipeline is not None else VideoPipeline()
        self.silence = silence
        self.connect_timeout = connect_timeout
        self.record = record
        self.clock = clock
        self.stats = {"connects": 0, "disconnects": 0, "bytes": 0, "connect_failures": 0}
        self.last_error: OSError | None = None
        self.connected = threading.Event()
        self._worker = Worker(self._run, "ardrone-video-tcp", join_timeout=3.0)
        self._stop = self._worker.stop_event

    def start(self) -> "VideoClient":
        self.pipeline.start()
        self._worker.start()
        return self

    def stop(self) -> None:
        self._worker.stop()
        self.pipeline.stop()

    @property
    def buffer(self) -> FrameBuffer:
        return self.pipeline.buffer

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                sock = socket.create_connection(self.destination, timeout=self.connect_timeout)
            except OSError as exc:
                self.stats["connect_failures"] += 1
                if self.stats["connect_failures"] == 1 or str(exc) != str(self.last_error):
                    # before the first connection the caller's own error says it (one line at the
                    # default level); losing a stream that worked is the operator's business
                    log.log(logging.WARNING if self.stats["connects"] else logging.INFO,
                            "video: cannot connect to %s:%d (%s); trying again every %g s",
                            *self.destination, exc, self.silence)
                self.last_error = exc
                self._stop.wait(self.silence)
                continue
            self.stats["connects"] += 1
            if self.stats["connects"] == 1:
                log.info("video: connected to %s:%d", *self.destination)
            else:
                log.warning("video: reconnected to %s:%d (connection %d)", *self.destination, self.stats["connects"])
            self.connected.set()
            try:
                self._read(sock)
            finally:
                sock.close()
                self.connected.clear()
                self.stats["disconnects"] += 1
                self.pipeline.resync()

    def _read(self, sock: socket.socket) -> None:
        sock.settimeout(0.1)
        last_data = self.clock()
        while not self._stop.is_set():
            try:
                data = sock.recv(65536)
            except socket.timeout:
                if self.clock() - last_data > self.silence:
                    log.warning("video: no data from %s:%d for %g s; reconnecting", *self.destination, self.silence)
                    return
                continue
            except OSError as exc:
                self.last_error = exc
                log.warning("video: stream from %s:%d broke (%s); reconnecting", *self.destination, exc)
                return
            if not data:
                log.warning("video: the drone closed the stream %s:%d; reconnecting", *self.destination)
                return  # the drone closed the stream; connect again
            last_data = self.clock()
            self.stats["bytes"] += len(data)
            if self.record is not None:
                self.record.write(data)
            self.pipeline.feed(data, last_data)


def iter_decode(data: bytes, stats: dict | None = None):
    """Decoded frames of a recorded PaVE stream, one at a time (each hot while it is the newest).

    ``stats``, when given, is filled with the parser's and decoder's counters as decoding proceeds.
    """
    parser = PaveParser()
    decoder = H264Decoder()
    stats = {} if stats is None else stats
    count, gop = 0, []

    def update():
        stats.update(parser.stats, header_sizes=dict(parser.stats["header_sizes"]), decoded=count,
                     decode_errors=decoder.errors, reference_gaps=decoder.reference_gaps,
                     harmless_gaps=decoder.harmless_gaps, leftover_bytes=parser.buffered)

    for pave in parser.feed(data):
        if pave.frame_type in KEY_FRAME_TYPES:
            gop = []
        gop.append(pave)
        for av_frame in decoder.decode(pave):
            count += 1
            update()
            yield DecodedFrame(av_frame, pave, time.monotonic(), gop, len(gop))
    update()


def decode_file(data: bytes) -> tuple[list[DecodedFrame], dict]:
    """Decode a recorded PaVE stream synchronously; :class:`VideoError` when nothing decodes."""
    stats: dict = {}
    frames: list[DecodedFrame] = []
    for frame in iter_decode(data, stats):
        frames.append(frame)
        if len(frames) > HOT_FRAMES:
            frames[-HOT_FRAMES - 1].release()  # a long recording must not hold every picture
    if not frames:
        raise VideoError(f"no decodable PaVE/H.264 frame found ({stats['garbage_bytes']} bytes of garbage, "
                         f"{stats['skipped_until_key']} frames before a key frame)")
    return frames, stats
