"""Navdata reception on UDP 5554, and the configuration handshake.

The drone sends navdata to whoever sent it a datagram on port 5554 (the "bootstrap"). Until
``general:navdata_demo`` is configured it only sends bootstrap packets (state and sequence, state
bit 11 set). Every AT*CONFIG is acknowledged by the drone setting state bit 6 (COMMAND_ACK); the
client then sends AT*CTRL=seq,5,0 and the bit clears: only then may the next AT*CONFIG follow.
:class:`ConfigHandshake` is that exchange as a pure state machine; :class:`NavdataClient` is the
socket thread around it, which also bootstraps again after about a second of silence (the drone
forgets a client whose AT commands stopped, e.g. after a Wi-Fi drop).
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections import deque

from ..errors import DroneError
from . import at
from .navdata import DroneState, Navdata, NavdataError, parse_navdata
from .worker import Worker

log = logging.getLogger(__name__)

BOOTSTRAP = b"\x01\x00\x00\x00"
SILENCE_S = 1.0
ACK_TIMEOUT_S = 0.5  # resend an AT*CONFIG that was not acknowledged within this


class ConfigHandshake:
    """Send queued AT*CONFIG one at a time, each acknowledged (bit 6) and then cleared (CTRL 5,0).

    ``update(state, now)`` returns the groups of command builders to send now. ``ids`` is the
    (session, user, application) triple of an SDK 2.0 multiconfiguration; when given, each
    AT*CONFIG goes in one datagram behind its AT*CONFIG_IDS.
    """

    IDLE, CLEARING, WAIT_ACK, WAIT_CLEAR = "idle", "clearing", "wait_ack", "wait_clear"

    def __init__(self, *, ids: tuple[str, str, str] | None = None, ack_timeout: float = ACK_TIMEOUT_S) -> None:
        self.ids = ids
        self.ack_timeout = ack_timeout
        self.phase = self.IDLE
        self.pending: deque = deque()  # (ticket, key, value)
        self.done: set[int] = set()
        self.retries = 0
        self._ticket = 0
        self._sent_at = 0.0
        self._lock = threading.Lock()
        if ids is not None:
            # A drone applies a CONFIG only when its CONFIG_IDS name the current session, so the
            # session is selected first (SDK 2.0, multiconfiguration): its three ids, acknowledged
            # one by one like any CONFIG, before whatever the caller asks for.
            for key, value in zip(("custom:session_id", "custom:profile_id", "custom:application_id"), ids):
                self.request(key, value)

    def request(self, key: str, value) -> int:
        at.config(1, key, value)  # validate now, in the caller's thread
        with self._lock:
            self._ticket += 1
            self.pending.append((self._ticket, key, value))
            return self._ticket

    def restart(self) -> None:
        """The drone forgot us (re-bootstrap): the config in flight must be sent again."""
        with self._lock:
            self.phase = self.IDLE

    def _config_group(self, key, value):
        group = []
        if self.ids is not None:
            group.append(lambda seq, ids=self.ids: at.config_ids(seq, *ids))
        group.append(lambda seq, k=key, v=value: at.config(seq, k, v))
        return tuple(group)

    def update(self, state: int, now: float) -> list[tuple]:
        ack = bool(state & DroneState.COMMAND_ACK)
        clear = (lambda seq: at.ctrl(seq, at.CTRL_ACK, 0),)
        with self._lock:
            if self.phase == self.IDLE:
                if not self.pending:
                    return []
                if ack:
                    # A stale acknowledgement (from a previous client) would be taken for ours.
                    self.phase, self._sent_at = self.CLEARING, now
                    return [clear]
                self.phase, self._sent_at = self.WAIT_ACK, now
                return [self._config_group(*self.pending[0][1:])]
            if self.phase == self.CLEARING:
                if not ack:
                    self.phase = self.IDLE
                    return self._start_next(state, now)
                if now - self._sent_at > self.ack_timeout:
                    self._sent_at = now
                    return [clear]
                return []
            if self.phase == self.WAIT_ACK:
                if ack:
                    self.phase, self._sent_at = self.WAIT_CLEAR, now
                    return [clear]
                if now - self._sent_at > self.ack_timeout:
                    self.retries += 1
                    self._sent_at = now
                    return [self._config_group(*self.pending[0][1:])]
                return []
            if self.phase == self.WAIT_CLEAR:
                if not ack:
                    ticket = self.pending.popleft()[0]
                    self.done.add(ticket)
                    self.phase = self.IDLE
                    return self._start_next(state, now)
                if now - self._sent_at > self.ack_timeout:
                    self._sent_at = now
                    return [clear]
            return []

    def _start_next(self, state, now):
        # Called with the lock held: the next step of an IDLE machine, without re-locking.
        if not self.pending or state & DroneState.COMMAND_ACK:
            return []
        self.phase, self._sent_at = self.WAIT_ACK, now
        return [self._config_group(*self.pending[0][1:])]

    def is_done(self, ticket: int) -> bool:
        with self._lock:
            return ticket in self.done


class NavdataClient:
    """Receives navdata on its own thread; keeps the latest packet and feeds the sender and handshake.

    ``on_state`` (e.g. :meth:`CommandState.on_state`) is called with every packet's state word;
    ``send_commands`` receives the handshake's command groups (e.g. :meth:`CommandState.send_once`).
    """

    def __init__(self, address: str, port: int = 5554, *, handshake: ConfigHandshake | None = None,
                 on_state=None, send_commands=None, silence: float = SILENCE_S, clock=time.monotonic) -> None:
        self.destination = (address, port)
        self.handshake = handshake if handshake is not None else ConfigHandshake()
        self.on_state = on_state
        self.send_commands = send_commands
        self.silence = silence
        self.clock = clock
        self.stats = {"packets": 0, "bad_packets": 0, "bootstraps": 0, "demo_packets": 0}
        self.last_error: NavdataError | None = None
        self.last_arrival: float | None = None
        self._latest: Navdata | None = None
        self._cond = threading.Condition()
        self._worker = Worker(self._run, "ardrone-navdata", join_timeout=2.0)
        self._stop = self._worker.stop_event
        try:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.bind(("", 0))
            self._sock.settimeout(0.1)
        except OSError as exc:
            raise DroneError(f"cannot open the navdata socket: {exc}") from exc

    @property
    def latest(self) -> Navdata | None:
        return self._latest

    def start(self) -> "NavdataClient":
        self._worker.start()
        return self

    def stop(self) -> None:
        self._worker.stop()
        self._sock.close()

    def wait(self, predicate=lambda nav: True, timeout: float = 1.0) -> Navdata | None:
        """The latest navdata once ``predicate(navdata)`` holds, or None after ``timeout`` seconds."""
        deadline = self.clock() + timeout
        with self._cond:
            while True:
                nav = self._latest
                if nav is not None and predicate(nav):
                    return nav
                remaining = deadline - self.clock()
                if remaining <= 0:
                    return None
                self._cond.wait(min(remaining, 0.05))

    def _bootstrap(self) -> None:
        try:
            self._sock.sendto(BOOTSTRAP, self.destination)
        except OSError:
            pass  # no route yet (Wi-Fi joining): the next attempt follows after the silence period
        self.stats["bootstraps"] += 1
        if self.stats["bootstraps"] == 1:
            log.info("drone: navdata bootstrap sent to %s:%d", *self.destination)
        elif self.stats["bootstraps"] in (2, 10) or self.stats["bootstraps"] % 60 == 0:
            # navdata that never came is the caller's error; navdata that stopped is a warning
            log.log(logging.WARNING if self.stats["packets"] else logging.INFO,"drone: no navdata from %s:%d for %g s; bootstrap %d sent", *self.destination,
                        self.silence, self.stats["bootstraps"])
        self.handshake.restart()

    def _run(self) -> None:
        last_bootstrap = -1e9
        while not self._stop.is_set():
            now = self.clock()
            quiet_since = self.last_arrival if self.last_arrival is not None else -1e9
            if now - quiet_since > self.silence and now - last_bootstrap > self.silence:
                self._bootstrap()
                last_bootstrap = now
            try:
                packet, _ = self._sock.recvfrom(65535)
            except socket.timeout:
                self._handshake_step(now)
                continue
            except OSError:
                # ICMP port unreachable from a drone that is not there yet; retry after a pause.
                self._stop.wait(0.1)
                continue
            arrival = self.clock()
            try:
                nav = parse_navdata(packet)
            except NavdataError as exc:
                self.stats["bad_packets"] += 1
                if self.stats["bad_packets"] in (1, 10, 100) or self.stats["bad_packets"] % 1000 == 0:
                    log.warning("drone: bad navdata packet (%s); %d so far", exc, self.stats["bad_packets"])
                self.last_error = exc
                continue
            self.stats["packets"] += 1
            if self.stats["packets"] == 1:
                log.info("drone: first navdata from %s:%d", *self.destination)
            if nav.demo is not None:
                self.stats["demo_packets"] += 1
            self.last_arrival = arrival
            if self.on_state is not None:
                # Before waking waiters: code reacting to this packet must find the sender updated.
                self.on_state(int(nav.state))
            with self._cond:
                self._latest = nav
                self._cond.notify_all()
            self._handshake_step(arrival)

    def _handshake_step(self, now: float) -> None:
        nav = self._latest
        if nav is None:
            return
        for group in self.handshake.update(int(nav.state), now):
            if self.send_commands is not None:
                self.send_commands(*group)
