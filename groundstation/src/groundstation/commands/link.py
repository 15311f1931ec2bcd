"""``groundstation listen|ping|config|mode PORT``: the Nano over its serial link (the XBee adapter).

PORT is a serial device (``/dev/ttyUSB0``), the pty of the simulated Nano (docs/hil.md), or a
pyserial URL.
"""

from __future__ import annotations

import enum
import json
import sys
import time

from ..errors import LinkError


def register(subparsers) -> None:
    listen = subparsers.add_parser("listen", help="print the Nano's messages, one a line")
    listen.add_argument("port", help="serial port of the XBee adapter (or the simulated Nano's pty)")
    listen.add_argument("--json", action="store_true", help="one JSON object a line")
    listen.add_argument("--seconds", type=float, help="stop after this many seconds")
    listen.add_argument("--count", type=int, help="stop after this many messages")
    listen.add_argument("--no-distance", action="store_true", help="leave out DISTANCE messages")
    listen.set_defaults(func=_listen)

    ping = subparsers.add_parser("ping", help="check that the Nano answers (PING -> ACK)")
    ping.add_argument("port")
    ping.add_argument("--count", type=int, default=1, help="pings to send (default %(default)s)")
    ping.add_argument("--timeout", type=float, default=0.5, help="seconds per attempt (default %(default)s)")
    ping.set_defaults(func=_ping)

    config = subparsers.add_parser(
        "config", help="show the Nano's configuration, or set it (persisted in its EEPROM)",
        description="Without options: print the configuration. With options: change those fields, "
                    "keep the others, and print the configuration in force.")
    config.add_argument("port")
    config.add_argument("--thresholds", type=int, nargs=3, metavar=("T1", "T2", "T3"),
                        help="trigger distances in cm, farthest first (default 150 135 120)")
    config.add_argument("--hysteresis", type=int, help="cm")
    config.add_argument("--safety", type=int, help="safety distance in PASSIVE mode, cm")
    config.add_argument("--rate", type=int, help="DISTANCE messages per second (0 to 50)")
    config.add_argument("--timeout", type=float, default=0.5, help="seconds per attempt (default %(default)s)")
    config.set_defaults(func=_config)

    mode = subparsers.add_parser("mode", help="switch the Nano ACTIVE (re-arms the triggers) or PASSIVE")
    mode.add_argument("port")
    mode.add_argument("mode", choices=("active", "passive"))
    mode.add_argument("--timeout", type=float, default=0.5, help="seconds per attempt (default %(default)s)")
    mode.set_defaults(func=_mode)


def _check_timeout(args):
    if args.timeout <= 0:
        raise ValueError(f"--timeout: {args.timeout:g} is not positive (seconds per attempt)")


def _open(port):
    from ..link import Link

    def status(state, text):
        print(f"link: {text}", file=sys.stderr)

    return Link(port, on_status=status).open()


def _jsonable(value):
    if isinstance(value, enum.Enum):
        return value.name if not isinstance(value, enum.Flag) else int(value)
    return value


def message_json(item) -> str:
    """One JSON line: type, seq, the fields, arrival (local monotonic seconds)."""
    import dataclasses

    m = item.message
    out = {"type": type(m).NAME, "seq": m.seq}
    for f in dataclasses.fields(m):
        if f.name != "seq":
            out[f.name] = _jsonable(getattr(m, f.name))
    out["arrival"] = round(item.arrival, 6)
    return json.dumps(out)


def _listen(args) -> int:
    from ..protocol import Distance, describe

    if args.count is not None and args.count <= 0:
        raise ValueError(f"--count: {args.count} is not positive")
    if args.seconds is not None and args.seconds <= 0:
        raise ValueError(f"--seconds: {args.seconds} is not positive")
    n = 0
    with _open(args.port) as link:
        for item in link.messages(timeout=args.seconds):
            if args.no_distance and isinstance(item.message, Distance):
                continue
            print(message_json(item) if args.json else describe(item.message), flush=True)
            n += 1
            if args.count is not None and n >= args.count:
                break
        stats = link.stats
    print(f"link: {stats['frames_ok']} frames, {stats['lost']} lost, "
          f"{sum(stats[k] for k in ('crc_errors', 'bad_length', 'unknown_msgid', 'version_mismatch'))} rejected",
          file=sys.stderr)
    return 0


def _ping(args) -> int:
    from ..protocol import Ping

    if args.count <= 0:
        raise ValueError(f"--count: {args.count} is not positive")
    _check_timeout(args)
    with _open(args.port) as link:
        for _ in range(args.count):
            t0 = time.monotonic()
            ack = link.commander.send(Ping(), timeout=args.timeout).check()
            rtt = (time.monotonic() - t0) * 1000
            print(f"ACK from the Nano: {rtt:.1f} ms (Nano time {ack.time_ms} ms)")
    return 0


