"""Which video frame shows the scene at the moment of a LIDAR trigger (pure; times passed in).

Three clocks are involved: the Nano's (trigger ``time_ms``), the laptop's ``time.monotonic`` and the
drone's (PaVE ``timestamp``, milliseconds). ``groundstation.link`` maps Nano times to laptop times
(``Session.nano_to_local``); this module maps drone times to laptop times, both with the one
estimator of ``groundstation.clock``.

A frame's arrival time is ``capture + offset + delay``, where ``offset`` is the unknown difference
between the drone's clock and the laptop's, and ``delay`` (encoding, Wi-Fi, TCP) varies from frame to
frame but never drops below a floor, the stream latency. The smallest ``arrival - timestamp`` seen in
a sliding window is therefore ``offset + latency`` for the luckiest frame (the minimum-delay filter,
as in NTP): jitter only ever adds delay, so the minimum is a stable estimate while single arrival
times are not. Subtracting the latency (measured once per set-up, e.g. with ``hilrig.bench video``
against the simulated drone, or filming a clock) gives each frame's capture time on the laptop clock,
and the frame whose capture time is nearest the trigger is chosen. Taking the newest frame instead,
as the first paper did, is wrong by the whole latency: about 400 ms, 12 frames at 30 fps. That
selection stays available (:meth:`FrameSelector.newest`, ``MissionConfig.frame_selection =
"newest"``) so that the two can be flown side by side.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from ..clock import ClockOffset

WRAP_MS = 1 << 32
RESTART_BACKWARDS_MS = 1000   # a timestamp this far behind the newest one: the drone restarted
WINDOW_S = 30.0               # long enough to contain lucky frames, short against clock drift


class PaveClock:
    """The drone's PaVE clock on the laptop's: uint32 milliseconds made continuous across their
    wrap, a reboot of the drone detected, then :class:`groundstation.clock.ClockOffset` (the one
    minimum-delay estimator of the ground station) does the mapping.

    Parameters
    ----------
    window_s : float
        Length of the minimum-delay filter's window, laptop seconds.
    rate : float
        Drone seconds per laptop second (1 for a real drone).
    """

    def __init__(self, window_s: float = WINDOW_S, *, rate: float = 1.0) -> None:
        self.estimator = ClockOffset(window_s, rate=rate)
        self._newest_ms: int | None = None
        self.restarts = 0
        self._lock = threading.Lock()

    def unwrap(self, timestamp_ms: int) -> int:
        """``timestamp_ms`` (uint32) made continuous with the newest timestamp observed."""
        ref = self._newest_ms
        if ref is None:
            return int(timestamp_ms)
        # The unwrapped value nearest the reference: the difference taken modulo 2^32, signed.
        delta = (int(timestamp_ms) - ref) % WRAP_MS
        if delta >= WRAP_MS // 2:
            delta -= WRAP_MS
        return ref + delta

    def observe(self, timestamp_ms: int, arrival: float) -> None:
        # Runs for every received frame, on the socket thread: kept to plain arithmetic.
        with self._lock:
            newest = self._newest_ms
            stamp = self.unwrap(timestamp_ms)
            if newest is not None and stamp < newest - RESTART_BACKWARDS_MS:
                # Rebooted drone: its clock started again, the old offset means nothing.
                self.estimator.reset()
                newest = None
                self.restarts += 1
                stamp = int(timestamp_ms)
            self.estimator.observe(stamp / 1000.0, arrival)
            self._newest_ms = stamp if newest is None or stamp > newest else newest

    @property
    def offset(self) -> float | None:
        """``min(arrival - timestamp / rate)`` in seconds, or None before the first frame."""
        return self.estimator.offset

    def to_local(self, timestamp_ms: int) -> float | None:
        """The laptop time at which a frame stamped ``timestamp_ms`` would arrive with the least delay."""
        with self._lock:
            stamp = self.unwrap(timestamp_ms)
        return self.estimator.to_local(stamp / 1000.0)


@dataclass(frozen=True)
class FrameMatch:
    """The frame chosen for a trigger; ``error_s`` = its estimated capture time minus the trigger's."""

    frame: object
    capture_time: float
    error_s: float
    candidates: int


