"""``groundstation listen|ping|config|mode --port PORT``: the Nano over its serial link (the XBee adapter).

PORT is a serial device (``/dev/ttyUSB0``), the pty of the simulated Nano (docs/hil.md), or a
pyserial URL.
"""

from __future__ import annotations

import enum
import json
import sys
import time

from ..errors import LinkError


PORT_HELP = ("the XBee adapter's serial port, the simulated Nano's pty or a pyserial URL (default: [link] port of "
             "the configuration file, else the only likely XBee of `groundstation ports`)")


TIMEOUT_HELP = "seconds per attempt (default %(default)s)"


def add_port_option(p, *, positional_alias: bool = True) -> None:
    """``--port PORT`` (and, for old scripts, the deprecated positional PORT)."""
    p.add_argument("--port", dest="port", metavar="PORT", help=PORT_HELP)
    if positional_alias:
        p.add_argument("old_port", nargs="?", metavar="PORT", help="deprecated: the same as --port PORT")


def register(subparsers) -> None:
    from .configfile import add_config_options

    listen = subparsers.add_parser("listen", help="print the Nano's messages, one a line (Ctrl-C: statistics, exit 0)")
    add_port_option(listen)
    listen.add_argument("--json", action="store_true",
                        help="one JSON object a line, with wall-clock (UTC) and monotonic arrival times")
    listen.add_argument("--seconds", type=float, metavar="S", help="stop after this many seconds (default: Ctrl-C)")
    listen.add_argument("--count", type=int, metavar="N", help="stop after this many messages")
    listen.add_argument("--no-distance", action="store_true", help="leave out DISTANCE messages")
    add_config_options(listen)
    listen.set_defaults(func=_listen)

    ping = subparsers.add_parser("ping", help="check that the Nano answers (PING -> ACK)")
    add_port_option(ping)
    ping.add_argument("--count", type=int, default=1, metavar="N", help="pings to send (default %(default)s)")
    ping.add_argument("--timeout", type=float, default=0.5, metavar="S", help=TIMEOUT_HELP)
    add_config_options(ping)
    ping.set_defaults(func=_ping)

    config = subparsers.add_parser(
        "config", help="show the Nano's configuration, or set it (persisted in its EEPROM)",
        description="Without options: print the configuration. With options: change those fields, "
                    "keep the others, and print the configuration in force.")
    add_port_option(config)
    config.add_argument("--thresholds", type=int, nargs=3, metavar=("T1", "T2", "T3"),
                        help="trigger distances in cm, farthest first (default 150 135 120)")
    config.add_argument("--hysteresis", type=int, metavar="CM", help="re-arm margin above each threshold, cm")
    config.add_argument("--safety", type=int, metavar="CM", help="safety distance in PASSIVE mode, cm")
    config.add_argument("--rate", type=int, metavar="HZ", help="DISTANCE messages per second (0 to 50)")
    config.add_argument("--timeout", type=float, default=0.5, metavar="S", help=TIMEOUT_HELP)
    add_config_options(config)
    config.set_defaults(func=_config)

    mode = subparsers.add_parser("mode", help="switch the Nano ACTIVE (re-arms the triggers) or PASSIVE")
    add_port_option(mode)
    mode.add_argument("mode", choices=("active", "passive"), help="active: triggers armed; passive: safety only")
    mode.add_argument("--timeout", type=float, default=0.5, metavar="S", help=TIMEOUT_HELP)
    add_config_options(mode)
    mode.set_defaults(func=_mode)


def resolve_port(args, *, comports=None) -> str:
    """The port of ``args``: --port, the deprecated positional, the configuration file, the one XBee."""
    import logging

    from ..ports import choose_port
    from .configfile import load_settings

    old = getattr(args, "old_port", None)
    if old and args.port and old != args.port:
        raise ValueError(f"--port: given twice ({args.port} and the positional {old})")
    if old:
        # INFO, not WARNING: scripts that parse stderr keep working; -v shows it
        logging.getLogger(__name__).info("the positional PORT is deprecated: use --port %s", old)
    port = args.port or old
    if not port:
        port = load_settings(args).get("link", "port") or None
    return choose_port(port, comports=comports)


