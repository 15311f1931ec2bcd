"""Clocks: the one estimator that maps a device's clock onto the laptop's, and the mission clock.

Three devices stamp what they send with their own clock: the Nano (``time_ms`` since its boot),
the drone's camera (PaVE ``timestamp``, milliseconds) and, in the rig, both of them run at a
chosen rate of real time. :class:`ClockOffset` maps any of them to the laptop's
``time.monotonic()``:

A message's arrival is ``device_time / rate + offset + delay``, where ``offset`` is the unknown
difference between the two clocks and ``delay`` (UART, radio, encoding, Wi-Fi, TCP) varies from
message to message but never drops below a floor. The smallest ``arrival - device_time / rate``
seen in a sliding window is therefore ``offset + floor`` for the luckiest message (the
minimum-delay filter, as in NTP): jitter only ever adds delay, so the minimum is a stable estimate
where single arrival times are not. The estimate is late by that floor, never early.

``rate`` is the device's seconds per laptop second: 1 for real hardware; the rig, which slows its
simulators down on a loaded machine, passes its own rate through the clock it injects (see
:class:`FlightClock`).

:class:`FlightClock` is the mission's clock: seconds since the start of the flight, from
``time.monotonic``. The composition root (``groundstation.app``) takes a clock as an argument, so
that the rig can plug in a clock of its own with another ``rate``; nothing else in the ground
station knows about time scaling.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

from .checks import check_positive

# Long enough to contain a lucky (least-delayed) message or frame, short against the drift of a
# ceramic resonator (up to 0.5 %: 50 ms in 10 s) or of the drone's clock.
DEFAULT_WINDOW_S = 10.0


class ClockOffset:
    """Minimum-delay estimate of a device clock on the laptop's clock (see the module's text).

    Parameters
    ----------
    window_s : float
        Laptop seconds over which the minimum is taken.
    rate : float
        Device seconds per laptop second (1 for real hardware).

    Thread-safe: ``observe`` runs on a reader thread, ``to_local`` on others.
    """

    def __init__(self, window_s: float = DEFAULT_WINDOW_S, *, rate: float = 1.0) -> None:
        self.window_s = check_positive(window_s, "window_s")
        self.rate = check_positive(rate, "rate")
        # (arrival, arrival - device_s / rate), values increasing: the front is the window's minimum
        self._samples: deque[tuple[float, float]] = deque()
        self._lock = threading.Lock()
        self.observed = 0

    def reset(self) -> None:
        """Forget every sample (the device restarted: its clock began again)."""
        with self._lock:
            self._samples.clear()

    def observe(self, device_s: float, arrival: float) -> None:
        """One message stamped ``device_s`` (device seconds) read at laptop time ``arrival``."""
        # Runs for every message and every video frame: plain arithmetic, amortised O(1).
        value = arrival - device_s / self.rate
        with self._lock:
            samples = self._samples
            while samples and samples[-1][1] >= value:
                samples.pop()
            samples.append((arrival, value))
            oldest = arrival - self.window_s
            while samples[0][0] < oldest:
                samples.popleft()
            self.observed += 1

    @property
    def offset(self) -> float | None:
        """``min(arrival - device_s / rate)`` in seconds, or None before the first sample."""
        with self._lock:
            return self._samples[0][1] if self._samples else None

    def to_local(self, device_s: float) -> float | None:
        """Laptop time at which something stamped ``device_s`` would arrive with the least delay
        (None before the first sample)."""
        with self._lock:
            if not self._samples:
                return None
            return device_s / self.rate + self._samples[0][1]


class FlightClock:
    """The mission clock: seconds since :meth:`start` on ``time.monotonic``, at real time.

    The interface the composition root and the runner rely on:

    - ``rate``: mission (and device) seconds per laptop second; 1 here;
    - ``start()``: the mission's zero is now;
    - ``now()``: mission seconds;
    - ``to_mission(local)``: a ``time.monotonic()`` value in mission seconds;
    - ``monotonic()``: the laptop clock it reads.

    A clock with another ``rate`` (the rig's, for a slowed simulation) overrides ``rate`` only.
    """

    rate = 1.0

    def __init__(self, monotonic=time.monotonic) -> None:
        if not callable(monotonic):
            raise ValueError(f"monotonic: {monotonic!r} is not callable")
        self.monotonic = monotonic
        self._t0: float | None = None
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate: {self.rate!r} must be a finite number > 0")

    def start(self) -> None:
        self._t0 = self.monotonic()

    @property
    def started(self) -> bool:
        return self._t0 is not None

    def now(self) -> float:
        return self.to_mission(self.monotonic())

    def to_mission(self, local: float) -> float:
        if self._t0 is None:
            self.start()
        return (local - self._t0) * self.rate

    def local_seconds(self, mission_s: float) -> float:
        """A duration in mission seconds as laptop seconds (for timeouts on ``time.monotonic``)."""
        return mission_s / self.rate
