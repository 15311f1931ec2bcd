"""One background thread of the drone interface, started and stopped the same way everywhere."""

from __future__ import annotations

import logging
import threading

log = logging.getLogger(__name__)


class Worker:
    """A daemon thread running ``target`` until ``stop_event`` is set.

    ``start`` twice is harmless; ``stop`` sets the event, joins for at most ``join_timeout``
    seconds and lets ``start`` run a fresh thread later. ``target`` loops on ``stop_event``.
    """

    def __init__(self, target, name: str, join_timeout: float = 2.0):
        self.target = target
        self.name = name
        self.join_timeout = join_timeout
        self.stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: Exception | None = None

    @property
    def running(self) -> bool:
        return self._thread is not None

    def start(self) -> None:
        if self._thread is None:
            self.stop_event.clear()
            self.error = None
            self._thread = threading.Thread(target=self._guarded, name=self.name, daemon=True)
            self._thread.start()

    def _guarded(self) -> None:
        # A bug in one thread is one log line and a stopped part (its client notices the silence),
        # not a traceback on the operator's console in the middle of a flight.
        try:
            self.target()
        except Exception as exc:  # noqa: BLE001 - logged, kept in ``error``
            self.error = exc
            log.error("drone: the %s thread stopped: %s: %s", self.name, type(exc).__name__, exc)

    def stop(self) -> None:
        self.stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=self.join_timeout)
            if self._thread.is_alive():
                log.warning("drone: the %s thread did not stop within %g s", self.name, self.join_timeout)
            self._thread = None
