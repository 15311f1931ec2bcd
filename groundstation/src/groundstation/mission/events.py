"""What goes into the mission state machine (events) and what comes out (actions).

Plain frozen dataclasses with a time ``t`` in seconds of the mission clock. Every event can be
written to the flight log as one JSON object and read back (:func:`event_to_dict`,
:func:`event_from_dict`), which is what makes an offline replay possible.
"""

from __future__ import annotations

import dataclasses
import enum

from ..protocol import MESSAGES_BY_NAME


# --- events (inputs) -----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Tick:
    """The control loop's clock; ``video_frames`` counts decoded frames so far, ``video_age`` is the
    time since the newest one arrived (None before the first)."""

    t: float
    video_frames: int = 0
    video_age: float | None = None


@dataclasses.dataclass(frozen=True)
class NanoMessage:
    """A message from the Nano (a ``groundstation.protocol`` message object)."""

    t: float
    message: object


@dataclasses.dataclass(frozen=True)
class NavSample:
    """One navdata packet, in the drone's units: m/s body frame (vx forward, vy right), degrees."""

    t: float
    sequence: int
    control: str            # ControlState name: LANDED, FLYING, HOVERING, TAKING_OFF, LANDING, ...
    battery_pct: float
    altitude_m: float
    vx: float
    vy: float
    psi_deg: float          # yaw, clockwise positive
    emergency: bool = False
    battery_low: bool = False


@dataclasses.dataclass(frozen=True)
class FrameResult:
    """The runner found (or not) the frame for trigger ``index``."""

    t: float
    index: int
    ok: bool
    error_ms: float | None = None     # capture time minus trigger time
    frame_number: int | None = None
    reason: str = ""


@dataclasses.dataclass(frozen=True)
class DecisionResult:
    """The vision's decision (``side`` "left", "right" or "none"), sent by the vision worker by itself
    right after frame 3 of approach ``cycle`` (None in logs written before the field: the current one)."""

    t: float
    side: str
    bearing_deg: float | None
    confidence: float
    reason: str = ""
    cycle: int | None = None
    # The side the LIDAR may probe when the mission does not take ``side`` (``vision.Decision.probe_side``;
    # "none" in logs written before the field).
    probe_side: str = "none"


@dataclasses.dataclass(frozen=True)
class CameraSighting:
    """The camera's cruise watch (``groundstation.vision.watch``) on one frame of the cruise that began
    at mission time ``cruise_t``: ``points`` obstacle points in the hull's way, the nearest at
    ``nearest_m``, laterally from ``left_m`` to ``right_m`` (m, positive left of the beam);
    ``blocked`` when there are enough of them to act on. Sent for every watched frame, blocked or not."""

    t: float
    cruise_t: float
    blocked: bool
    points: int
    nearest_m: float | None = None
    left_m: float | None = None
    right_m: float | None = None
    tracks: int = 0
    within_m: float = 0.0
    frame_number: int | None = None


@dataclasses.dataclass(frozen=True)
class CommandResult:
    """The answer to a Nano command the mission asked for (``ok``: ACK)."""

    t: float
    command: str
    ok: bool
    detail: str = ""


@dataclasses.dataclass(frozen=True)
class Abort:
    """The operator asked to stop (Ctrl-C): land, as ``Operator("land")`` (kept: older logs hold it)."""

    t: float
    reason: str = "operator abort"


OPERATOR_COMMANDS = ("hover", "land", "emergency")


@dataclasses.dataclass(frozen=True)
class Operator:
    """A command from the operator (console, dashboard): ``command`` is one of
    :data:`OPERATOR_COMMANDS`. "hover" holds position until the next command (or lands after
    ``operator_hover_timeout_s``), "land" lands, "emergency" cuts the motors."""

    t: float
    command: str

    def __post_init__(self):
        if self.command not in OPERATOR_COMMANDS:
            raise ValueError(f"command: {self.command!r} is not one of {', '.join(OPERATOR_COMMANDS)}")


EVENTS = {cls.__name__: cls for cls in (Tick, NanoMessage, NavSample, FrameResult, DecisionResult,
                                         CameraSighting, CommandResult, Abort, Operator)}


# --- actions (outputs) ---------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class DroneCommand:
    """``command``: takeoff, land, hover, move (roll > 0 right, pitch < 0 forward, fractions), emergency."""

    command: str
    roll: float = 0.0
    pitch: float = 0.0
    gaz: float = 0.0
    yaw: float = 0.0


