"""Logging of every command: the standard ``logging`` module, ``-v``/``-q``, two clocks per line.

A drone operator reads a log against two clocks: the wall clock (to match the laptop's log with a
video, the radio's notes or another machine) and the mission clock (seconds since the mission
started, the time the flight log ``flight.jsonl`` and the state machine use). Every line carries
both::

    2026-12-17T09:41:07.412Z  m+12.347  INFO     groundstation.link: TRIGGER 1 at 149 cm

``m+`` is absent before a mission starts. The mission time comes from the record (``extra=
{"mission_t": t}``) or else from the clock installed with :func:`set_mission_clock`.

Verbosity: the default shows warnings and errors, ``-v`` adds information, ``-vv`` debugging,
``-q`` leaves only errors, ``-qq`` only critical messages. Logs go to stderr; a command's results
stay on stdout, so ``--json`` output can be piped.
"""

from __future__ import annotations

import argparse
import datetime
import logging
import sys
import time
from typing import Callable, Optional

ROOT_LOGGERS = ("groundstation", "hilrig")
_mission_clock: Optional[Callable[[], Optional[float]]] = None


def add_verbosity_options(parser: argparse.ArgumentParser, *, suppress_default: bool = False) -> None:
    """Add ``-v/--verbose`` and ``-q/--quiet`` (both counted) to ``parser``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The parser of a command or subcommand.
    suppress_default : bool
        True for a subcommand's parser under a parser that has the options too: the subcommand must
        not reset a ``-v`` given before its name.
    """
    default = argparse.SUPPRESS if suppress_default else 0
    group = parser.add_argument_group("logging")
    group.add_argument("-v", "--verbose", action="count", default=default,
                       help="more log lines on stderr (-v information, -vv debugging)")
    group.add_argument("-q", "--quiet", action="count", default=default,
                       help="fewer log lines (-q errors only, -qq critical only)")


def level_for(verbose: int = 0, quiet: int = 0) -> int:
    """The logging level for ``verbose`` -v and ``quiet`` -q flags (WARNING without either)."""
    steps = [logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR, logging.CRITICAL]
    index = min(max(2 - int(verbose or 0) + int(quiet or 0), 0), len(steps) - 1)
    return steps[index]


def wall_iso(seconds: Optional[float] = None) -> str:
    """``seconds`` since the epoch (now by default) as ISO 8601 UTC with milliseconds and ``Z``."""
    when = datetime.datetime.fromtimestamp(time.time() if seconds is None else seconds, datetime.timezone.utc)
    return when.strftime("%Y-%m-%dT%H:%M:%S.") + f"{when.microsecond // 1000:03d}Z"


def wall_from_monotonic(monotonic_s: float) -> float:
    """The wall-clock time (epoch seconds) of a ``time.monotonic()`` reading taken in this process."""
    return time.time() - (time.monotonic() - monotonic_s)


def set_mission_clock(clock: Optional[Callable[[], Optional[float]]]) -> None:
    """Install ``clock()`` (mission seconds, or None before the start) for lines without their own."""
    global _mission_clock
    _mission_clock = clock


def mission_now() -> Optional[float]:
    """The mission time from the installed clock, or None."""
    if _mission_clock is None:
        return None
    try:
        return _mission_clock()
    except Exception:  # a clock that fails must never take a log line (or its thread) down with it
        return None


def stamps(mission_t: Optional[float] = None, *, wall_s: Optional[float] = None) -> dict:
    """The two timestamps of a ``--json`` record: ``{"wall": ISO UTC, "mission_t": seconds or None}``."""
    t = mission_now() if mission_t is None else mission_t
    return {"wall": wall_iso(wall_s), "mission_t": None if t is None else round(float(t), 3)}


class TwoClockFormatter(logging.Formatter):
    """Formats a record as ``WALL  m+MISSION  LEVEL  logger: message``."""

    def format(self, record: logging.LogRecord) -> str:
        t = getattr(record, "mission_t", None)
        if t is None:
            t = mission_now()
        mission = f"m+{t:8.3f}" if t is not None else " " * 10
        text = f"{wall_iso(record.created)}  {mission}  {record.levelname:<8} {record.name}: {record.getMessage()}"
        if record.exc_info and logging.getLogger(record.name).isEnabledFor(logging.DEBUG):
            text += "\n" + self.formatException(record.exc_info)
        return text


_HANDLER_MARK = "_groundstation_handler"


def configure(verbose: int = 0, quiet: int = 0, *, stream=None) -> int:
    """Send the ``groundstation`` and ``hilrig`` loggers to ``stream`` (stderr) at the level of the flags.

    Idempotent: a second call replaces the handler of the first (tests call ``main`` many times).
    Returns the level.
    """
    level = level_for(verbose, quiet)
    handler = logging.StreamHandler(sys.stderr if stream is None else stream)
    handler.setFormatter(TwoClockFormatter())
    setattr(handler, _HANDLER_MARK, True)
    for name in ROOT_LOGGERS:
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if getattr(h, _HANDLER_MARK, False)]:
            logger.removeHandler(old)
        logger.addHandler(handler)
        logger.setLevel(level)
        logger.propagate = False
    return level
