"""The serial link to the Nano through the XBee USB adapter (pyserial).

``Link(port)`` opens a serial port or a pyserial URL (``loop://`` in unit tests), decodes the byte
stream with :class:`groundstation.protocol.StreamDecoder` in a reader thread and hands out every
message as a :class:`Received` (the message and its ``time.monotonic()`` arrival time)::

    with Link("/dev/ttyUSB0") as link:
        link.send_command(SetMode(mode=OpMode.ACTIVE))      # waits for ACK, retries, raises
        for item in link.messages(timeout=10):
            print(item.arrival, describe(item.message))

What it takes care of:

- the port vanishing (USB adapter pulled out, a pty closed): the link says so in ``status`` and
  reopens the same port with a growing back-off until it comes back or the link is closed;
- commands: every one is signed (protocol/SPEC.md section 11) with the ``signer`` given, else with
  the key file (``groundstation.signing``; a missing key file raises ``KeyFileError`` saying to
  pair); each attempt is a new frame (new SEQ, new timestamp); the first ACK or NACK naming one of the
  attempts ends the wait; NACK raises :class:`~groundstation.errors.CommandRefused`, no answer
  after the retries raises :class:`~groundstation.errors.LinkError`;
- TRIGGER copies (the Nano sends each one ``TRIGGER_REPEAT`` times): only the first of each
  (index, time_ms) is handed out;
- the Nano's clock: ``nano_to_local(time_ms)`` estimates the local monotonic time of a Nano
  time from the smallest observed delay;
- a Nano speaking another protocol version or layout: :class:`~groundstation.errors.ProtocolError`
  with what to do, from ``messages()``, ``get()`` and ``send_command()``.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import queue
import threading
import time

import serial

from . import signing
from .errors import CommandRefused, LinkError, ProtocolError
from .protocol import (
    BAUD_DEFAULT,
    Ack,
    Boot,
    Encoder,
    Health,
    KeyState,
    Nack,
    NackReason,
    StreamDecoder,
    Trigger,
)

# How long the Nano's clock estimate trusts an old minimum delay: long enough to see a quiet
# moment of the radio, short enough that a ceramic resonator's drift (up to 0.5 %) stays small.
CLOCK_WINDOW_S = 10.0
TRIGGER_MEMORY = 64
_CLOSED = object()


class LinkStatus(enum.Enum):
    CLOSED = "closed"
    CONNECTED = "connected"
    LOST = "lost"  # the port went away; reopening with back-off


@dataclasses.dataclass(frozen=True)
class Received:
    """A message from the Nano and the local ``time.monotonic()`` at which its last byte was read."""

    message: object
    arrival: float


def _open_port(port: str, baudrate: int, read_timeout: float):
    try:
        if "://" in port:
            return serial.serial_for_url(port, baudrate=baudrate, timeout=read_timeout)
        return serial.Serial(port, baudrate=baudrate, timeout=read_timeout, exclusive=True)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise LinkError(
            f"cannot open {port}: {exc}; is the XBee USB adapter plugged in, and is the port right?"
        ) from None


class Link:
    """A running link to the Nano (see the module's documentation).

    Parameters
    ----------
    url_or_port : str
        ``/dev/ttyUSB0``, a pty path, or a pyserial URL such as ``loop://``.
    baudrate : int
        The XBee's rate, 57600 by default.
    on_message : callable, optional
        Called from the reader thread with each :class:`Received`, in addition to the queue.
    on_status : callable, optional
        Called from the reader thread with ``(status, text)`` when the link is lost or back.
    reopen : bool
        Reopen the port when it goes away (default). Without it the link closes.
    backoff : (float, float)
        First and longest wait between reopening attempts, in seconds. The longest is short
        (0.5 s): trying to open a missing port costs nothing, and every second the link stays
        down after the adapter is back is a second of triggers missed in flight.
    open_port : callable, optional
        ``open_port(port, baudrate, read_timeout) -> serial object``; tests use it to inject ports.
    signer : groundstation.signing.Signer, optional
        Signs every command. Default: one made from ``key_file`` at the first command.
    key_file : path, optional
        The link key file (default :func:`groundstation.signing.default_key_path`).
    """

    def __init__(self, url_or_port: str, baudrate: int = BAUD_DEFAULT, *, on_message=None,
                 on_status=None, reopen: bool = True, backoff=(0.05, 0.5), read_timeout: float = 0.02,
                 open_port=_open_port, queue_size: int = 100000, signer=None, key_file=None):
        if not isinstance(url_or_port, str) or not url_or_port:
            raise ValueError(f"url_or_port: expected a port name or URL, got {url_or_port!r}")
        if not isinstance(baudrate, int) or baudrate <= 0:
            raise ValueError(f"baudrate: {baudrate!r} is not a positive integer")
        self.port = url_or_port
        self.baudrate = baudrate
        self.on_message = on_message
        self.on_status = on_status
        self.reopen = reopen
        self.backoff = backoff
        self.read_timeout = read_timeout
        self._open_port = open_port
        self.decoder = StreamDecoder()
        self._encoder = Encoder()
        self._queue: queue.Queue = queue.Queue(queue_size)
        self._serial = None
        self._write_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._answers: dict[int, object] = {}   # downlink seq -> ACK/NACK answering it
        self._answer_cond = threading.Condition(self._state_lock)
        self._waiting: set[int] = set()
        self._triggers = collections.OrderedDict()
        self._delays = collections.deque()       # (nano_s, arrival - nano_s) for the clock estimate
        self._stop = threading.Event()
        self._thread = None
        self.status = LinkStatus.CLOSED
        self.status_text = "not opened"
        self.problem: str | None = None
        self.last_error: str | None = None
        self.counters = {"trigger_copies": 0, "reopens": 0, "bytes_in": 0, "bytes_out": 0,
                         "commands": 0, "retries": 0, "queue_overflow": 0}
        self.last_boot: Boot | None = None
        self.last_health: Health | None = None
        self.signer = signer
        self.key_file = key_file

    # ------------------------------------------------------------------------------------------
    def open(self) -> "Link":
        """Opens the port (``LinkError`` when it cannot) and starts the reader thread."""
        if self._thread is not None:
            return self
        self._serial = self._open_port(self.port, self.baudrate, self.read_timeout)
        self._set_status(LinkStatus.CONNECTED, f"{self.port} open at {self.baudrate} baud")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"link {self.port}", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        self._thread = None
        self._close_serial()
        self._set_status(LinkStatus.CLOSED, "closed")
        try:
            self._queue.put_nowait(_CLOSED)
        except queue.Full:
            pass

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    def _close_serial(self):
        s, self._serial = self._serial, None
        if s is not None:
            try:
                s.close()
            except (serial.SerialException, OSError):
                pass

    def _set_status(self, status: LinkStatus, text: str):
        changed = status != self.status or text != self.status_text
        self.status, self.status_text = status, text
        if changed and self.on_status is not None:
            self.on_status(status, text)

    # ------------------------------------------------------------------------------------------
    def _run(self):
        while not self._stop.is_set():
            s = self._serial
            if s is None:
                if not self._reconnect():
                    return
                continue
            try:
                data = s.read(max(1, s.in_waiting))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                # TypeError/AttributeError: pyserial's own state after the fd died under it
                if self._stop.is_set():
                    return
                self._close_serial()
                self._set_status(LinkStatus.LOST, f"{self.port} lost ({exc}); reopening")
                if not self.reopen:
                    self._set_status(LinkStatus.CLOSED, f"{self.port} lost ({exc})")
                    self._queue.put(_CLOSED)
                    return
                continue
            if data:
                self._handle_bytes(data, time.monotonic())

    def _reconnect(self) -> bool:
        wait = self.backoff[0]
        while not self._stop.wait(wait):
            try:
                self._serial = self._open_port(self.port, self.baudrate, self.read_timeout)
            except LinkError as exc:
                self.last_error = str(exc)  # the status line stays as it is: one line per loss
                wait = min(wait * 2, self.backoff[1])
                continue
            self.counters["reopens"] += 1
            self._set_status(LinkStatus.CONNECTED, f"{self.port} open again")
            return True
        return False

    def _handle_bytes(self, data: bytes, arrival: float):
        for message in self.decoder.feed(data):
            self._handle_message(message, arrival)
        # counted once the messages are queued: a reader that saw the count sees the messages
        self.counters["bytes_in"] += len(data)
        if self.problem is None:
            problem = self.decoder.compatibility_problem
            if problem:
                self.problem = problem
                with self._answer_cond:
                    self._answer_cond.notify_all()

    def _handle_message(self, message, arrival: float):
        if isinstance(message, Boot):
            # the Nano restarted: its clock and its trigger times begin again
            self.last_boot = message
            self._triggers.clear()
            self._delays.clear()
            if self.signer is not None:
                self.signer.note_boot()
        if isinstance(message, Health):
            self.last_health = message
            if self.signer is not None:
                self.signer.note_health(message)
        time_ms = getattr(message, "time_ms", None)
        if time_ms is not None:
            self._note_delay(time_ms / 1000.0, arrival)
        if isinstance(message, Trigger):
            key = (message.index, message.time_ms)
            if key in self._triggers:
                self.counters["trigger_copies"] += 1
                return
            self._triggers[key] = True
            while len(self._triggers) > TRIGGER_MEMORY:
                self._triggers.popitem(last=False)
        if isinstance(message, (Ack, Nack)):
            with self._answer_cond:
                if message.cmd_seq in self._waiting and message.cmd_seq not in self._answers:
                    self._answers[message.cmd_seq] = message
                    self._answer_cond.notify_all()
        item = Received(message, arrival)
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.counters["queue_overflow"] += 1
        if self.on_message is not None:
            self.on_message(item)

    def _note_delay(self, nano_s: float, arrival: float):
        delays = self._delays
        delays.append((nano_s, arrival - nano_s))
        while delays and delays[0][0] < nano_s - CLOCK_WINDOW_S:
            delays.popleft()

    # ------------------------------------------------------------------------------------------
    def nano_to_local(self, time_ms: int) -> float:
        """Estimated local ``time.monotonic()`` of the Nano time ``time_ms`` (since its last boot).

        The Nano's clock offset is taken from the message that arrived with the smallest delay in
        the last ``CLOCK_WINDOW_S`` seconds of Nano time: the estimate is late by that minimum
        transmission time (a frame at 57600 baud, a few ms), never early.
        """
        if not self._delays:
            raise LinkError("no message from the Nano yet: its clock is unknown")
        offset = min(d for _, d in list(self._delays))
        return time_ms / 1000.0 + offset

    def _check_problem(self):
        if self.problem:
            raise ProtocolError(self.problem)

    def get(self, timeout: float | None = None) -> Received | None:
        """The next message, or None when none came within ``timeout`` seconds or the link closed."""
        self._check_problem()
        try:
            item = self._queue.get(timeout=timeout)
        except queue.Empty:
            return None
        if item is _CLOSED:
            self._queue.put(_CLOSED)
            return None
        self._check_problem()
        return item

    def messages(self, timeout: float | None = None):
        """Yields each :class:`Received` until the link closes, or until ``timeout`` seconds pass."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return
            item = self.get(timeout=0.2 if left is None else min(left, 0.2))
            if item is None:
                if self.status == LinkStatus.CLOSED and self._thread is None:
                    return
                if self.status == LinkStatus.CLOSED and not self.reopen:
                    return
                continue
            yield item

    def wait_for(self, kind, timeout: float = 5.0, predicate=None) -> Received:
        """The next message of class ``kind`` (and ``predicate(message)``); LinkError on timeout."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkError(f"no {kind.NAME} from the Nano within {timeout:g} s ({self.status_text})")
            item = self.get(timeout=min(left, 0.2))
            if item is not None and isinstance(item.message, kind) and (predicate is None or predicate(item.message)):
                return item

    def drain(self) -> list[Received]:
        """Everything queued now."""
        out = []
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return out
            if item is _CLOSED:
                self._queue.put(_CLOSED)
                return out
            out.append(item)

    # ------------------------------------------------------------------------------------------
    def send(self, message) -> int:
        """Sends one downlink frame; returns its SEQ. ``LinkError`` when the port is not there."""
        with self._write_lock:
            if self.signer is None:
                self.signer = signing.Signer.from_key_file(self.key_file)  # KeyFileError: pair first
                if self.last_health is not None:
                    self.signer.note_health(self.last_health)
            seq = self._encoder.next_seq
            frame = self.signer.encode(message, seq)
            self._encoder.next_seq = (seq + 1) & 0xFF
            s = self._serial
            if s is None:
                raise LinkError(f"cannot send {message.NAME}: {self.status_text}")
            try:
                s.write(frame)
                s.flush()
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                raise LinkError(f"cannot send {message.NAME} on {self.port}: {exc}") from None
            self.counters["bytes_out"] += len(frame)
            return seq

    def send_command(self, message, timeout: float = 0.5, retries: int = 3):
        """Sends a downlink command and waits for its ACK; returns the ACK message.

        Each attempt waits ``timeout`` seconds; ``retries`` more attempts follow the first. Raises
        ``CommandRefused`` (with ``.nack``) when the Nano answers NACK, ``LinkError`` when no answer
        came, ``ProtocolError`` when the Nano speaks another protocol.
        """
        if timeout <= 0:
            raise ValueError(f"timeout: {timeout!r} is not positive")
        if not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries: {retries!r} is not a non-negative integer")
        self._check_problem()
        self.counters["commands"] += 1
        seqs = []
        try:
            for attempt in range(retries + 1):
                if attempt:
                    self.counters["retries"] += 1
                deadline = time.monotonic() + timeout
                try:
                    seq = self.send(message)
                except LinkError:
                    seq = None  # the port is away: wait this attempt out, it may come back
                with self._answer_cond:
                    if seq is not None:
                        seqs.append(seq)
                        self._waiting.add(seq)
                    while True:
                        answer = next((self._answers[s] for s in seqs if s in self._answers), None)
                        if answer is not None or self.problem:
                            break
                        left = deadline - time.monotonic()
                        if left <= 0:
                            break
                        self._answer_cond.wait(left)
                self._check_problem()
                if answer is None:
                    continue
                if answer.cmd_msgid != message.ID:
                    raise LinkError(f"the Nano answered {message.NAME} for another command (id {answer.cmd_msgid})")
                if isinstance(answer, Nack):
                    try:
                        reason = NackReason(answer.reason).name
                    except ValueError:
                        reason = str(answer.reason)
                    exc = CommandRefused(f"the Nano refused {message.NAME}: {reason}")
                    exc.nack = answer
                    raise exc
                return answer
        finally:
            with self._answer_cond:
                for s in seqs:
                    self._waiting.discard(s)
                    self._answers.pop(s, None)
        raise LinkError(
            f"no ACK for {message.NAME} after {retries + 1} attempts of {timeout:g} s ({self.status_text})"
            f"{self._signing_hint()}"
        )

    def _signing_hint(self) -> str:
        """Why the Nano may have ignored the commands, from its last HEALTH (it never answers them)."""
        h = self.last_health
        if h is None:
            return ""
        if h.key_state == KeyState.NONE:
            return f"; the Nano has no link key: {signing.PAIR_HINT}"
        if h.rx_bad_signature:
            where = self.signer.path if self.signer is not None and self.signer.path else "this ground station's key"
            return (f"; the Nano refused {h.rx_bad_signature} badly signed command(s) since its boot: unless a "
                    f"stranger sent them, its key differs from {where}: {signing.PAIR_HINT}")
        return ""

    @property
    def stats(self) -> dict:
        """The decoder's counters (frames_ok, crc_errors, lost, ...) and the link's own."""
        return {**self.decoder.stats, **self.counters}
