"""``groundstation xbee setup|status``: configure and inspect the link's two XBee radios.

``setup`` gives both radios of the pair the same channel, PAN ID and a fresh AES-128 key, 57600
baud, transparent mode and a node name each, stores the settings (ATWR) and reads them back. The
radios are configured one after the other on their USB adapter: on ``--port`` and then on
``--second-port``, or on the same port after a prompt to swap them (``--yes``: no prompt, wait until
a different radio answers there). The key is never printed or stored: to rotate it, run ``setup``
again on both radios.
"""

from __future__ import annotations

import time

from .. import xbee
from ..checks import check_range

SWAP_TIMEOUT_S = 120.0   # --yes: how long to wait for the second radio on the same port
SWAP_POLL_S = 0.5


def integer(text: str) -> int:
    return int(text, 0)  # 15, 0x0F and 0o17 alike


def register(subparsers) -> None:
    parser = subparsers.add_parser("xbee", help="set up the link's XBee radios (AES, channel, PAN) or show one's state")
    sub = parser.add_subparsers(dest="xbee_command", metavar="ACTION")
    sub.required = True

    setup = sub.add_parser("setup", help="configure both radios of the pair, one after the other",
                           description=__doc__.split("\n\n")[1])
    setup.add_argument("--port", required=True,
                       help="serial port of the USB adapter holding the first radio (the ground station's)")
    setup.add_argument("--second-port", help="port of the second radio, the Nano's (default: the same port, "
                                             "after a swap)")
    setup.add_argument("--yes", action="store_true",
                       help="do not prompt for the swap: wait until a different radio answers on --port")
    setup.add_argument("--channel", type=integer, default=xbee.DEFAULT_CHANNEL,
                       help=f"802.15.4 channel 0x0C-0x17 (default 0x{xbee.DEFAULT_CHANNEL:02X})")
    setup.add_argument("--pan-id", type=integer, help="PAN ID 0-0xFFFE (default: random)")
    setup.add_argument("--names", nargs=2, default=("groundstation", "drone-nano"), metavar=("FIRST", "SECOND"),
                       help="node names (NI) of the two radios (default: %(default)s)")
    setup.add_argument("--swap-timeout", type=float, default=SWAP_TIMEOUT_S,
                       help="seconds --yes waits for the second radio (default %(default)s)")
    setup.add_argument("--guard-time", type=float, default=xbee.GUARD_TIME_S,
                       help="the radios' command mode guard time GT in seconds (default %(default)s)")
    setup.set_defaults(func=_setup)

    status = sub.add_parser("status", help="show a radio's firmware, channel, PAN, encryption, baud, RSSI")
    status.add_argument("--port", required=True, help="serial port of the radio's USB adapter")
    status.add_argument("--guard-time", type=float, default=xbee.GUARD_TIME_S,
                        help="the radio's command mode guard time GT in seconds (default %(default)s)")
    status.set_defaults(func=_status)


def _progress(port):
    def show(baud):
        print(f"  trying {port} at {baud} baud ...", flush=True)
    return show


def _describe(status: xbee.RadioStatus) -> list[str]:
    rssi = "no packet received since power-up" if status.rssi_dbm is None else f"{status.rssi_dbm} dBm"
    rate = status.baud_setting_rate
    return [
        f"port        {status.port} (answered at {status.baud} baud)",
        f"firmware    {status.firmware:X}" + (" (802.15.4)" if status.firmware >> 12 == 1 else ""),
        f"hardware    {status.hardware:X} ({status.hardware_name})",
        f"channel     0x{status.channel:02X} ({2405 + 5 * (status.channel - 11)} MHz)",
        f"PAN ID      0x{status.pan_id:04X}",
        f"encryption  {'on (AES-128)' if status.encryption else 'off'}",
        f"baud        {rate if rate else 'unknown'} (BD={status.baud_setting})",
        f"mode        {'transparent' if status.api_mode == 0 else 'API'} (AP={status.api_mode})",
        f"node name   {status.node_name}",
        f"address     MY 0x{status.address:X}, sends to DH/DL 0x{status.destination:X}",
        f"last RSSI   {rssi}",
        f"serial      {status.serial_number >> 32:08X} {status.serial_number & 0xFFFFFFFF:08X}",
    ]


