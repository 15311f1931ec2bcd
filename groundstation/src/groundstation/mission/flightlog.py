"""The flight folder: ``flight.jsonl`` (every event, action and state change, with times) and the
pictures and summaries written next to it.

Each line of ``flight.jsonl`` is one JSON object with ``t`` (seconds of the mission clock) and
``kind``:

- ``header``: the mission configuration, the vision options, where the flight ran, and the wall
  clock of the start (``wall_at_start`` ISO 8601 UTC, ``wall_at_start_s`` epoch seconds);
- ``in``: an event given to the state machine (``event`` names its class; a Nano message is under
  ``message``) -- enough to run the state machine again offline (``groundstation replay``);
- ``out``: an action the state machine asked for;
- ``log``: what the state machine said (``what`` = state, trigger, decision, safety, ...);
- ``frame``: the frame picked for a trigger (PaVE number and timestamp, error, file);
- ``decision``: the vision's full decision (without the per-point list);
- ``truth``: the simulated drone's true pose (simulation only), for the trajectory picture;
- ``link``: the XBee link's counters (frames_ok, lost, crc_errors, ...), about once a second;
- ``attitude``: the drone's pitch, roll, yaw (degrees) and vertical speed (m/s) from navdata,
  about once a second (the state machine's NavSample leaves them out; the operator's replay shows them);
- ``summary``: the outcome, at the end.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import pathlib
import threading

from ..errors import GroundStationError

LOG_NAME = "flight.jsonl"


def _clean(value):
    if isinstance(value, float):
        # full precision: the replay must give the state machine exactly the numbers it saw
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return _clean(value.item())
    return value


def check_new_flight_folder(folder) -> pathlib.Path:
    """``folder`` as a Path; ``GroundStationError`` when it already holds a flight: a new flight's
    pictures would mix with the old one's (an old ``trigger2.png`` beside a new ``trigger1.png``)."""
    folder = pathlib.Path(folder)
    if (folder / LOG_NAME).exists():
        raise GroundStationError(f"{folder} already holds a flight ({LOG_NAME}): choose another --out folder")
    if folder.exists() and not folder.is_dir():
        raise GroundStationError(f"{folder} is a file, not a folder: choose another --out folder")
    return folder


class FlightLog:
    """Appends JSON lines to ``folder/flight.jsonl``; thread-safe, flushed line by line (inside
    :meth:`batch`, once at its end). The folder must not hold a flight already
    (:func:`check_new_flight_folder`). ``on_record(record)``, when given, is called with each record
    (a dict) once it is written, on the writer's thread."""

    def __init__(self, folder, *, on_record=None):
        self.on_record = on_record
        self.folder = check_new_flight_folder(folder)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._file = open(self.folder / LOG_NAME, "w", encoding="utf-8")
        except OSError as exc:
            raise GroundStationError(f"cannot write the flight folder {self.folder}: {exc.strerror}") from None
        self._lock = threading.Lock()
        self._batches = 0        # open batch() blocks: their lines are flushed when the last one ends

    @contextlib.contextmanager
    def batch(self):
        """Flush the lines written meanwhile (by any thread) once, at the end of the block.

        The runner writes its tick's three to five lines in one: every flush is a write to the
        file, and every write lets go of the interpreter's lock, which the runner may then wait for
        (``groundstation.sched``). A reader of the file sees whole lines, at most a tick later."""
        with self._lock:
            self._batches += 1
        try:
            yield self
        finally:
            with self._lock:
                self._batches -= 1
                if not self._batches and self._file is not None:
                    self._file.flush()

    def write(self, kind: str, t: float | None, /, **fields) -> None:
        if kind == "header":
            # the wall clock (UTC) when the flight began, so that the mission times of the log can be put
            # beside a video, a radio log or another machine's log (the exports use it)
            import time

            from ..logsetup import wall_iso

            now = time.time()
            fields.setdefault("wall_at_start_s", now)
            fields.setdefault("wall_at_start", wall_iso(now))
        record = {"t": t, "kind": kind, **_clean(fields)}
        line = json.dumps(record, allow_nan=False)
        with self._lock:
            if self._file is None:
                return
            self._file.write(line + "\n")
            if not self._batches:
                self._file.flush()
        if self.on_record is not None:
            self.on_record(record)

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


def read_log(folder) -> list[dict]:
    """The records of a flight folder's log; ``GroundStationError`` naming the problem otherwise."""
    return [rec for _, rec in read_numbered_log(folder).records]


@dataclasses.dataclass
class NumberedLog:
    """The records of ``path`` with their line numbers; ``cut_line``: the number of a half-written
    last line that was dropped (a flight cut short), else None."""

    path: pathlib.Path
    records: list          # of (line number, record)
    cut_line: int | None = None


def read_numbered_log(folder) -> NumberedLog:
    """The records of a flight folder's log with their line numbers; ``GroundStationError`` naming the
    file, the line and what is wrong otherwise."""
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise GroundStationError(f"{folder} is not a flight folder (no such directory)")
    path = folder / LOG_NAME
    if not path.is_file():
        raise GroundStationError(f"{folder} is not a flight folder: {LOG_NAME} is missing")
    try:
        return _read_records(path)
    except UnicodeDecodeError as exc:
        raise GroundStationError(f"{path}: not a text file (byte {exc.start}: {exc.reason})") from None
    except OSError as exc:
        raise GroundStationError(f"{path}: cannot be read ({exc.strerror})") from None


def _read_records(path) -> NumberedLog:
    log = NumberedLog(path, [])
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                # the last line of a flight cut short may be half written: tolerate only that one
                rest = f.read()
                if rest.strip() or line.endswith("\n"):
                    raise GroundStationError(f"{path}:{n}: not JSON ({exc.msg})") from None
                log.cut_line = n
                break
            if not isinstance(rec, dict) or "kind" not in rec:
                raise GroundStationError(f"{path}:{n}: field kind: missing, not a flight log record")
            if not isinstance(rec["kind"], str):
                raise GroundStationError(f"{path}:{n}: field kind: {rec['kind']!r} is not a record kind")
            log.records.append((n, rec))
    if not log.records or log.records[0][1].get("kind") != "header":
        raise GroundStationError(f"{path}: no header record: not a flight log of this ground station")
    return log
