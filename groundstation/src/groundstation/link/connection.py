"""``Link``: the three parts of the link joined by one reader thread.

``Link(port)`` opens a :class:`~.transport.SerialTransport`, reads it on a thread, feeds what it
reads to the :class:`~.session.Session` (pure decoding) and queues every message as a
:class:`~.session.Received`; ACK and NACK also go to the :class:`~.commander.Commander`::

    with Link("/dev/ttyUSB0") as link:
        link.commander.send(SetMode(mode=OpMode.ACTIVE)).check()    # ACK, or raises
        for item in link.messages(timeout=10):
            print(item.arrival, describe(item.message))

A Nano speaking another protocol version or layout is a :class:`~groundstation.errors.ProtocolError`
with what to do, from ``messages()``, ``get()`` and ``commander.send(...).check()``.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

from ..errors import LinkError, ProtocolError
from ..protocol import BAUD_DEFAULT
from .commander import Commander
from .session import Received, Session
from .transport import LinkStatus, PortLost, SerialTransport, open_serial

log = logging.getLogger(__name__)

_CLOSED = object()


class Link:
    """A running link to the Nano (see the module's documentation).

    Parameters
    ----------
    port : str or serial-like object
        ``/dev/ttyUSB0``, a pty path, a pyserial URL such as ``loop://``, or an open port object.
    baudrate : int
        The XBee's rate, 57600 by default.
    on_message : callable, optional
        Called from the reader thread with each :class:`Received`, in addition to the queue.
    on_status : callable, optional
        Called with ``(status, text)`` when the port is opened, lost, back or closed.
    reopen : bool
        Reopen the port when it goes away (default). Without it the link closes.
    backoff, read_timeout, open_port
        See :class:`~.transport.SerialTransport`.
    clock_rate : float
        Nano seconds per local second (1 for real hardware; see ``groundstation.clock``).
    signer, key_file
        What signs the commands (see :class:`~.commander.Commander`): a
        :class:`groundstation.signing.Signer`, else the key file's key.
    """

    def __init__(self, port, baudrate: int = BAUD_DEFAULT, *, on_message=None, on_status=None,
                 reopen: bool = True, backoff=(0.05, 0.5), read_timeout: float = 0.02,
                 open_port=open_serial, queue_size: int = 100000, clock_rate: float = 1.0, signer=None,
                 key_file=None):
        self.transport = SerialTransport(port, baudrate, read_timeout=read_timeout, backoff=backoff,
                                         open_port=open_port, on_status=on_status, reopen=reopen)
        self.session = Session(clock_rate=clock_rate)
        self.commander = Commander(self.transport.write, problem=lambda: self.session.problem,
                                   status=lambda: self.transport.status_text, signer=signer, key_file=key_file)
        self.port = self.transport.name
        self.on_message = on_message
        self._queue: queue.Queue = queue.Queue(queue_size)
        self._stop = threading.Event()
        self._thread = None
        self._problem_seen = False
        self.overflow = 0

    # ------------------------------------------------------------------------------------------
    def open(self) -> "Link":
        """Opens the port (``LinkError`` when it cannot) and starts the reader thread."""
        if self._thread is not None:
            return self
        self.transport.open()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"link {self.port}", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        self._thread = None
        self.transport.close()
        self._put(_CLOSED)

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    @property
    def status(self) -> LinkStatus:
        return self.transport.status

    @property
    def status_text(self) -> str:
        return self.transport.status_text

    # ------------------------------------------------------------------------------------------
    def _run(self):
        while not self._stop.is_set():
            if not self.transport.is_open:
                if not self.transport.reopen(self._stop):
                    return
                continue
            try:
                data = self.transport.read()
            except PortLost:
                if self._stop.is_set():
                    return
                if not self.transport.can_reopen:   # the status already says CLOSED, and why
                    self._put(_CLOSED)
                    return
                continue
            if data:
                self._handle(data, time.monotonic())

    def _handle(self, data: bytes, arrival: float) -> None:
        for item in self.session.feed(data, arrival):
            self.commander.deliver(item.message)
            self._put(item)
            if self.on_message is not None:
                self.on_message(item)
        if not self._problem_seen and self.session.problem:
            self._problem_seen = True
            self.commander.wake()

    def _put(self, item) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.overflow += 1
            if self.overflow in (1, 10, 100) or self.overflow % 1000 == 0:
                log.warning("link: the message queue is full (nobody reads it); %d messages dropped",
                            self.overflow)

    # ------------------------------------------------------------------------------------------
    def _check_problem(self):
        problem = self.session.problem
        if problem:
            raise ProtocolError(problem)

    def get(self, timeout: float | None = None) -> Received | None:
        """The next message, or None when none came within ``timeout`` seconds or the link closed."""
        self._check_problem()
        try:
            item = self._queue.get(timeout=timeout)
        except queue.Empty:
            return None
        if item is _CLOSED:
            self._put(_CLOSED)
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
                if self.status == LinkStatus.CLOSED and (self._thread is None or not self._thread.is_alive()):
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
                self._put(_CLOSED)
                return out
            out.append(item)

    @property
    def stats(self) -> dict:
        """The session's counters (frames_ok, crc_errors, lost, trigger_copies, bytes_in, ...), the
        commander's (commands, retries) and the port's (reopens, bytes_out)."""
        return {**self.session.stats, **self.commander.counters, **self.transport.counters,
                "queue_overflow": self.overflow}