class FrameSelector:
    """Choose, among buffered frames, the one captured nearest a laptop time.

    Parameters
    ----------
    latency : float
        Shortest delay in seconds from the camera capture to the arrival of a frame's last byte.
    window_s : float
        Length of the minimum-delay filter's window.
    rate : float
        Drone seconds per laptop second (1 for a real drone; the rig's slowed simulator passes its own).
    """

    def __init__(self, latency: float = 0.0, *, window_s: float = WINDOW_S, rate: float = 1.0) -> None:
        self.clock = PaveClock(window_s, rate=rate)
        self.latency = latency

    @property
    def latency(self) -> float:
        return self._latency

    @latency.setter
    def latency(self, value: float) -> None:
        value = float(value)
        if not 0.0 <= value < 10.0:
            raise ValueError(f"latency: {value!r} s is outside [0, 10)")
        self._latency = value

    def observe(self, timestamp_ms: int, arrival: float) -> None:
        """Account for one received frame (its PaVE timestamp and its arrival on the laptop clock)."""
        self.clock.observe(timestamp_ms, arrival)

    def capture_time(self, timestamp_ms: int) -> float | None:
        """Estimated laptop time at which the drone captured the frame stamped ``timestamp_ms``."""
        local = self.clock.to_local(timestamp_ms)
        return None if local is None else local - self._latency

    def select(self, frames, trigger_time: float) -> FrameMatch | None:
        """The frame (objects with ``timestamp_ms``) whose capture time is nearest ``trigger_time``."""
        best = None
        count = 0
        for frame in frames:
            capture = self.capture_time(frame.timestamp_ms)
            if capture is None:
                return None
            count += 1
            if best is None or abs(capture - trigger_time) < abs(best[1] - trigger_time):
                best = (frame, capture)
        if best is None:
            return None
        return FrameMatch(frame=best[0], capture_time=best[1], error_s=best[1] - trigger_time, candidates=count)

    def newest(self, frames, arrival_time: float, trigger_time: float | None = None) -> FrameMatch | None:
        """The paper's selection: the newest frame decoded when the trigger arrived on the laptop.

        Parameters
        ----------
        frames : sequence
            Buffered frames, oldest first, with ``timestamp_ms`` and ``decoded_at`` (or ``arrival``),
            laptop seconds.
        arrival_time : float
            Laptop time at which the TRIGGER message arrived (``time.monotonic``).
        trigger_time : float, optional
            The trigger's own time on the laptop clock, for the match's ``error_s`` (by default the
            arrival time: the paper knew no other).

        Returns
        -------
        FrameMatch or None
            None when no frame had been decoded by ``arrival_time``. ``capture_time`` is None (and
            ``error_s`` 0) while the drone's clock is unknown: the choice does not need it.
        """
        arrival_time = float(arrival_time)
        reference = arrival_time if trigger_time is None else float(trigger_time)
        chosen = None
        count = 0
        for frame in frames:
            ready = getattr(frame, "decoded_at", None)
            if ready is None:
                ready = frame.arrival
            if ready <= arrival_time:
                count += 1
                chosen = frame   # oldest first: the last one ready is the newest
        if chosen is None:
            return None
        capture = self.capture_time(chosen.timestamp_ms)
        return FrameMatch(frame=chosen, capture_time=capture,
                          error_s=0.0 if capture is None else capture - reference, candidates=count)

    def is_final(self, frames, trigger_time: float) -> bool:
        """True when a frame captured at or after ``trigger_time`` is present: later ones are farther."""
        for frame in reversed(frames):
            capture = self.capture_time(frame.timestamp_ms)
            return capture is not None and capture >= trigger_time
        return False

    def expected_arrival(self, trigger_time: float) -> float:
        """Laptop time at which the frame of ``trigger_time`` arrives at the earliest."""
        return trigger_time + self._latency
