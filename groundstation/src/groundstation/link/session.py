"""The link's meaning, without any I/O: bytes in, messages out.

:class:`Session` is fed the bytes read from the port with their ``time.monotonic()`` arrival and
returns the messages they complete, as :class:`Received`. It

- decodes them (``groundstation.protocol.StreamDecoder``: CRC, framing, the sequence accounting of
  lost frames, a peer speaking another protocol version or layout);
- drops the copies of a TRIGGER (the Nano sends each one ``TRIGGER_REPEAT`` times): only the first
  of each (index, time_ms) comes out;
- keeps the Nano's clock: every stamped message is a sample of :class:`groundstation.clock.ClockOffset`,
  so that each :class:`Received` carries the estimated local time of its ``time_ms``
  (``local_time``), and :meth:`Session.nano_to_local` maps any Nano time; a BOOT starts the clock
  and the trigger memory again (the Nano restarted);
- remembers the last BOOT and CONFIG.

Tests drive it byte by byte with made-up arrival times.
"""

from __future__ import annotations

import collections
import dataclasses
import logging

from ..clock import ClockOffset
from ..errors import LinkError
from ..protocol import Boot, Config, StreamDecoder, Trigger

log = logging.getLogger(__name__)

#: Lost frames are logged as one summary line per this many local seconds at most, never per frame.
LOST_SUMMARY_S = 10.0

# How long the Nano's clock estimate trusts an old minimum delay: long enough to see a quiet
# moment of the radio, short enough that a ceramic resonator's drift (up to 0.5 %) stays small.
CLOCK_WINDOW_S = 10.0
# TRIGGER keys remembered for de-duplication: far more than the copies in flight at once.
TRIGGER_MEMORY = 64


@dataclasses.dataclass(frozen=True)
class Received:
    """A message from the Nano.

    Attributes
    ----------
    message : object
        The decoded message (``groundstation.protocol``).
    arrival : float
        Local ``time.monotonic()`` at which its last byte was read.
    local_time : float or None
        Estimated local ``time.monotonic()`` of the message's own ``time_ms`` (for a TRIGGER: the
        moment the Nano measured the distance); None for a message without a time.
    """

    message: object
    arrival: float
    local_time: float | None = None


class Session:
    """Decoding, TRIGGER de-duplication, sequence accounting and the Nano's clock (pure).

    Parameters
    ----------
    clock_rate : float
        Nano seconds per local second (1 for real hardware).
    window_s : float
        Window of the clock estimate, local seconds.
    """

    def __init__(self, *, clock_rate: float = 1.0, window_s: float = CLOCK_WINDOW_S):
        self.decoder = StreamDecoder()
        self.clock = ClockOffset(window_s, rate=clock_rate)
        self._triggers: collections.OrderedDict = collections.OrderedDict()
        self.counters = {"trigger_copies": 0, "bytes_in": 0}
        self.last_boot: Boot | None = None
        self.last_config: Config | None = None
        self._problem_logged: str | None = None
        self._lost_logged = 0
        self._lost_checked_at: float | None = None

    @property
    def problem(self) -> str | None:
        """Why the peer cannot be understood (another protocol version or layout), or None."""
        return self.decoder.compatibility_problem or None

    def feed(self, data: bytes, arrival: float) -> list[Received]:
        """The messages that ``data`` (read at local time ``arrival``) completes, copies dropped."""
        out = []
        for message in self.decoder.feed(data):
            item = self._accept(message, arrival)
            if item is not None:
                out.append(item)
        self.counters["bytes_in"] += len(data)
        if self._lost_checked_at is None or arrival - self._lost_checked_at >= LOST_SUMMARY_S:
            self._summarize(arrival)
        return out

    def _summarize(self, arrival: float) -> None:
        """One log line for the frames lost since the last summary and for a new protocol problem."""
        since = self._lost_checked_at
        self._lost_checked_at = arrival
        lost = self.decoder.stats["lost"]
        if lost > self._lost_logged:
            window = "" if since is None else f" in the last {arrival - since:.0f} s"
            log.warning("session: %d frames from the Nano lost%s (%d in all)", lost - self._lost_logged,
                        window, lost)
            self._lost_logged = lost
        problem = self.problem
        if problem and problem != self._problem_logged:
            log.error("session: %s", problem)
        self._problem_logged = problem

    def _accept(self, message, arrival: float) -> Received | None:
        if isinstance(message, Boot):
            # the Nano restarted: its clock and its trigger times begin again
            if self.last_boot is not None:
                log.warning("session: BOOT from the Nano: it restarted (its clock and triggers begin again)")
            else:
                log.info("session: BOOT from the Nano (it started)")
            self.last_boot = message
            self._summarize(arrival)  # a BOOT may carry another protocol: say so at once
            self._triggers.clear()
            self.clock.reset()
        elif isinstance(message, Config):
            self.last_config = message
        time_ms = getattr(message, "time_ms", None)
        local = None
        if time_ms is not None:
            self.clock.observe(time_ms / 1000.0, arrival)
            local = self.clock.to_local(time_ms / 1000.0)
        if isinstance(message, Trigger):
            key = (message.index, message.time_ms)
            if key in self._triggers:
                self.counters["trigger_copies"] += 1
                return None
            self._triggers[key] = True
            while len(self._triggers) > TRIGGER_MEMORY:
                self._triggers.popitem(last=False)
        return Received(message, arrival, local)

    def nano_to_local(self, time_ms: int) -> float:
        """Estimated local ``time.monotonic()`` of the Nano time ``time_ms`` (since its last boot).

        Late by the smallest transmission time seen in the window (a frame at 57600 baud, a few
        ms), never early. ``LinkError`` before the first message.
        """
        local = self.clock.to_local(time_ms / 1000.0)
        if local is None:
            raise LinkError("no message from the Nano yet: its clock is unknown")
        return local

    @property
    def stats(self) -> dict:
        """The decoder's counters (frames_ok, crc_errors, lost, ...) and the session's own."""
        return {**self.decoder.stats, **self.counters}