def _status(args) -> int:
    check_range(args.guard_time, "--guard-time", 0.0, 10.0)
    with xbee.open_radio(args.port, guard_time=args.guard_time, progress=_progress(args.port)) as radio:
        status = xbee.read_status(radio)
    print("\n".join(_describe(status)))
    problems = status.problems()
    if problems:
        raise xbee.XBeeError(f"not ready for the link: {'; '.join(problems)} (run groundstation xbee setup)")
    return 0


def _configure_one(port, settings, name, guard_time, label, *, address, destination, expect_other_than=None,
                   baud=None):
    bauds = xbee.USUAL_BAUDS if baud is None else (baud, *(b for b in xbee.USUAL_BAUDS if b != baud))
    with xbee.open_radio(port, bauds=bauds, guard_time=guard_time, progress=_progress(port)) as radio:
        before = xbee.read_status(radio)
        if expect_other_than is not None and before.serial_number == expect_other_than:
            raise xbee.XBeeError(f"{label} radio on {port} is the first one again (serial "
                                 f"{before.serial_number:016X}): plug in the other radio")
        print(f"{label} radio: {before.hardware_name}, firmware {before.firmware:X}, found at {radio.baud} baud")
        status = xbee.configure(radio, settings, name, address=address, destination=destination)
    print(f"{label} radio: channel 0x{status.channel:02X}, PAN 0x{status.pan_id:04X}, AES on, "
          f"{status.baud_setting_rate} baud, transparent, name {status.node_name!r}: written and read back")
    return status


def _wait_for_other_radio(port, serial_number, guard_time, timeout):
    """--yes on one port: poll until a radio with another serial number answers; its baud rate."""
    deadline = time.monotonic() + timeout
    print(f"unplug the first radio and plug in the second on {port}; waiting up to {timeout:g} s ...",
          flush=True)
    while time.monotonic() < deadline:
        try:
            with xbee.open_radio(port, guard_time=guard_time) as radio:
                if xbee.read_status(radio).serial_number != serial_number:
                    return radio.baud
        except (xbee.XBeeError, OSError):
            pass  # unplugged, or the new radio not powered yet
        time.sleep(SWAP_POLL_S)
    raise xbee.XBeeError(f"no second radio appeared on {port} within {timeout:g} s (the first one is still there?)")


def _setup(args) -> int:
    check_range(args.guard_time, "--guard-time", 0.0, 10.0)
    check_range(args.swap_timeout, "--swap-timeout", 0.0, 3600.0)
    first_name = xbee.check_node_name(args.names[0], "--names")
    second_name = xbee.check_node_name(args.names[1], "--names")
    pan_id = None if args.pan_id is None else check_range(args.pan_id, "--pan-id", 0, 0xFFFE)
    settings = xbee.LinkSettings.generate(check_range(args.channel, "--channel", *xbee.CHANNELS), pan_id)
    if args.second_port is not None:
        # Both radios answer before either is changed: a pair with one new key is a broken link.
        with xbee.open_radio(args.second_port, guard_time=args.guard_time, progress=_progress(args.second_port)):
            pass
    first = _configure_one(args.port, settings, first_name, args.guard_time, "first",
                           address=xbee.GROUND_ADDRESS, destination=xbee.NANO_ADDRESS)
    second_port = args.second_port or args.port
    baud = None
    if args.second_port is None:
        if args.yes:
            baud = _wait_for_other_radio(args.port, first.serial_number, args.guard_time, args.swap_timeout)
        else:
            try:
                input(f"unplug the first radio, plug the second into {args.port}, then press Enter: ")
            except EOFError:
                raise xbee.XBeeError("the second radio was not configured: no answer to the prompt "
                                     "(pass --second-port PORT or --yes); run the set-up again for both") from None
    try:
        _configure_one(second_port, settings, second_name, args.guard_time, "second",
                       address=xbee.NANO_ADDRESS, destination=xbee.GROUND_ADDRESS,
                       expect_other_than=first.serial_number, baud=baud)
    except xbee.XBeeError as exc:
        raise xbee.XBeeError(f"{exc}; the first radio has the new key already: run the set-up again "
                             "for both") from None
    if args.second_port is not None:
        xbee.check_pair(args.port, args.second_port)
        print("over the air: each radio received what the other sent (same key, channel, PAN, addresses)")
    else:
        print("over the air: checked once both are in place (groundstation listen on the ground radio "
              "shows the Nano's frames; xbee status shows the RSSI of the last packet)")
    print("both radios: same channel, PAN ID and a new AES key (not shown, not stored); "
          "to rotate the key, run this again on both")
    return 0
