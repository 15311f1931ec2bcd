"""A flight log in the formats a robotics user's tools read: CSV tables and MCAP (Foxglove Studio).

``groundstation replay FOLDER --export csv`` writes ``FOLDER/csv/``:

=================  ==========================================================================
``distance.csv``   t, nano_time_ms, distance_cm, raw_cm, signal, valid (each DISTANCE)
``navdata.csv``    t, sequence, control, battery_pct, altitude_m, vx, vy (body, m/s), psi_deg,
                   forward_m_s, left_m_s (mission frame), x_m, y_m (dead reckoning)
``triggers.csv``   t, cycle, index, measured_cm, threshold_cm, x_m, y_m
``states.csv``     t, from, to, why, x_m, y_m
``events.csv``     t, what, text (every line the state machine logged)
``commands.csv``   t, action, command, roll, pitch, gaz, yaw, mode (what the mission asked for)
``truth.csv``      t, x_m, y_m, z_m, lidar_m (simulation only: the simulator's true pose)
``nano.csv``       t, name, fields as JSON (every Nano message)
=================  ==========================================================================

``--export mcap`` writes ``FOLDER/flight.mcap``: one JSON channel per topic (``/nano/distance``,
``/nano/trigger``, ``/nano/<message>``, ``/drone/navdata``, ``/mission/state``, ``/mission/log``,
``/mission/command``, ``/mission/pose`` (estimate), ``/sim/truth``, ``/vision/decision``) with a
JSON schema each, so Foxglove Studio plots any field. ``t`` is the mission time in every message;
the MCAP log time is the wall clock: the header's ``wall_at_start_s`` (every flight log has it),
else (older logs) the log file's modification time minus the flight's duration.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import pathlib

import numpy as np

from ..errors import GroundStationError
from .flightlog import read_log
from .navigation import Odometry

DEFAULT_THRESHOLDS = (150, 135, 120)   # the firmware's defaults, when the log holds no CONFIG
VALID_FLAG = 1                         # DistFlag.VALID


@dataclasses.dataclass
class FlightSeries:
    """The time series of one flight log (mission seconds; arrays of shape (N, k))."""

    folder: pathlib.Path
    distance: np.ndarray          # (N, 2): t, distance_cm (valid readings only)
    velocity: np.ndarray          # (N, 3): t, forward m/s, left m/s (mission frame)
    path: list                    # (t, x, y, state): the dead-reckoned estimate, as the mission's own
    truth: list                   # (t, x, y): simulator's true positions (world frame)
    states: list                  # (t, state) at each state change
    triggers: list                # (t, index, measured_cm)
    thresholds: tuple             # cm, farthest first
    events: list                  # the "log" records (trigger, decision, safety, state...)
    world: dict                   # the header's world (simulation) or {}
    end_t: float | None


def _records(folder, records):
    """``(n, record)`` with a check that each record is an object whose ``message``/``data``/``pose`` are
    objects too: a foreign or damaged log is one ``GroundStationError`` naming the record."""
    for n, r in enumerate(records, 1):
        for key in ("message", "data", "pose"):
            if key in r and r[key] is not None and not isinstance(r[key], dict):
                raise GroundStationError(f"{folder}: record {n} of the flight log ({r.get('kind')}): {key} is "
                                         f"not an object")
        t = r.get("t")
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float))):
            raise GroundStationError(f"{folder}: record {n} of the flight log ({r.get('kind')}): t {t!r} is not "
                                     "a number of seconds")
        yield n, r


def _flags(message) -> int:
    try:
        return int(message.get("flags", 0) or 0)
    except (TypeError, ValueError):
        return 0


def _float(value, default=np.nan):
    try:
        return float(value)
    except (TypeError, ValueError):
        return default


def load_series(folder) -> FlightSeries:
    """The time series of the flight log in ``folder`` (``GroundStationError`` for a bad folder or log)."""
    folder = pathlib.Path(folder)
    records = read_log(folder)
    header = records[0]
    distance, velocity, path, truth, states, triggers, events = [], [], [], [], [], [], []
    thresholds = None
    odo, state, start_t, end_t = Odometry(), "PREFLIGHT", None, None
    for _, r in _records(folder, records):
        t = r.get("t")
        if isinstance(t, (int, float)):
            end_t = t if end_t is None else max(end_t, t)
            start_t = t if start_t is None else min(start_t, t)
        kind = r.get("kind")
        if kind == "in" and r.get("event") == "NanoMessage":
            m = r.get("message") or {}
            if m.get("name") == "DISTANCE" and _flags(m) & VALID_FLAG and t is not None:
                distance.append((t, _float(m.get("distance_cm"))))
            elif m.get("name") == "CONFIG" and thresholds is None:
                values = [_float(m.get(f"threshold{i}_cm")) for i in (1, 2, 3)]
                if all(v == v for v in values):
                    thresholds = tuple(int(v) for v in values)
        elif kind == "in" and r.get("event") == "NavSample" and t is not None:
            odo.update(t, _float(r.get("vx"), 0.0), _float(r.get("vy"), 0.0), _float(r.get("psi_deg"), 0.0))
            velocity.append((t, odo.vx, odo.vy))
            path.append((t, odo.x, odo.y, state))
        elif kind == "truth" and t is not None:
            pose = r.get("pose") or {}
            truth.append((t, _float(pose.get("x")), _float(pose.get("y"))))
        elif kind == "log":
            events.append(r)
            data = r.get("data") or {}
            if r.get("what") == "state" and t is not None:
                state = str(data.get("to"))
                states.append((t, state))
            elif r.get("what") == "trigger" and t is not None:
                triggers.append((t, data.get("index"), _float(data.get("measured_cm"))))
    first = states[0][0] if states else (end_t or 0.0)
    states.insert(0, (min(start_t if start_t is not None else 0.0, first), "PREFLIGHT"))
    world = header.get("world") if isinstance(header.get("world"), dict) else {}
    return FlightSeries(folder, np.array(distance, float).reshape(-1, 2), np.array(velocity, float).reshape(-1, 3),
                        path, truth, states, triggers, thresholds or DEFAULT_THRESHOLDS, events, world, end_t)


# --- pictures ---------------------------------------------------------------------------------
def write_timeseries(folder, path=None) -> pathlib.Path:
    """Draw ``timeseries.png`` of the flight in ``folder``."""
    from .pictures import timeseries

    folder = pathlib.Path(folder)
    return timeseries(path or folder / "timeseries.png", load_series(folder))


def redraw_pictures(folder) -> list[pathlib.Path]:
    """Draw ``trajectory.png`` and ``timeseries.png`` of ``folder`` again from its log."""
    from .config import MissionConfig
    from .pictures import timeseries, trajectory

    folder = pathlib.Path(folder)
    series = load_series(folder)
    try:
        config = MissionConfig.from_dict(read_log(folder)[0].get("config") or {})
    except (TypeError, ValueError):
        config = None
    events = [e for e in series.events if e.get("what") in ("trigger", "decision", "safety", "state")]
    return [trajectory(folder / "trajectory.png", series.path, truth=series.truth, world=series.world,
                       events=events, config=config),
            timeseries(folder / "timeseries.png", series)]


# --- CSV --------------------------------------------------------------------------------------
def _tables(folder, records) -> dict[str, tuple[list[str], list[list]]]:
    tables = {
        "distance": (["t", "nano_time_ms", "distance_cm", "raw_cm", "signal", "valid"], []),
        "navdata": (["t", "sequence", "control", "battery_pct", "altitude_m", "vx", "vy", "psi_deg",
                     "forward_m_s", "left_m_s", "x_m", "y_m"], []),
        "triggers": (["t", "cycle", "index", "measured_cm", "threshold_cm", "x_m", "y_m"], []),
        "states": (["t", "from", "to", "why", "x_m", "y_m"], []),
        "events": (["t", "what", "text"], []),
        "commands": (["t", "action", "command", "roll", "pitch", "gaz", "yaw", "mode"], []),
        "truth": (["t", "x_m", "y_m", "z_m", "lidar_m"], []),
        "nano": (["t", "name", "fields"], []),
    }
    odo = Odometry()
    for _, r in _records(folder, records):
        t, kind = r.get("t"), r.get("kind")
        if kind == "in" and r.get("event") == "NanoMessage":
            m = dict(r.get("message") or {})
            name = m.pop("name", "?")
            tables["nano"][1].append([t, name, json.dumps(m, sort_keys=True)])
            if name == "DISTANCE":
                tables["distance"][1].append([t, m.get("time_ms"), m.get("distance_cm"), m.get("raw_cm"),
                                              m.get("signal"), int(bool(_flags(m) & VALID_FLAG))])
        elif kind == "in" and r.get("event") == "NavSample":
            if t is not None:
                odo.update(t, _float(r.get("vx"), 0.0), _float(r.get("vy"), 0.0), _float(r.get("psi_deg"), 0.0))
            tables["navdata"][1].append([t, r.get("sequence"), r.get("control"), r.get("battery_pct"),
                                         r.get("altitude_m"), r.get("vx"), r.get("vy"), r.get("psi_deg"),
                                         round(odo.vx, 4), round(odo.vy, 4), round(odo.x, 4), round(odo.y, 4)])
        elif kind == "log":
            data = r.get("data") or {}
            tables["events"][1].append([t, r.get("what"), r.get("text")])
            if r.get("what") == "trigger":
                tables["triggers"][1].append([t, data.get("cycle"), data.get("index"), data.get("measured_cm"),
                                              data.get("threshold_cm"), data.get("x"), data.get("y")])
            elif r.get("what") == "state":
                tables["states"][1].append([t, data.get("from"), data.get("to"), data.get("why"), data.get("x"),
                                            data.get("y")])
        elif kind == "out":
            tables["commands"][1].append([t, r.get("action"), r.get("command"), r.get("roll"), r.get("pitch"),
                                          r.get("gaz"), r.get("yaw"), r.get("mode")])
        elif kind == "truth":
            p = r.get("pose") or {}
            tables["truth"][1].append([t, p.get("x"), p.get("y"), p.get("z"), p.get("lidar_m")])
    return tables


def export_csv(folder, to=None) -> list[pathlib.Path]:
    """Write the flight log of ``folder`` as CSV tables into ``to`` (default ``folder/csv``)."""
    folder = pathlib.Path(folder)
    records = read_log(folder)
    out = pathlib.Path(to) if to else folder / "csv"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise GroundStationError(f"--to: cannot create the folder {out}: {exc.strerror or exc}") from None
    written = []
    for name, (columns, rows) in _tables(folder, records).items():
        if name == "truth" and not rows:
            continue
        path = out / f"{name}.csv"
        try:
            with open(path, "w", newline="", encoding="utf-8") as f:
                w = csv.writer(f)
                w.writerow(columns)
                w.writerows(rows)
        except OSError as exc:
            raise GroundStationError(f"cannot write {path}: {exc.strerror or exc}") from None
        written.append(path)
    return written


# --- MCAP -------------------------------------------------------------------------------------
def _schema_of(sample: dict) -> dict:
    def kind(v):
        if isinstance(v, bool):
            return {"type": "boolean"}
        if isinstance(v, (int, float)):
            return {"type": "number"}
        if isinstance(v, str):
            return {"type": "string"}
        if isinstance(v, dict):
            return {"type": "object"}
        if isinstance(v, list):
            return {"type": "array"}
        return {}
    return {"type": "object", "properties": {k: kind(v) for k, v in sample.items()}}


def _messages(folder, records):
    """(topic, mission t, JSON-able message) of every record worth a channel."""
    odo, state = Odometry(), "PREFLIGHT"
    for _, r in _records(folder, records):
        t, kind = r.get("t"), r.get("kind")
        if t is None:
            continue
        if kind == "in" and r.get("event") == "NanoMessage":
            m = dict(r.get("message") or {})
            name = str(m.pop("name", "unknown")).lower()
            yield f"/nano/{name}", t, {"t": t, **m}
        elif kind == "in" and r.get("event") == "NavSample":
            odo.update(t, _float(r.get("vx"), 0.0), _float(r.get("vy"), 0.0), _float(r.get("psi_deg"), 0.0))
            yield "/drone/navdata", t, {k: v for k, v in r.items() if k not in ("kind", "event")}
            yield "/mission/pose", t, {"t": t, "x_m": odo.x, "y_m": odo.y, "forward_m_s": odo.vx, "left_m_s": odo.vy,
                                       "heading_deg": odo.heading_deg, "state": state}
        elif kind == "log":
            data = r.get("data") or {}
            if r.get("what") == "state":
                state = str(data.get("to"))
                yield "/mission/state", t, {"t": t, "from": data.get("from"), "to": state, "why": data.get("why")}
            yield "/mission/log", t, {"t": t, "what": r.get("what"), "text": r.get("text"), "data": data}
        elif kind == "out":
            yield "/mission/command", t, {k: v for k, v in r.items() if k != "kind"}
        elif kind == "truth":
            yield "/sim/truth", t, {"t": t, **(r.get("pose") or {})}
        elif kind == "decision":
            yield "/vision/decision", t, {k: v for k, v in r.items() if k != "kind"}
        elif kind == "frame":
            yield "/vision/frame", t, {k: v for k, v in r.items() if k != "kind"}


def export_mcap(folder, to=None) -> pathlib.Path:
    """Write the flight log of ``folder`` as MCAP (JSON channels) to ``to`` (default ``folder/flight.mcap``)."""
    from mcap.writer import Writer

    folder = pathlib.Path(folder)
    records = read_log(folder)
    out = pathlib.Path(to) if to else folder / "flight.mcap"
    times = [r["t"] for r in records if isinstance(r.get("t"), (int, float))]
    t0, t1 = (min(times), max(times)) if times else (0.0, 0.0)
    start = records[0].get("wall_at_start_s")
    if isinstance(start, (int, float)) and not isinstance(start, bool):   # the header's wall clock of the start
        wall_at_zero_ns = int(start * 1e9)
    else:
        try:
            wall_end = (folder / "flight.jsonl").stat().st_mtime
        except OSError:
            wall_end = t1
        wall_at_zero_ns = int((wall_end - t1) * 1e9)
    messages = list(_messages(folder, records))   # a damaged record is refused before the file is written
    try:
        stream = open(out, "wb")
    except OSError as exc:
        raise GroundStationError(f"cannot write {out}: {exc.strerror or exc}") from None
    with stream:
        writer = Writer(stream)
        writer.start(profile="", library="groundstation")
        header = {k: v for k, v in records[0].items() if k not in ("kind", "t")}
        writer.add_metadata("flight", {k: json.dumps(v) if not isinstance(v, str) else v for k, v in header.items()})
        channels = {}
        for topic, t, message in messages:
            if topic not in channels:
                schema_id = writer.register_schema(name=topic.strip("/").replace("/", "."), encoding="jsonschema",
                                                   data=json.dumps(_schema_of(message)).encode())
                channels[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)
            stamp = max(0, wall_at_zero_ns + int(t * 1e9))
            writer.add_message(channels[topic], log_time=stamp, publish_time=stamp,
                               data=json.dumps(message, allow_nan=False).encode())
        writer.finish()
    return out
