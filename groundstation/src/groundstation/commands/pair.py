"""``groundstation pair --port PORT``: give the Nano and this ground station a new link key.

The Nano takes a key only in its pairing window: the PAIR jumper (D4 to GND) in at boot, for two
minutes, over the USB cable with the XBee unplugged (docs/security.md). This command waits for the
Nano's HEALTH to see that window, sends SET_KEY with a new random key, checks the key with a signed
PING, and only then writes the key file (mode 0600). Every later command is signed with it.
"""

from __future__ import annotations

import time

from ..errors import CommandRefused, GroundStationError, LinkError

# HEALTH comes once a second, the first one a second after boot; opening a real Nano's USB port
# resets it (DTR), and its bootloader waits up to ~2 s before the firmware starts.
HEALTH_WAIT_S = 5.0


def register(subparsers) -> None:
    pair = subparsers.add_parser(
        "pair", help="pair with the Nano: a new link key in its EEPROM and in this ground station's key file",
        description="Put the PAIR jumper (D4 to GND) on the Nano, unplug its XBee, connect it by USB, reset it, "
                    "then run this within two minutes. See docs/security.md.")
    pair.add_argument("--port", required=True, help="the Nano's USB serial port (or the simulated Nano's pty)")
    pair.add_argument("--key-file", help="where to write the key (default $GROUNDSTATION_LINK_KEY or "
                                         "~/.config/groundstation/link.key)")
    pair.add_argument("--baud", type=int, default=None, help="serial rate (default 57600)")
    pair.add_argument("--timeout", type=float, default=0.5, help="seconds per attempt (default %(default)s)")
    pair.add_argument("--wait", type=float, default=HEALTH_WAIT_S,
                      help="seconds to wait for the Nano's first HEALTH (default %(default)s)")
    pair.set_defaults(func=run)


def _wait_health(link, seconds):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if link.commander.last_health is not None:
            return link.commander.last_health
        link.get(timeout=0.1)
    return None


def run(args) -> int:
    from .. import signing
    from ..link import Link
    from ..protocol import BAUD_DEFAULT, KeyState, NackReason, Ping

    if args.timeout <= 0:
        raise ValueError(f"--timeout: {args.timeout:g} is not positive (seconds per attempt)")
    if args.wait <= 0:
        raise ValueError(f"--wait: {args.wait:g} is not positive (seconds)")
    baud = args.baud or BAUD_DEFAULT
    path = signing.check_key_path_writable(args.key_file)  # before the Nano gets a key we could not keep
    key = signing.generate_key()
    signer = signing.Signer(key)
    link = Link(args.port, baud, reopen=False, signer=signer).open()
    try:
        health = _wait_health(link, args.wait)
        if health is None:
            raise LinkError(f"no HEALTH from the Nano on {args.port} within {args.wait:g} s: is it connected "
                            f"by USB at {baud} baud and running this revision's firmware?")
        if health.key_state != KeyState.PAIRING:
            raise GroundStationError(
                "the Nano's pairing window is not open: put the PAIR jumper (D4 to GND), unplug the XBee, connect "
                "the Nano by USB, reset it, then run pair within two minutes (docs/security.md)")
        try:
            link.commander.send(signing.key_to_set_key(key), timeout=args.timeout).check()
        except CommandRefused as exc:
            # A retry after a lost ACK finds the window closed by the first SET_KEY: the PING below decides.
            if exc.nack.reason != NackReason.BAD_STATE:
                raise GroundStationError(f"the Nano could not store the key: {exc}") from None
        try:
            link.commander.send(Ping(), timeout=max(args.timeout, 0.2)).check()
        except LinkError as exc:
            raise GroundStationError(f"the Nano did not accept a command signed with the new key ({exc}); "
                                     f"nothing written: reset the Nano with the jumper in and pair again") from None
    finally:
        link.close()
    signing.save_key(key, path)
    print(f"paired: the Nano and {path} (mode 0600) share a new link key; remove the PAIR jumper, reset the Nano "
          f"and plug its XBee back in")
    return 0