def _check_timeout(args):
    if args.timeout <= 0:
        raise ValueError(f"--timeout: {args.timeout:g} is not positive (seconds per attempt)")


def check_port_exists(port: str) -> None:
    """A device path that is missing or may not be opened: ``LinkError`` with the ports there are / the fix."""
    import os

    from ..ports import missing_port_hint, permission_hint

    if "://" in port or not port.startswith("/dev/"):
        return
    if not os.path.exists(port):
        raise LinkError(f"{port}: no such serial port ({missing_port_hint(port)}; see groundstation ports)")
    if not os.access(port, os.R_OK | os.W_OK):
        raise LinkError(permission_hint(port))


def _open(port):
    from ..link import Link

    def status(state, text):
        print(f"link: {text}", file=sys.stderr)

    check_port_exists(port)
    return Link(port, on_status=status).open()


def _jsonable(value):
    if isinstance(value, enum.Enum):
        return value.name if not isinstance(value, enum.Flag) else int(value)
    return value


def message_json(item, mission_t=None) -> str:
    """One JSON line: type, seq, the fields, ``arrival`` (local monotonic seconds), ``wall`` (its UTC
    wall-clock time, ISO 8601) and ``mission_t`` (mission seconds, None outside a mission)."""
    import dataclasses

    from ..logsetup import wall_from_monotonic, wall_iso

    m = item.message
    out = {"type": type(m).NAME, "seq": m.seq}
    for f in dataclasses.fields(m):
        if f.name != "seq":
            out[f.name] = _jsonable(getattr(m, f.name))
    out["arrival"] = round(item.arrival, 6)
    out["wall"] = wall_iso(wall_from_monotonic(item.arrival))
    out["mission_t"] = None if mission_t is None else round(mission_t, 3)
    return json.dumps(out)


def _listen(args) -> int:
    from ..protocol import Distance, describe

    if args.count is not None and args.count <= 0:
        raise ValueError(f"--count: {args.count} is not positive")
    if args.seconds is not None and args.seconds <= 0:
        raise ValueError(f"--seconds: {args.seconds} is not positive")
    port = resolve_port(args)
    n = 0
    with _open(port) as link:
        try:
            for item in link.messages(timeout=args.seconds):
                if args.no_distance and isinstance(item.message, Distance):
                    continue
                print(message_json(item) if args.json else describe(item.message), flush=True)
                n += 1
                if args.count is not None and n >= args.count:
                    break
        except KeyboardInterrupt:   # Ctrl-C is how one usually stops listening: not an error
            pass
        stats = link.stats
    print(f"link: {n} messages shown; {stats['frames_ok']} frames, {stats['lost']} lost, "
          f"{sum(stats[k] for k in ('crc_errors', 'bad_length', 'unknown_msgid', 'version_mismatch'))} rejected",
          file=sys.stderr)
    return 0


def _ping(args) -> int:
    from ..protocol import Ping

    if args.count <= 0:
        raise ValueError(f"--count: {args.count} is not positive")
    _check_timeout(args)
    with _open(resolve_port(args)) as link:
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
    with _open(resolve_port(args)) as link:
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
    with _open(resolve_port(args)) as link:
        ack = link.commander.send(SetMode(mode=wanted), timeout=args.timeout).check()
        try:
            item = link.wait_for(Mode, timeout=2.0, predicate=lambda m: m.time_ms >= ack.time_ms)
            m = item.message
            print(f"mode {getattr(m.mode, 'name', m.mode)} ({getattr(m.reason, 'name', m.reason)})")
        except LinkError:
            print(f"mode {wanted.name} acknowledged (no MODE message seen)")
    return 0
