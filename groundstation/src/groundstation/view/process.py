"""The live dashboard in a process of its own, so that serving it never slows the flight.

Measured (docs/benchmarks/dashboard.md): with the web server on a thread of the flight's process,
the runner's ticks came late whenever the server held the interpreter's lock (building the state's
JSON, the aiohttp machinery, converting and encoding video), and lowering that thread's priority made
it worse: a nice thread preempted while it holds the lock keeps the runner waiting (priority
inversion). :class:`ViewProcess` runs the same :class:`~groundstation.view.server.ViewServer` in a
child process (``groundstation.view.server_process``) at a lower priority, where its work shares no
lock with the runner or the vision. What crosses over:

- the flight's records: the child reads ``flight.jsonl`` as the runner writes it (flushed line by
  line), so the flight does nothing more for the page than it does anyway;
- the video: on the child's request (a browser ready for a frame), a thread here waits for the
  drone's next decoded frame and copies it into shared memory (``FRAME_HEADER`` then the pixels,
  a sequence number odd while writing), then tells the child; a slow browser asks less often and
  nothing queues up;
- the operator's commands: the child sends them back on its control socket and a thread here hands
  them to ``runner.submit`` (acted on at the next tick, logged by the mission).

Should the child die, the flight goes on without its page (``alive`` says so).
"""

from __future__ import annotations

import json
import logging
import math
import mmap
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time

from ..checks import check_range
from ..errors import GroundStationError
from .cli import DEFAULT_PORT
from .model import COMMANDS

log = logging.getLogger(__name__)

# seq (odd while written), height, width, capture time and time of the copy (mission s; NaN: unknown),
# the copy's time on this machine's monotonic clock (the same clock in both processes), mission rate
FRAME_HEADER = struct.Struct("<QIIdddd")
FRAME_OFFSET = 64
MAX_FRAME_BYTES = 1280 * 720 * 3          # the AR.Drone 2.0's largest picture (HD 720p), BGR
SHARED_BYTES = FRAME_OFFSET + MAX_FRAME_BYTES
SERVER_NICE = 10        # the child is this much nicer than the flight (the operator's commands still pass in ms)
START_TIMEOUT_S = 60.0  # a new interpreter importing aiohttp and OpenCV (a few seconds on a very loaded laptop)
STOP_TIMEOUT_S = 5.0
FRAME_WAIT_S = 0.5      # a request waits this long for a new frame before it is answered "none"
REQUEST = b"w"          # child -> flight: a browser is ready for a frame newer than the last one
READY = b"r"            # flight -> child: a new frame is in the shared memory
NONE = b"n"             # flight -> child: no new frame came (ask again)


