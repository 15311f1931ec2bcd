"""A simulated Nano with the ground station's link attached: the usual shape of a HIL test.

``Flight`` starts simnano paused, opens ``groundstation.link.Link`` on its pty (so the BOOT frame
is not missed), then runs simulated time in steps; after each step it waits until every byte the
pty was given has been read by the link, so what a test inspects is complete, not a race.
"""

from __future__ import annotations

import time

from groundstation.link import Link

from .sim import SimNano, SimNanoError


class Flight:
    """``Flight(**simnano_options)``; ``run(seconds)``; ``messages(Trigger)``; ``close()``."""

    def __init__(self, *, link_options=None, **sim_options):
        sim_options.setdefault("paused", True)
        self.sim = SimNano(**sim_options).start()
        try:
            self.link = Link(self.sim.port, **(link_options or {})).open()
        except Exception:
            self.sim.stop()
            raise
        self.received = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        try:
            self.link.close()
        finally:
            self.sim.stop()

    def run(self, seconds: float) -> float:
        """Runs ``seconds`` of simulated time, then collects what the link received; returns the time."""
        t = self.sim.run(seconds)
        self.settle()
        return t

    def run_until(self, t: float) -> float:
        return self.run(max(0.0, t - self.sim.time))

    def settle(self, timeout: float = 20.0) -> None:
        """Waits until the link has read every byte simnano handed to the pty, then collects."""
        deadline = time.monotonic() + timeout
        while True:
            delivered = self.sim.stats()["link"]["up_delivered"]
            if self.link.session.counters["bytes_in"] >= delivered:
                break
            if time.monotonic() > deadline:
                raise SimNanoError(f"the link read {self.link.session.counters['bytes_in']} of {delivered} bytes")
            time.sleep(0.01)
        self.received.extend(self.link.drain())

    def messages(self, *kinds):
        """Messages received so far (of the given classes, all when none is given)."""
        return [r.message for r in self.received if not kinds or isinstance(r.message, kinds)]

    def command(self, message, **kw):
        """``link.commander.send(...).check()`` while the simulation runs (a paused Nano cannot answer):
        the ACK, or ``CommandRefused`` / ``LinkError``."""
        self.sim.resume()
        try:
            return self.link.commander.send(message, **kw).check()
        finally:
            self.sim.pause()
