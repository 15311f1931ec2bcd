"""Commands to the Nano: send, wait for the ACK or NACK, retry; the outcome is a value.

Every frame is signed (protocol/SPEC.md section 11, ``groundstation.signing``) with the ``signer``
given, else with the key file's key (a missing key file: ``KeyFileError`` saying to pair, before
anything is sent). Each attempt is a new frame (a new SEQ, a new timestamp); the first ACK or NACK
naming one of the attempts ends the wait. The reader thread hands every ACK/NACK to :meth:`Commander.deliver`; the caller's thread
waits on a condition with deadlines on ``time.monotonic``::

    outcome = commander.send(SetMode(mode=OpMode.ACTIVE), timeout=0.5, retries=3)
    if not outcome.ok:
        print(outcome.detail)
    ack = outcome.check()        # or: the ACK, else CommandRefused / LinkError / ProtocolError
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time

from .. import signing
from ..errors import CommandRefused, GroundStationError, LinkError, ProtocolError
from ..protocol import Ack, Boot, Encoder, Health, KeyState, Nack, NackReason

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class CommandOutcome:
    """What became of one command.

    Attributes
    ----------
    command : str
        The message's name (``SET_MODE``, ``GET_CONFIG``, ...).
    ok : bool
        True when the Nano acknowledged it.
    answer : Ack, Nack or None
        The answer (None when none came).
    attempts : int
        Frames sent (1 + the retries used).
    detail : str
        One line for a person: ``ack seq 12``, the NACK's reason, or why no answer came.
    error : GroundStationError or None
        What :meth:`check` raises when ``ok`` is False.
    """

    command: str
    ok: bool
    answer: object
    attempts: int
    detail: str
    error: GroundStationError | None = None

    def check(self):
        """The ACK; raises ``error`` (CommandRefused, LinkError or ProtocolError) otherwise."""
        if not self.ok:
            raise self.error
        return self.answer


class Commander:
    """Sends downlink frames through ``write`` and matches the Nano's answers to them.

    Parameters
    ----------
    write : callable
        ``write(frame: bytes, what: str)``; raises ``LinkError`` when the port is not there.
    problem : callable
        ``problem() -> str | None``: why the peer cannot be understood (the session's), checked
        before and while waiting.
    status : callable
        ``status() -> str``: the port's state, for the messages.
    monotonic : callable
        The clock of the deadlines (``time.monotonic``).
    signer : groundstation.signing.Signer, optional
        Signs every frame. Default: one made from ``key_file`` when the first command goes out.
    key_file : path, optional
        The link key file (default :func:`groundstation.signing.default_key_path`).
    """

    def __init__(self, write, *, problem=lambda: None, status=lambda: "", monotonic=time.monotonic,
                 signer=None, key_file=None):
        self._write = write
        self._problem = problem
        self._status = status
        self._monotonic = monotonic
        self._encoder = Encoder()
        self._encode_lock = threading.Lock()
        self._cond = threading.Condition()
        self._answers: dict[int, object] = {}   # downlink seq -> ACK/NACK answering it
        self._waiting: set[int] = set()
        self.counters = {"commands": 0, "retries": 0}
        self.signer = signer
        self.key_file = key_file
        self.last_health: Health | None = None

    # -- the reader thread's side ----------------------------------------------------------------
    def deliver(self, message) -> None:
        """A message from the Nano: ACK and NACK answer commands; HEALTH and BOOT move the
        signer's timestamps above the Nano's floor (anything else is ignored)."""
        if isinstance(message, Health):
            self.last_health = message
            if self.signer is not None:
                self.signer.note_health(message)
            return
        if isinstance(message, Boot):
            if self.signer is not None:
                self.signer.note_boot()
            return
        if not isinstance(message, (Ack, Nack)):
            return
        with self._cond:
            if message.cmd_seq in self._waiting and message.cmd_seq not in self._answers:
                self._answers[message.cmd_seq] = message
                self._cond.notify_all()

    def wake(self) -> None:
        """Something changed that waiters must look at (the peer's protocol problem)."""
        with self._cond:
            self._cond.notify_all()

    # -- the caller's side -----------------------------------------------------------------------
    def ensure_signer(self) -> "signing.Signer":
        """The signer, loaded from the key file at the first use (``KeyFileError`` saying to pair)."""
        with self._encode_lock:
            if self.signer is None:
                self.signer = signing.Signer.from_key_file(self.key_file)
                if self.last_health is not None:
                    self.signer.note_health(self.last_health)
            return self.signer

    def post(self, message) -> int:
        """Sends one signed frame without waiting; returns its SEQ. ``LinkError`` when the port is
        not there, ``KeyFileError`` when there is no key to sign with."""
        signer = self.ensure_signer()
        with self._encode_lock:
            seq = self._encoder.next_seq
            frame = signer.encode(message, seq)
            self._encoder.next_seq = (seq + 1) & 0xFF
            self._write(frame, message.NAME)
            return seq

    def send(self, message, timeout: float = 0.5, retries: int = 3) -> CommandOutcome:
        """Sends ``message`` and waits up to ``timeout`` seconds per attempt, ``retries`` more
        attempts after the first; never raises for the Nano's answer or its silence (see
        :class:`CommandOutcome`). ``ValueError`` for a bad ``timeout`` or ``retries``."""
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not timeout > 0:
            raise ValueError(f"timeout: {timeout!r} is not positive")
        if not isinstance(retries, int) or isinstance(retries, bool) or retries < 0:
            raise ValueError(f"retries: {retries!r} is not a non-negative integer")
        name = message.NAME
        problem = self._problem()
        if problem:
            log.debug("commander: %s not sent: %s", name, problem)   # the outcome says it
            return CommandOutcome(name, False, None, 0, problem, ProtocolError(problem))
        self.ensure_signer()  # no key: KeyFileError now, not a silence taken for a lost link
        self.counters["commands"] += 1
        seqs: list[int] = []
        attempts = 0
        try:
            for attempt in range(retries + 1):
                if attempt:
                    self.counters["retries"] += 1
                    log.info("commander: no answer to %s within %g s; retry %d of %d", name, timeout,
                             attempt, retries)
                attempts += 1
                answer = self._attempt(message, seqs, timeout)
                problem = self._problem()
                if problem:
                    return CommandOutcome(name, False, None, attempts, problem, ProtocolError(problem))
                if answer is not None:
                    return self._outcome(message, answer, attempts)
        finally:
            with self._cond:
                for s in seqs:
                    self._waiting.discard(s)
                    self._answers.pop(s, None)
        detail = (f"no ACK for {name} after {retries + 1} attempts of {timeout:g} s ({self._status()})"
                  f"{self._signing_hint()}")
        log.info("commander: %s", detail)   # the outcome goes to the caller, who reports it
        return CommandOutcome(name, False, None, attempts, detail, LinkError(detail))

    def _attempt(self, message, seqs: list, timeout: float):
        deadline = self._monotonic() + timeout
        try:
            seq = self.post(message)
        except LinkError:
            seq = None  # the port is away: wait this attempt out, it may come back
        with self._cond:
            if seq is not None:
                seqs.append(seq)
                self._waiting.add(seq)
            while True:
                answer = next((self._answers[s] for s in seqs if s in self._answers), None)
                if answer is not None or self._problem():
                    return answer
                left = deadline - self._monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def _signing_hint(self) -> str:
        """Why the Nano may have ignored the commands, from its last HEALTH (it answers no refused one)."""
        h = self.last_health
        if h is None:
            return ""
        if h.key_state == KeyState.NONE:
            return f"; the Nano has no link key: {signing.PAIR_HINT}"
        if h.rx_bad_signature:
            where = self.signer.path if self.signer is not None and self.signer.path else "this ground station's key"
            return (f"; the Nano refused {h.rx_bad_signature} badly signed command(s) since its boot: unless a "
                    f"stranger sent them, its key differs from {where}: {signing.PAIR_HINT}")
        return ""

    @staticmethod
    def _outcome(message, answer, attempts: int) -> CommandOutcome:
        name = message.NAME
        if answer.cmd_msgid != message.ID:
            detail = f"the Nano answered {name} for another command (id {answer.cmd_msgid})"
            return CommandOutcome(name, False, answer, attempts, detail, LinkError(detail))
        if isinstance(answer, Nack):
            try:
                reason = NackReason(answer.reason).name
            except ValueError:
                reason = str(answer.reason)
            error = CommandRefused(f"the Nano refused {name}: {reason}")
            error.nack = answer
            log.info("commander: the Nano refused %s: %s (NACK)", name, reason)
            return CommandOutcome(name, False, answer, attempts, f"NACK {reason}", error)
        return CommandOutcome(name, True, answer, attempts, f"ack seq {answer.cmd_seq}")