class ViewProcess:
    """Serve ``runner``'s live flight to browsers from a child process.

    Parameters
    ----------
    runner : Runner
        ``groundstation.mission.runner.Runner`` (``submit``, ``now``, ``subscribe``; ``drone`` with a
        frame buffer ``drone.video`` for the video, or frames through ``subscribe(on_frame=...)``).
    folder : path
        The flight folder: the child reads ``flight.jsonl`` and the pictures from it.
    host, port, token
        As for :class:`~groundstation.view.server.ViewServer`.
    nice : int
        How much nicer than this process the server runs (0-19).
    """

    def __init__(self, runner, folder, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 token: str | None = None, nice: int = SERVER_NICE):
        from .server import is_loopback

        for name in ("submit", "now"):
            if not callable(getattr(runner, name, None)):
                raise ValueError(f"runner: {runner!r} has no {name}() (see groundstation.mission.runner.Runner)")
        if not isinstance(host, str) or not host:
            raise ValueError(f"host: {host!r} is not an address")
        check_range(port, "port", 0, 65535)
        if token is None and not is_loopback(host):
            raise ValueError(f"token: the dashboard on {host} is reachable from other machines: a token is required")
        if token is not None and (not isinstance(token, str) or len(token) < 8):
            raise ValueError("token: at least 8 characters")
        self.runner = runner
        self.folder = os.fspath(folder)
        self.host, self.port, self.token = host, int(port), token
        self.nice = int(check_range(nice, "nice", 0, 19))
        self.counters: dict = {}     # the child's (ViewServer.counters, the view's as view_*): about 1 s old, final after stop
        self.published = 0           # frames copied for the child
        self.publish_s = 0.0         # this process's time spent getting and copying them
        self.commands = 0
        self.frame_errors = 0
        self.quiet = False           # the child holds the page while the vision works
        self._proc = None
        self._control = self._frames = None
        self._memory = None
        self._threads: list = []
        self._stopping = threading.Event()
        self._control_lock = threading.Lock()
        self._stopped_reply = threading.Event()
        self._pushed = None                      # (image, capture) from on_frame, without a frame buffer
        self._pushed_cond = threading.Condition()
        self._unsubscribe = None

    # -- life --------------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The page's address, with the token when there is one."""
        from .server import page_url

        return page_url(self.host, self.port, self.token)

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def start(self, timeout: float = START_TIMEOUT_S) -> "ViewProcess":
        """Start the child and wait until it listens; ``GroundStationError`` when it cannot."""
        control, control_child = socket.socketpair()
        frames, frames_child = socket.socketpair()
        memory_fd = _shared_memory_fd()
        try:
            os.ftruncate(memory_fd, SHARED_BYTES)
            self._memory = mmap.mmap(memory_fd, SHARED_BYTES)
            FRAME_HEADER.pack_into(self._memory, 0, 0, 0, 0, math.nan, math.nan, 0.0, 1.0)
            fds = (control_child.fileno(), frames_child.fileno(), memory_fd)
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "groundstation.view.server_process", *map(str, fds)],
                pass_fds=fds, stdin=subprocess.DEVNULL, close_fds=True)
        except OSError as exc:
            for s in (control, control_child, frames, frames_child):
                s.close()
            raise GroundStationError(f"the dashboard's process cannot start: {exc.strerror or exc}") from None
        finally:
            os.close(memory_fd)
        control_child.close()
        frames_child.close()
        self._control, self._frames = control, frames
        drone = getattr(self.runner, "drone", None)
        latency = getattr(getattr(drone, "selector", None), "latency", None)
        rate = getattr(getattr(self.runner, "clock", None), "rate", 1.0)
        config = {"folder": self.folder, "host": self.host, "port": self.port, "token": self.token,
                  "nice": self.nice, "video_latency_s": latency if isinstance(latency, (int, float)) else 0.0,
                  "rate": rate if isinstance(rate, (int, float)) and rate > 0 else 1.0}
        reader = control.makefile("r", encoding="utf-8")
        deadline = time.monotonic() + timeout
        reply = None
        try:
            self._send(config)
            while reply is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                control.settimeout(left)
                line = reader.readline()
                if not line:
                    break
                msg = _parse(line)
                if msg is not None and ("started" in msg or "error" in msg):
                    reply = msg
        except (OSError, socket.timeout):
            pass
        control.settimeout(None)
        if reply is None or "error" in reply:
            self._reader = reader
            self._kill()
            if reply is None and self._proc.returncode is not None and time.monotonic() < deadline:
                raise GroundStationError(f"the dashboard's process ended as it started (exit status "
                                         f"{self._proc.returncode}; its message above)")
            if reply is None:
                raise GroundStationError(f"the dashboard's process did not start within {timeout:g} s")
            raise GroundStationError(str(reply["error"]))
        self.port = int(reply["started"])
        self._reader = reader
        for target, name in ((self._control_loop, "view-control"), (self._frames_loop, "view-frames")):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)
        log.info("view: dashboard process %d listening on %s:%d%s", self._proc.pid, self.host, self.port,
                 " (token required)" if self.token else "")
        return self

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> None:
        """Stop the child (its counters come back into :attr:`counters`); idempotent."""
        if self._proc is None or self._stopping.is_set():
            return
        self._stopping.set()
        try:
            self._send({"stop": True})
        except OSError:
            pass
        self._stopped_reply.wait(timeout)
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout)
        self._close()

    def __enter__(self) -> "ViewProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _kill(self) -> None:
        self._stopping.set()
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
        if self._proc is not None:
            self._proc.wait(STOP_TIMEOUT_S)
        self._close()

    def _close(self) -> None:
        with self._pushed_cond:
            self._pushed_cond.notify_all()
        for s in (self._control, self._frames):
            if s is not None:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
        for th in self._threads:
            th.join(STOP_TIMEOUT_S)
        reader = getattr(self, "_reader", None)
        if reader is not None:
            reader.close()
        for s in (self._control, self._frames):
            if s is not None:
                s.close()
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        if self._memory is not None:
            self._memory.close()
            self._memory = None

    def _send(self, obj) -> None:
        data = (json.dumps(obj) + "\n").encode()
        with self._control_lock:
            self._control.sendall(data)

    # -- the child's messages: commands, video wanted or not, counters ------------------------------
    def _control_loop(self) -> None:
        try:
            for line in self._reader:
                msg = _parse(line)
                if msg is None:
                    continue
                if "command" in msg:
                    self._command(msg["command"])
                elif "want_frames" in msg:
                    self._want_frames(bool(msg["want_frames"]))
                elif "quiet" in msg:
                    self.quiet = bool(msg["quiet"])
                elif "counters" in msg and isinstance(msg["counters"], dict):
                    self.counters = msg["counters"]
                    if msg.get("final"):
                        self._stopped_reply.set()
        except (OSError, ValueError):
            pass    # the child is gone: the flight goes on without its page
        finally:
            self._stopped_reply.set()
            self._want_frames(False)
            if not self._stopping.is_set():
                log.warning("view: the dashboard's process ended; the flight goes on without it")

    def _command(self, name) -> None:
        from ..mission.events import Operator

        if name not in COMMANDS:
            return      # the child checked it already: a child that sends anything else is not obeyed
        try:
            self.runner.submit(Operator(self.runner.now(), name))
            self.commands += 1
        except Exception as exc:  # noqa: BLE001 - the flight refused it; the log says so
            log.warning("view: command %r not submitted: %s: %s", name, type(exc).__name__, exc)

    def _want_frames(self, on: bool) -> None:
        """Frames pushed by the runner (no frame buffer): subscribed only while a browser watches."""
        if self._buffer() is not None or not callable(getattr(self.runner, "subscribe", None)):
            return
        if on and self._unsubscribe is None:
            self._unsubscribe = self.runner.subscribe(on_frame=self._on_frame)
        elif not on and self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None

    def _on_frame(self, image, capture=None) -> None:
        with self._pushed_cond:     # a reference only, on the runner's thread
            self._pushed = (image, capture)
            self._pushed_cond.notify_all()

    # -- video ---------------------------------------------------------------------------------------
    def _buffer(self):
        video = getattr(getattr(self.runner, "drone", None), "video", None)
        return video if callable(getattr(video, "latest", None)) and callable(getattr(video, "wait_for", None)) else None

    def _frames_loop(self) -> None:
        last = None
        try:
            while not self._stopping.is_set():
                data = self._frames.recv(64)
                if not data:
                    return
                if REQUEST not in data:
                    continue
                try:
                    got, last = self._next_frame(last)
                except Exception as exc:  # noqa: BLE001 - a frame that cannot be had is a frame not shown
                    got = False
                    self.frame_errors += 1
                    if self.frame_errors in (1, 100):
                        log.warning("view: a video frame for the dashboard failed: %s: %s", type(exc).__name__, exc)
                self._frames.sendall(READY if got else NONE)
        except OSError:
            return

    def _next_frame(self, last):
        """Wait for a frame newer than ``last`` and copy it into the shared memory; ``(copied, key)``."""
        buffer = self._buffer()
        if buffer is not None:
            def newer(frames):
                return bool(frames) and frames[-1].frame_number != last
            if not buffer.wait_for(newer, FRAME_WAIT_S):
                return False, last
            frame = buffer.latest()
            t0 = time.perf_counter()
            try:
                image = frame.image
            except GroundStationError:
                return False, frame.frame_number
            capture = None
            selector = getattr(self.runner.drone, "selector", None)
            if selector is not None:
                local = selector.capture_time(frame.timestamp_ms)
                capture = None if local is None else self.runner.to_mission(local)
            self._publish(image, capture)
            self.publish_s += time.perf_counter() - t0
            return True, frame.frame_number
        with self._pushed_cond:
            if self._pushed is None or self._pushed is last:
                self._pushed_cond.wait(FRAME_WAIT_S)
            pushed = self._pushed
        if pushed is None or pushed is last:
            return False, last
        t0 = time.perf_counter()
        self._publish(*pushed)
        self.publish_s += time.perf_counter() - t0
        return True, pushed

    def _publish(self, image, capture) -> None:
        import numpy as np

        h, w = image.shape[:2]
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8 or h * w * 3 > MAX_FRAME_BYTES:
            return
        memory = self._memory
        seq = FRAME_HEADER.unpack_from(memory, 0)[0]
        try:
            now = float(self.runner.now())
        except Exception:  # noqa: BLE001 - a clock not started yet: the child uses the records' time
            now = math.nan
        rate = getattr(getattr(self.runner, "clock", None), "rate", 1.0)
        struct.pack_into("<Q", memory, 0, seq + 1)      # odd: being written
        np.frombuffer(memory, np.uint8, h * w * 3, FRAME_OFFSET).reshape(h, w, 3)[...] = image
        FRAME_HEADER.pack_into(memory, 0, seq + 2, h, w, math.nan if capture is None else float(capture), now,
                               time.monotonic(), float(rate) if isinstance(rate, (int, float)) else 1.0)
        self.published += 1


def read_frame(memory):
    """``(seq, image, capture, now, monotonic, rate)`` from the shared memory, or None while it is
    being written or empty (the child's side)."""
    import numpy as np

    seq, h, w, capture, now, mono, rate = FRAME_HEADER.unpack_from(memory, 0)
    if seq == 0 or seq % 2 or not 0 < h * w * 3 <= MAX_FRAME_BYTES:
        return None
    image = np.frombuffer(memory, np.uint8, h * w * 3, FRAME_OFFSET).reshape(h, w, 3).copy()
    if FRAME_HEADER.unpack_from(memory, 0)[0] != seq:
        return None     # overwritten meanwhile
    return (seq, image, None if math.isnan(capture) else capture, None if math.isnan(now) else now, mono, rate)


def _shared_memory_fd() -> int:
    """A file descriptor for memory shared with the child: anonymous memory where the system has it
    (Linux), else an unlinked temporary file."""
    if hasattr(os, "memfd_create"):
        return os.memfd_create("groundstation-view", 0)
    fd, path = tempfile.mkstemp(prefix="groundstation-view-")
    os.unlink(path)
    return fd


def _parse(line: str):
    try:
        msg = json.loads(line)
    except ValueError:
        return None
    return msg if isinstance(msg, dict) else None
