"""The AT command sender: one datagram every 30 ms on UDP 5556.

:class:`CommandState` is pure: it decides what the next datagram says (``compose(now)``).
:class:`AtSender` is the thread and socket around it. Every tick sends AT*REF (the flying/landed
intent, so that a lost datagram is repaired 30 ms later) and AT*PCMD: the last commanded motion
while it is fresh, otherwise hover with flag 0. The hover fallback is a safety feature: if the
program that steers the drone stalls or dies, the drone stops within ``command_timeout`` instead
of flying on with the last tilt.
"""

from __future__ import annotations

import logging
import socket
import threading
import time

from ..errors import DroneError
from . import at
from .navdata import DroneState
from .worker import Worker

log = logging.getLogger(__name__)

PERIOD_S = 0.030
COMMAND_TIMEOUT_S = 0.5
EMERGENCY_MAX_S = 1.0  # keep the emergency bit set at most this long when no navdata confirms it


class CommandState:
    """What the drone should be told, and the sequence numbers; no I/O, time passed in."""

    def __init__(self, *, command_timeout: float = COMMAND_TIMEOUT_S) -> None:
        if not command_timeout > 0:
            raise ValueError(f"command_timeout: {command_timeout!r} must be > 0 seconds")
        self.command_timeout = command_timeout
        self.sequencer = at.Sequencer()
        self._lock = threading.Lock()
        self._takeoff = False
        self._motion = None          # (roll, pitch, gaz, yaw, set_at)
        self._emergency_until = None  # monotonic deadline while the emergency bit is being sent
        self._emergency_target = None  # True: want emergency state, False: want it cleared
        self._emergency_gap = False    # send one tick with the bit low before raising it again
        self._emergency_bit_sent = False
        self._once: list = []        # one-shot commands: callables seq -> str, or tuples of them
        self._last_state = 0
        self.watchdog_resets = 0

    # -- what the user asks -------------------------------------------------------------------
    def set_takeoff(self, flying: bool) -> None:
        with self._lock:
            self._takeoff = bool(flying)
            self._motion = None

    def set_motion(self, roll: float, pitch: float, gaz: float, yaw: float, now: float) -> None:
        values = tuple(at.clamp_unit(v, n) for v, n in ((roll, "roll"), (pitch, "pitch"), (gaz, "gaz"), (yaw, "yaw")))
        with self._lock:
            self._motion = None if not any(values) else (*values, now)

    def hover(self) -> None:
        with self._lock:
            self._motion = None

    def emergency(self, now: float, *, enter: bool = True) -> None:
        """Toggle the emergency state: ``enter=True`` cuts the motors, ``False`` leaves emergency."""
        with self._lock:
            self._takeoff = False
            self._motion = None
            # The drone toggles on the bit's rising edge: if the last datagram had the bit high (a
            # toggle in progress or just confirmed), one tick must go low first or this toggle is lost.
            self._emergency_gap = self._emergency_bit_sent
            self._emergency_target = enter
            self._emergency_until = now + EMERGENCY_MAX_S

    def send_once(self, *builders) -> None:
        """Queue commands for the next datagram; several builders given together stay together."""
        with self._lock:
            self._once.append(tuple(builders))

    # -- what the drone says ------------------------------------------------------------------
    def on_state(self, state: int) -> None:
        """Navdata arrived: reset the sequence on the watchdog's rising edge, stop emergency toggling."""
        watchdog = DroneState.COM_WATCHDOG | DroneState.COM_LOST
        with self._lock:
            rising = bool(state & watchdog) and not (self._last_state & watchdog)
            self._last_state = state
            if rising:
                # The drone stopped counting: it accepts sequence 1 and above again. AT*COMWDG
                # tells it the link is back.
                self.sequencer.reset()
                self.watchdog_resets += 1
                log.warning("drone: communication watchdog fired (AT commands late); sequence reset, "
                            "AT*COMWDG sent (%d so far)", self.watchdog_resets)
                self._once.insert(0, (at.comwdg,))
            if self._emergency_target is not None:
                if bool(state & DroneState.EMERGENCY) == self._emergency_target:
                    self._emergency_target = self._emergency_until = None

    # -- the datagram ---------------------------------------------------------------------------
    def compose(self, now: float) -> list[bytes]:
        """The datagram(s) to send at time ``now`` (usually one)."""
        with self._lock:
            seq = self.sequencer.next
            commands = []
            for group in self._once:
                commands.append(tuple(b(seq()) for b in group))
            self._once.clear()
            emergency = self._emergency_until is not None and now < self._emergency_until
            if self._emergency_until is not None and not emergency:
                self._emergency_target = self._emergency_until = None
            if self._emergency_gap:
                emergency, self._emergency_gap = False, False
            self._emergency_bit_sent = emergency
            commands.append(at.ref(seq(), takeoff=self._takeoff, emergency=emergency))
            motion = self._motion
            if motion is not None and now - motion[4] > self.command_timeout:
                self._motion = motion = None
            if motion is None:
                commands.append(at.pcmd(seq(), hover=True))
            else:
                commands.append(at.pcmd(seq(), *motion[:4]))
        return at.pack_datagrams(commands)

    @property
    def takeoff_requested(self) -> bool:
        return self._takeoff


class UdpCommandTransport:
    """A UDP socket that sends AT datagrams to the drone."""

    def __init__(self, address: str, port: int = 5556, *, local_port: int | None = None) -> None:
        self.destination = (address, port)
        try:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            if local_port is not None:
                # The SDK's own tools send from port 5556; real drones also accept other ports.
                self._sock.bind(("", local_port))
        except OSError as exc:
            raise DroneError(f"cannot open the AT command socket: {exc}") from exc

    def send(self, datagram: bytes) -> None:
        self._sock.sendto(datagram, self.destination)

    def close(self) -> None:
        self._sock.close()


class AtSender:
    """Sends :class:`CommandState` every ``period`` seconds on its own thread."""

    def __init__(self, transport, state: CommandState | None = None, *, period: float = PERIOD_S,
                 clock=time.monotonic, sleep=None) -> None:
        if not period > 0:
            raise ValueError(f"period: {period!r} must be > 0 seconds")
        self.transport = transport
        self.state = state if state is not None else CommandState()
        self.period = period
        self.clock = clock
        self._sleep = sleep  # seconds -> None; tests pass one that advances a fake clock
        self.datagrams_sent = 0
        self.send_errors = 0
        self.last_error: OSError | None = None
        self._worker = Worker(self._run, "ardrone-at", join_timeout=2.0)
        self._stop = self._worker.stop_event

    def start(self) -> "AtSender":
        self._worker.start()
        return self

    def stop(self) -> None:
        self._worker.stop()

    def _run(self) -> None:
        deadline = self.clock()
        while not self._stop.is_set():
            now = self.clock()
            for datagram in self.state.compose(now):
                try:
                    self.transport.send(datagram)
                    self.datagrams_sent += 1
                except OSError as exc:
                    # Wi-Fi gone for a moment: keep ticking, the drone hovers on its own watchdog.
                    self.send_errors += 1
                    if self.last_error is None or str(exc) != str(self.last_error):
                        log.warning("drone: cannot send AT commands (%s); still trying", exc)
                    self.last_error = exc
            deadline += self.period
            delay = deadline - self.clock()
            if delay < -self.period:
                deadline = self.clock()  # fell far behind (suspended laptop): do not burst
                delay = 0.0
            if self._sleep is None:
                self._stop.wait(max(0.0, delay))
            else:
                self._sleep(max(0.0, delay))
