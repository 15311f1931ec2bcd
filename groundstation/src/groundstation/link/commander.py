"""Commands to the Nano: send, wait for the ACK or NACK, retry; the outcome is a value.

Each attempt is a new frame (a new SEQ); the first ACK or NACK naming one of the attempts ends the
wait. The reader thread hands every ACK/NACK to :meth:`Commander.deliver`; the caller's thread
waits on a condition with deadlines on ``time.monotonic``::

    outcome = commander.send(SetMode(mode=OpMode.ACTIVE), timeout=0.5, retries=3)
    if not outcome.ok:
        print(outcome.detail)
    ack = outcome.check()        # or: the ACK, else CommandRefused / LinkError / ProtocolError
"""

from __future__ import annotations

import dataclasses
import threading
import time

from ..errors import CommandRefused, GroundStationError, LinkError, ProtocolError
from ..protocol import Ack, Encoder, Nack, NackReason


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
    """

    def __init__(self, write, *, problem=lambda: None, status=lambda: "", monotonic=time.monotonic):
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

    # -- the reader thread's side ----------------------------------------------------------------
    def deliver(self, message) -> None:
        """An ACK or NACK from the Nano (anything else is ignored)."""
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
    def post(self, message) -> int:
        """Sends one frame without waiting; returns its SEQ. ``LinkError`` when the port is not there."""
        with self._encode_lock:
            seq = self._encoder.next_seq
            frame = self._encoder.encode(message)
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
            return CommandOutcome(name, False, None, 0, problem, ProtocolError(problem))
        self.counters["commands"] += 1
        seqs: list[int] = []
        attempts = 0
        try:
            for attempt in range(retries + 1):
                if attempt:
                    self.counters["retries"] += 1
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
        detail = f"no ACK for {name} after {retries + 1} attempts of {timeout:g} s ({self._status()})"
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
            return CommandOutcome(name, False, answer, attempts, f"NACK {reason}", error)
        return CommandOutcome(name, True, answer, attempts, f"ack seq {answer.cmd_seq}")