def _get_config(link, timeout):
    from ..protocol import Config, GetConfig

    ack = link.commander.send(GetConfig(), timeout=timeout).check()
    item = link.wait_for(Config, timeout=max(2.0, 4 * timeout), predicate=lambda m: m.time_ms >= ack.time_ms)
    return item.message


def _print_config(c) -> None:
    print(f"thresholds   {c.threshold1_cm} {c.threshold2_cm} {c.threshold3_cm} cm")
    print(f"hysteresis   {c.hysteresis_cm} cm")
    print(f"safety       {c.safety_cm} cm")
    print(f"rate         {c.distance_rate_hz} Hz")


# the options' names, for messages that speak the user's language rather than the wire's
_OPTION = {"threshold1_cm": "--thresholds T1", "threshold2_cm": "--thresholds T2",
           "threshold3_cm": "--thresholds T3", "hysteresis_cm": "--hysteresis", "safety_cm": "--safety",
           "distance_rate_hz": "--rate"}


def check_config(fields: dict) -> None:
    """Raises ValueError naming the rule a (partial) configuration breaks.

    First the rules of SET_CONFIG, as the Nano would refuse it (protocol/messages.json): every
    field within its range, then threshold1 > threshold2 > threshold3 > safety with each gap
    between thresholds more than twice the hysteresis. Then the mission's own
    (:func:`groundstation.mission.config.check_nano_config`): a configuration the Nano accepts but
    the ground station would refuse to fly with (thresholds not ~15 cm apart, a DISTANCE rate
    under 5 Hz) is refused here too, rather than saved to the EEPROM. Only the rules whose fields
    are all given are checked, so that the options of a command line can be checked before the
    port is opened and the merged configuration after.
    """
    from ..mission.config import MissionConfig, check_nano_config
    from ..protocol import SetConfig

    for name, _wire, _code, lo, hi, _enum in SetConfig.FIELDS:
        if name in fields and not lo <= fields[name] <= hi:
            raise ValueError(f"{_OPTION[name]}: {fields[name]} is out of range {lo}..{hi}")
    t = [fields.get(f"threshold{i}_cm") for i in (1, 2, 3)]
    for i in (0, 1):
        if t[i] is not None and t[i + 1] is not None and not t[i] > t[i + 1]:
            raise ValueError(f"--thresholds: farthest first, each smaller than the one before "
                             f"(T{i + 1} {t[i]} <= T{i + 2} {t[i + 1]})")
    if t[2] is not None and fields.get("safety_cm") is not None and not t[2] > fields["safety_cm"]:
        raise ValueError(f"--thresholds T3 {t[2]} must be more than the safety distance {fields['safety_cm']}")
    h = fields.get("hysteresis_cm")
    if h is not None:
        for i in (0, 1):
            if t[i] is not None and t[i + 1] is not None and not t[i] - t[i + 1] > 2 * h:
                raise ValueError(f"--thresholds: the gap T{i + 1}-T{i + 2} ({t[i] - t[i + 1]} cm) must be more "
                                 f"than twice the hysteresis ({h} cm)")
    problems = check_nano_config(MissionConfig(), fields)
    if problems:
        raise ValueError(f"--{problems[0]} (the mission would refuse to take off)")


def _config(args) -> int:
    from ..protocol import SetConfig

    changes = {}
    if args.thresholds is not None:
        changes.update(threshold1_cm=args.thresholds[0], threshold2_cm=args.thresholds[1],
                       threshold3_cm=args.thresholds[2])
    if args.hysteresis is not None:
        changes["hysteresis_cm"] = args.hysteresis
    if args.safety is not None:
        changes["safety_cm"] = args.safety
    if args.rate is not None:
        changes["distance_rate_hz"] = args.rate
    _check_timeout(args)
    check_config(changes)  # before the port: a mistake on the command line needs no Nano
    with _open(args.port) as link:
        current = _get_config(link, args.timeout)
        if changes:
            fields = {name: getattr(current, name) for name in (
                "threshold1_cm", "threshold2_cm", "threshold3_cm", "hysteresis_cm", "safety_cm",
                "distance_rate_hz")}
            fields.update(changes)
            check_config(fields)  # with the Nano's other fields, e.g. the new T3 under its safety distance
            link.commander.send(SetConfig(**fields), timeout=args.timeout).check()  # ValueError names a bad field
            current = _get_config(link, args.timeout)
        _print_config(current)
    return 0


def _mode(args) -> int:
    from ..protocol import Mode, OpMode, SetMode

    wanted = OpMode.ACTIVE if args.mode == "active" else OpMode.PASSIVE
    _check_timeout(args)
    with _open(args.port) as link:
        ack = link.commander.send(SetMode(mode=wanted), timeout=args.timeout).check()
        try:
            item = link.wait_for(Mode, timeout=2.0, predicate=lambda m: m.time_ms >= ack.time_ms)
            m = item.message
            print(f"mode {getattr(m.mode, 'name', m.mode)} ({getattr(m.reason, 'name', m.reason)})")
        except LinkError:
            print(f"mode {wanted.name} acknowledged (no MODE message seen)")
    return 0
