"""Offline replay of a flight folder: the vision on the logged trigger frames, the state machine on the
logged events; does it come to the same decision and the same flight?

The state machine is pure and every event it was given is in ``flight.jsonl`` (``in`` records),
so the replay must reproduce the logged states exactly; the vision runs again on the saved frames
(lossless PNGs of the decoded pictures), and its decision replaces the logged one in the event
stream, so a change in the vision shows up as a different flight.
"""

from __future__ import annotations

import dataclasses
import pathlib

from ..errors import GroundStationError
from .config import MissionConfig
from .events import DecisionResult, Finished, LogEvent, event_from_dict
from .flightlog import read_numbered_log
from .machine import Mission
from .table import State
from .pictures import read_png


@dataclasses.dataclass
class ReplayReport:
    folder: str
    logged_decisions: dict           # cycle -> (side, confidence)
    replayed_decisions: dict
    logged_states: list
    replayed_states: list
    logged_outcome: str | None
    replayed_outcome: str | None
    notes: list
    partial: bool = False            # the log was cut short (no summary): compared as far as it goes

    @property
    def same_decision(self) -> bool:
        return all(self.replayed_decisions.get(c, (None,))[0] == side
                   for c, (side, _) in self.logged_decisions.items())

    @property
    def same_flight(self) -> bool:
        return self.logged_states == self.replayed_states and self.logged_outcome == self.replayed_outcome

    @property
    def ok(self) -> bool:
        return self.same_decision and self.same_flight

    def lines(self) -> list[str]:
        out = [f"flight folder   {self.folder}"]
        if not self.logged_decisions:
            out.append("decision        none was made in this flight")
        for c, (side, conf) in sorted(self.logged_decisions.items()):
            r = self.replayed_decisions.get(c)
            again = "missing" if r is None else f"{r[0]} (confidence {r[1]:.2f})"
            out.append(f"decision {c}      logged {side} (confidence {conf:.2f}); replayed {again}: "
                       f"{'same' if r is not None and r[0] == side else 'DIFFERENT'}")
        out.append(f"states          {' > '.join(self.logged_states)}")
        if self.replayed_states != self.logged_states:
            out.append(f"replayed        {' > '.join(self.replayed_states)}  (DIFFERENT)")
        out.append(f"outcome         logged {self.logged_outcome}; replayed {self.replayed_outcome}")
        out += [f"note            {n}" for n in self.notes]
        same = "same decision, same flight" + (" as far as the log goes (it was cut short)" if self.partial else "")
        out.append("RESULT          " + (same if self.ok else "DIFFERENT"))
        return out


def _fail(path, n, field, text):
    """The one line of a replay that cannot go on: the file, the line, the field."""
    raise GroundStationError(f"{path}:{n}: field {field}: {text}")


def _split(exc) -> tuple[str | None, str]:
    """("name", "what is wrong") of a ValueError that names its parameter first ("name: ..."), else (None, text)."""
    name, sep, rest = str(exc).partition(": ")
    return (name, rest) if sep and name and " " not in name else (None, str(exc))


def _analyzer_options(path, vision) -> dict:
    """The header's vision options, checked against the Analyzer of this version."""
    import inspect

    from ..vision import Analyzer

    if not isinstance(vision, dict):
        _fail(path, 1, "vision", f"expected an object of vision options, got {type(vision).__name__}")
    known = {name for name, p in inspect.signature(Analyzer).parameters.items() if p.kind == p.KEYWORD_ONLY}
    for key in vision:
        if key not in known:
            _fail(path, 1, f"vision.{key}", "not an option of this ground station's vision (a log from a newer "
                  "or another version?)")
    try:
        Analyzer(**vision)
    except (TypeError, ValueError, GroundStationError) as exc:
        name, text = _split(exc)
        _fail(path, 1, f"vision.{name}" if name in vision else "vision", text if name in vision else str(exc))
    return vision


