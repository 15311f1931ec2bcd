"""The serial port to the XBee USB adapter (pyserial): open, read, write, reopen; nothing else.

The port may vanish in flight (the USB adapter pulled out, a pty closed): ``read`` then raises
:class:`PortLost`, and :meth:`SerialTransport.reopen` tries the same port again with a growing
back-off until it comes back or the caller gives up. What the bytes mean is the session's job
(``session.py``); waiting for answers is the commander's (``commander.py``).
"""

from __future__ import annotations

import enum
import logging
import threading

import serial

from ..errors import LinkError
from ..protocol import BAUD_DEFAULT

log = logging.getLogger(__name__)


class LinkStatus(enum.Enum):
    CLOSED = "closed"
    CONNECTED = "connected"
    LOST = "lost"  # the port went away; reopening with back-off


class PortLost(LinkError):
    """The port went away under a read or a write."""


def open_serial(port: str, baudrate: int, read_timeout: float):
    """A pyserial port for a device path or a pyserial URL (``loop://``); ``LinkError`` when it cannot."""
    try:
        if "://" in port:
            return serial.serial_for_url(port, baudrate=baudrate, timeout=read_timeout)
        return serial.Serial(port, baudrate=baudrate, timeout=read_timeout, exclusive=True)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise LinkError(
            f"cannot open {port}: {exc}; is the XBee USB adapter plugged in, and is the port right?"
        ) from None


# What pyserial raises when the device dies under it: TypeError/AttributeError are its own state
# after the file descriptor went away.
_PORT_ERRORS = (serial.SerialException, OSError, TypeError, AttributeError)


class SerialTransport:
    """One serial port, reopened when it goes away.

    Parameters
    ----------
    port : str or serial-like object
        ``/dev/ttyUSB0``, a pty path, a pyserial URL such as ``loop://``, or an object with
        ``read(n)``, ``write(data)``, ``in_waiting`` and ``close()`` (already open; it cannot be
        reopened, so losing it closes the transport).
    baudrate : int
        The XBee's rate, 57600 by default.
    read_timeout : float
        Seconds one ``read`` waits for a byte.
    backoff : (float, float)
        First and longest wait between reopening attempts, in seconds. The longest is short
        (0.5 s): trying to open a missing port costs nothing, and every second the link stays
        down after the adapter is back is a second of triggers missed in flight.
    open_port : callable
        ``open_port(port, baudrate, read_timeout) -> serial object``; tests inject ports with it.
    on_status : callable, optional
        ``on_status(status, text)`` when the port is opened, lost, back or closed.
    reopen : bool
        Reopen a lost port (default); without it a lost port closes the transport.
    """

    def __init__(self, port, baudrate: int = BAUD_DEFAULT, *, read_timeout: float = 0.02,
                 backoff=(0.05, 0.5), open_port=open_serial, on_status=None, reopen: bool = True):
        if isinstance(port, str):
            if not port:
                raise ValueError("port: expected a port name or URL, got ''")
            self.name = port
            self._given = None
        elif all(hasattr(port, a) for a in ("read", "write", "close")):
            self.name = getattr(port, "name", None) or getattr(port, "port", None) or type(port).__name__
            self._given = port
        else:
            raise ValueError(f"port: expected a port name, a URL or a serial port object, got {port!r}")
        if not isinstance(baudrate, int) or isinstance(baudrate, bool) or baudrate <= 0:
            raise ValueError(f"baudrate: {baudrate!r} is not a positive integer")
        self.baudrate = baudrate
        self.read_timeout = read_timeout
        self.backoff = backoff
        self._open_port = open_port
        self.on_status = on_status
        self._reopen = bool(reopen)
        self._serial = None
        self._write_lock = threading.Lock()
        self.status = LinkStatus.CLOSED
        self.status_text = "not opened"
        self.last_error: str | None = None
        self.counters = {"reopens": 0, "bytes_out": 0}

    @property
    def can_reopen(self) -> bool:
        """True when a lost port is tried again (a port given by name, ``reopen`` not turned off)."""
        return self._reopen and self._given is None

    @property
    def is_open(self) -> bool:
        return self._serial is not None

    def _set_status(self, status: LinkStatus, text: str) -> None:
        changed = status != self.status or text != self.status_text
        self.status, self.status_text = status, text
        if changed:
            log.log(logging.WARNING if status is LinkStatus.LOST else logging.INFO, "link: %s", text)
        if changed and self.on_status is not None:
            self.on_status(status, text)

    def open(self) -> "SerialTransport":
        """Opens the port; ``LinkError`` naming it when it cannot."""
        if self._serial is None:
            if self._given is not None:
                self._serial = self._given
            else:
                self._serial = self._open_port(self.name, self.baudrate, self.read_timeout)
            self._set_status(LinkStatus.CONNECTED, f"{self.name} open at {self.baudrate} baud")
        return self

    def close(self) -> None:
        self._close_serial()
        self._set_status(LinkStatus.CLOSED, "closed")

    def _close_serial(self) -> None:
        s, self._serial = self._serial, None
        if s is not None:
            try:
                s.close()
            except _PORT_ERRORS:
                pass

    def lost(self, exc) -> None:
        """The port failed under us: close it and say so (``reopen`` follows, if it can)."""
        self._close_serial()
        if self.can_reopen:
            self._set_status(LinkStatus.LOST, f"{self.name} lost ({exc}); reopening")
        else:
            self._set_status(LinkStatus.CLOSED, f"{self.name} lost ({exc})")

    def read(self) -> bytes:
        """What is waiting (at least one byte, or ``b''`` after ``read_timeout``).

        ``PortLost`` when the port failed: it is then closed and the status says so."""
        s = self._serial
        if s is None:
            raise PortLost(f"{self.name}: {self.status_text}")
        try:
            return s.read(max(1, s.in_waiting))
        except _PORT_ERRORS as exc:
            self.lost(exc)
            raise PortLost(f"{self.name} lost ({exc})") from None

    def write(self, frame: bytes, what: str = "a frame") -> None:
        """Writes one frame; ``LinkError`` when the port is not there."""
        with self._write_lock:
            s = self._serial
            if s is None:
                raise LinkError(f"cannot send {what}: {self.status_text}")
            try:
                s.write(frame)
                s.flush()
            except _PORT_ERRORS as exc:
                raise LinkError(f"cannot send {what} on {self.name}: {exc}") from None
            self.counters["bytes_out"] += len(frame)

    def reopen(self, stop: threading.Event) -> bool:
        """Tries the port again with back-off until it opens (True) or ``stop`` is set (False)."""
        if not self.can_reopen:
            return False
        wait = self.backoff[0]
        while not stop.wait(wait):
            try:
                self._serial = self._open_port(self.name, self.baudrate, self.read_timeout)
            except LinkError as exc:
                if self.last_error != str(exc):
                    log.debug("link: reopening %s failed (%s); next try in %.2f s", self.name, exc, wait)
                self.last_error = str(exc)  # the status line stays as it is: one line per loss
                wait = min(wait * 2, self.backoff[1])
                continue
            self.counters["reopens"] += 1
            self._set_status(LinkStatus.CONNECTED, f"{self.name} open again")
            return True
        return False
