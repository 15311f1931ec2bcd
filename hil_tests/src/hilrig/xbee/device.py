"""The simulated XBee on a pty: the host opens ``port`` as it would ``/dev/ttyUSB0``.

A thread moves bytes between the pty and an :class:`~hilrig.xbee.model.XBeeModel` and lets time
pass for it (the guard times). The model hears the host only at its own baud rate: the rate the
host set on its end is read from the pty's termios, as the radio's UART would sample the line.
Answers sent while the host listens at another rate arrive as junk, as they would on a real wire.
"""

from __future__ import annotations

import os
import select
import termios
import threading
import time
import tty

from .model import XBeeModel

_SPEEDS = {getattr(termios, f"B{rate}"): rate for rate in
           (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400)}
_POLL_S = 0.005


class SimXBee:
    """An XBee-PRO S1 on a pty. Use as a context manager; ``port`` is the device path to open.

    ``model`` is the radio behind the port; :meth:`swap` replaces it (unplugging one radio from
    the USB adapter and plugging in another). ``model`` keyword arguments build the first one.
    """

    def __init__(self, model: XBeeModel | None = None, **model_args) -> None:
        self.model = model if model is not None else XBeeModel(**model_args)
        self._lock = threading.Lock()
        self._master, slave = os.openpty()
        tty.setraw(self._master)
        self.port = os.ttyname(slave)
        # Held open so that the master never sees a hang-up between two host sessions, and so that
        # the host's baud rate can be read.
        self._slave = slave
        self._stop = threading.Event()
        self._unplugged = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-xbee", daemon=True)
        self.errors: list[BaseException] = []
        self.air: Air | None = None  # set by Air
        self._sent = len(self.model.air)  # bytes of model.air already carried

    def start(self) -> "SimXBee":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass

    def __enter__(self) -> "SimXBee":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def swap(self, model: XBeeModel) -> XBeeModel:
        """Put another radio behind the port; returns the one taken out.

        Both are power-cycled, as unplugging and plugging in a USB adapter does: the one taken out
        keeps only what it stored (ATWR), the new one starts in data mode.
        """
        with self._lock:
            old, self.model = self.model, model
            old.power_cycle()
            model.power_cycle()
            self._sent = len(model.air)
        return old

    def deliver(self, data: bytes, sender, rssi_dbm: int) -> None:
        """A packet on the air, sent with ``sender``'s settings: out of this port if the radio hears it."""
        with self._lock:
            model = self.model
            if model.hears(sender):
                self._send(model.receive(data, rssi_dbm), model.baud)

    def unplug(self) -> None:
        """Pull the USB adapter out: the port goes away (the host's reads fail). Callable from a model hook."""
        self._unplugged.set()

    def host_baud(self) -> int | None:
        try:
            return _SPEEDS.get(termios.tcgetattr(self._slave)[4])
        except termios.error:
            return None

    def _send(self, data: bytes, radio_baud: int) -> None:
        if not data:
            return
        if self.host_baud() != radio_baud:
            data = bytes(0xF0 if b & 1 else 0x00 for b in data)  # framing errors on the host's side
        os.write(self._master, data)

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if self._unplugged.is_set():
                    for fd in (self._master, self._slave):
                        os.close(fd)
                    self._master = self._slave = -1
                    return
                ready, _, _ = select.select([self._master], [], [], _POLL_S)
                now = time.monotonic()
                with self._lock:
                    model = self.model
                    if ready:
                        try:
                            data = os.read(self._master, 4096)
                        except OSError:
                            data = b""
                        # The answer to ATCN goes out at the old rate, before a new BD takes effect.
                        baud = model.baud
                        self._send(model.feed(data, now, self.host_baud()), baud)
                    self._send(model.tick(now), model.baud)
                    outgoing = bytes(model.air[self._sent:])
                    self._sent = len(model.air)
                    settings = model.active.copy()
                if outgoing and self.air is not None:
                    self.air.carry(self, outgoing, settings)  # outside the lock: the peer takes its own
        except BaseException as exc:  # a test must see it rather than a silent radio
            self.errors.append(exc)
            raise


class Air:
    """The radio channel between simulated radios: what one sends reaches those that hear it.

    ``Air(a, b)`` links two :class:`SimXBee`; a packet goes to every other radio whose settings
    match the sender's (:meth:`XBeeModel.hears`: channel, PAN, address, key), at ``rssi_dbm``.
    """

    def __init__(self, *sims: SimXBee, rssi_dbm: int = -48) -> None:
        self.sims = sims
        self.rssi_dbm = rssi_dbm
        for sim in sims:
            sim.air = self

    def carry(self, sender: SimXBee, data: bytes, settings) -> None:
        for sim in self.sims:
            if sim is not sender:
                sim.deliver(data, settings, self.rssi_dbm)