def _mission_config(path, config) -> MissionConfig:
    if not isinstance(config, dict):
        _fail(path, 1, "config", f"expected an object of mission settings, got {type(config).__name__}")
    old = "preflight_margin_cm" not in config and config
    try:
        cfg = MissionConfig.from_dict(config)
    except (TypeError, ValueError) as exc:
        name, text = _split(exc)
        _fail(path, 1, f"config.{name}" if name in config else "config", text if name in config else str(exc))
    if old:
        # written before the mission read the Nano's CONFIG: its flights assumed the factory one
        cfg = dataclasses.replace(cfg, assume_factory_nano_config=True)
    return cfg


def _logged_vision(path, records) -> tuple[dict, dict, dict]:
    """The logged decisions (cycle -> (side, confidence)), frame files (cycle -> index -> file) and
    offsets from the line the decisions were given (cycle -> m or None)."""
    logged, frames, offsets = {}, {}, {}
    for n, r in records:
        kind = r["kind"]
        if kind not in ("decision", "frame"):
            continue
        need = {"decision": (("side", str), ("confidence", (int, float))),
                "frame": (("cycle", int), ("index", int), ("file", str))}[kind]
        for name, typ in need:
            if name not in r:
                _fail(path, n, name, f"missing from the {kind} record")
            if not isinstance(r[name], typ) or isinstance(r[name], bool):
                _fail(path, n, name, f"{r[name]!r} is not a valid value in the {kind} record")
        cycle = r.get("cycle", 1)
        if not isinstance(cycle, int) or isinstance(cycle, bool):
            _fail(path, n, "cycle", f"{cycle!r} is not an approach number")
        if kind == "decision":
            logged[cycle] = (r["side"], float(r["confidence"]))
            offset = ((r.get("details") or {}).get("symmetric") or {}).get("offset_from_line_m")
            if isinstance(offset, (int, float)) and not isinstance(offset, bool):
                offsets[cycle] = float(offset)
        else:
            if r["index"] not in (1, 2, 3):
                _fail(path, n, "index", f"{r['index']!r} is not a trigger (1, 2 or 3)")
            frames.setdefault(cycle, {})[r["index"]] = r["file"]
    # The offset from the line each decision was given (mirror-exact vision's tie-break), by cycle.
    frames_offsets = {c: offsets.get(c) for c in frames}
    return logged, frames, frames_offsets


def _vision_again(folder: pathlib.Path, frames, options, offsets=None) -> tuple[dict, list]:
    from ..vision import Analyzer

    replayed, notes = {}, []
    for cycle, files in sorted(frames.items()):
        if sorted(files) != [1, 2, 3]:
            notes.append(f"cycle {cycle}: only frames {sorted(files)} were logged, no decision to replay")
            continue
        analyzer = Analyzer(**options)
        for index in (1, 2, 3):
            picture = folder / files[index]
            if not picture.is_file():
                raise GroundStationError(f"{folder}: the frame of trigger {index} ({files[index]}) is missing")
            analyzer.add(read_png(picture), index)
        d = analyzer.decide(offset_from_line_m=(offsets or {}).get(cycle))
        replayed[cycle] = (d.side, float(d.confidence), d)
    return replayed, notes