@dataclasses.dataclass(frozen=True)
class NanoCommand:
    """``SET_MODE`` to ``mode`` ("ACTIVE" re-arms the triggers), ``GET_CONFIG`` (``mode`` unused:
    the Nano answers with CONFIG, delivered as a NanoMessage), or ``SET_CONFIG`` with ``config``, the
    values of ``groundstation.mission.config.NANO_FIELDS`` in that order; answered by a CommandResult."""

    command: str
    mode: str = "ACTIVE"
    config: tuple = ()


@dataclasses.dataclass(frozen=True)
class RequestFrame:
    """Find the video frame of trigger ``index`` (Nano time ``time_ms``) and give it to the vision;
    after frame 3 the vision decides by itself and sends a :class:`DecisionResult`."""

    index: int
    time_ms: int
    measured_cm: int
    cycle: int


@dataclasses.dataclass(frozen=True)
class LogEvent:
    """Something worth a line in the flight log (and on the console)."""

    kind: str
    text: str
    data: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Finished:
    """The mission is over; ``success`` only when the goal was reached and the drone landed."""

    outcome: str
    success: bool
    reason: str


ACTIONS = {cls.__name__: cls for cls in (DroneCommand, NanoCommand, RequestFrame, LogEvent, Finished)}


# --- JSON ---------------------------------------------------------------------------------------
def _plain(value):
    """A JSON-able form of a message field: enums by value, bytes as hex, nested records as dicts
    (a signed command that a port echoes back carries its ``Signature``)."""
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return value


def message_to_dict(message) -> dict:
    out = {"name": message.NAME}
    for f in dataclasses.fields(message):
        out[f.name] = _plain(getattr(message, f.name))
    return out


def _check_value(name: str, annotation: str, value) -> None:
    """ValueError naming ``name`` when ``value`` is not of the (simple) annotated type."""
    optional = annotation.endswith("| None")
    base = annotation.split("|")[0].strip()
    if value is None:
        if not optional:
            raise ValueError(f"{name}: null, expected {base}")
        return
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if base == "float" and not number or base == "int" and not (number and float(value).is_integer()):
        raise ValueError(f"{name}: {value!r} is not a number ({base})")
    if base == "str" and not isinstance(value, str) or base == "bool" and not isinstance(value, bool):
        raise ValueError(f"{name}: {value!r} is not a {base}")


def message_from_dict(data: dict):
    """The Nano message logged by :func:`message_to_dict`; ValueError naming the bad field."""
    if not isinstance(data, dict):
        raise ValueError(f"message: expected an object, got {type(data).__name__}")
    cls = MESSAGES_BY_NAME.get(data.get("name"))
    if cls is None:
        raise ValueError(f"message.name: unknown Nano message {data.get('name')!r}")
    kw = {}
    for name, _wire, _code, lo, hi, _enum in cls.FIELDS:
        if name not in data:
            raise ValueError(f"message.{name}: missing from {cls.NAME}")
        v = data[name]
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ValueError(f"message.{name}: {v!r} is not an integer in {lo}..{hi}")
        kw[name] = v
    if "seq" in data:
        kw["seq"] = data["seq"]
    return cls(**kw)


def event_to_dict(event) -> dict:
    out = {"event": type(event).__name__}
    for f in dataclasses.fields(event):
        v = getattr(event, f.name)
        out[f.name] = message_to_dict(v) if f.name == "message" else _plain(v)
    return out


def event_from_dict(data: dict):
    """The event logged by :func:`event_to_dict`; ValueError naming the bad or missing field."""
    cls = EVENTS.get(data.get("event"))
    if cls is None:
        raise ValueError(f"event: unknown event {data.get('event')!r}")
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ValueError(f"{f.name}: missing from {cls.__name__}")
            continue
        if f.name == "message":
            kw[f.name] = message_from_dict(data[f.name])
        else:
            _check_value(f.name, str(f.type), data[f.name])
            kw[f.name] = data[f.name]
    return cls(**kw)


def action_to_dict(action) -> dict:
    out = {"action": type(action).__name__}
    for f in dataclasses.fields(action):
        out[f.name] = _plain(getattr(action, f.name))
    return out