def replay(folder, *, partial: bool = False) -> ReplayReport:
    """Replay the flight in ``folder``.

    Parameters
    ----------
    folder : path
        A flight folder (``flight.jsonl`` and the trigger frames).
    partial : bool
        Replay a log cut short (no summary, or a half-written last line) as far as it goes, with a
        warning; without it such a log is refused.

    Raises
    ------
    GroundStationError
        One line naming the file, the line and the field when the log is malformed, foreign (a
        newer version's), cut short (unless ``partial``), or holds nothing to compare.
    """
    folder = pathlib.Path(folder)
    log = read_numbered_log(folder)
    path, records = log.path, log.records
    header = records[0][1]
    config = _mission_config(path, header.get("config", {}))
    options = _analyzer_options(path, header.get("vision") or {})
    for n, r in records:
        if "data" in r and not isinstance(r["data"], dict):
            _fail(path, n, "data", f"expected an object, got {type(r['data']).__name__}")
        if "t" in r and r["t"] is not None and (isinstance(r["t"], bool) or not isinstance(r["t"], (int, float))):
            _fail(path, n, "t", f"{r['t']!r} is not a time in seconds")
    inputs = [(n, r) for n, r in records if r["kind"] == "in"]
    logged_states = []
    for n, r in records:
        if r["kind"] == "log" and r.get("what") == "state":
            to = r.get("data", {}).get("to")
            if not isinstance(to, str):
                _fail(path, n, "data.to", "missing from the state record")
            logged_states.append(to)
    logged_dec, frames, offsets = _logged_vision(path, records)
    if not inputs and not logged_states and not logged_dec and not frames:
        raise GroundStationError(f"{path}: nothing to compare: the log holds no event and no state change "
                                 f"({len(records)} record{'s' if len(records) > 1 else ''}, the header "
                                 f"{'only' if len(records) == 1 else 'and no flight'})")
    summaries = [(n, r) for n, r in records if r["kind"] == "summary"]
    if not summaries or log.cut_line is not None:
        n = log.cut_line if log.cut_line is not None else records[-1][0]
        if not partial:
            why = "half written" if log.cut_line is not None else "the last record, and there is no summary"
            _fail(path, n, "summary", f"the log is cut short (line {n} is {why}): the flight ended abruptly; "
                  "groundstation replay --partial replays it as far as it goes")
    replayed_dec, notes = _vision_again(folder, frames, options, offsets)
    decisions = [v[2] for _, v in sorted(replayed_dec.items())]

    mission = Mission(config)
    states, finished, last_event_states = [], None, 0
    for n, r in inputs:
        data = {k: v for k, v in r.items() if k not in ("kind",)}
        try:
            event = event_from_dict(data)
        except (TypeError, ValueError) as exc:
            field, text = _split(exc)
            _fail(path, n, field or "event", f"{text} (a {r.get('event')!r} event)")
        try:
            if isinstance(event, DecisionResult) and decisions:
                d = decisions.pop(0)
                event = DecisionResult(event.t, d.side, d.bearing_deg, float(d.confidence), d.reason, event.cycle,
                                       d.probe_side)
            actions = mission.step(event)
        except (TypeError, ValueError, KeyError, AttributeError) as exc:
            raise GroundStationError(f"{path}:{n}: logged event ({r.get('event')}) cannot be replayed: "
                                     f"{type(exc).__name__} {exc}") from None
        last_event_states = 0
        for action in actions:
            if isinstance(action, LogEvent) and action.kind == "state":
                states.append(action.data["to"])
                last_event_states += 1
            elif isinstance(action, Finished):
                finished = action
    if config.assume_factory_nano_config:
        notes.append("a log from before the Nano's CONFIG was read: replayed with the factory configuration, "
                     "states compared by their old names (BRAKE, BACKOFF, HOLD)")
        states = [_old_name(s) for s in states]
    logged_outcome = summaries[-1][1].get("outcome") if summaries else None
    if not summaries:
        # A flight cut short (the laptop died, the log truncated): the events the log kept are
        # replayed; the state changes of the last events may not have been written before the cut.
        notes.append("WARNING: the log has no summary: the flight was cut short; partial replay")
        extra = len(states) - len(logged_states)
        if states[:len(logged_states)] == logged_states and 0 <= extra <= last_event_states:
            states = states[:len(logged_states)]
        finished = None
    return ReplayReport(str(folder), logged_dec, {c: v[:2] for c, v in replayed_dec.items()}, logged_states, states,
                        logged_outcome, finished.outcome if finished else None, notes, partial=not summaries)


def _old_name(state: str) -> str:
    try:
        return State(state).family
    except ValueError:
        return state
