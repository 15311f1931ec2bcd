"""Finding the XBee adapter: the serial ports with their USB ids (``serial.tools.list_ports``).

An XBee on a laptop sits on a USB-serial adapter; the usual chips are recognised by their USB
vendor and product ids, Digi's own boards by their manufacturer or product string. A port the user
may not open (Linux: not in the ``dialout`` group) gets the hint to fix it.

    groundstation ports            # the list, the likely XBee marked
    groundstation listen           # no --port: the one likely XBee, or the list and a request for --port
"""

from __future__ import annotations

import dataclasses
import logging
import os
import sys

from .errors import LinkError

log = logging.getLogger(__name__)

# (VID, PID): chip. The adapters XBee boards use (SparkFun XBee Explorer: FT231X; Digi XBIB-U: FT232R).
XBEE_CHIPS = {
    (0x0403, 0x6001): "FTDI FT232R",
    (0x0403, 0x6015): "FTDI FT231X",
    (0x10C4, 0xEA60): "Silicon Labs CP210x",
    (0x1A86, 0x7523): "WCH CH340",
    (0x067B, 0x2303): "Prolific PL2303",
}
DIGI_WORDS = ("digi", "xbee")   # in the manufacturer or product string of Digi's own boards


@dataclasses.dataclass(frozen=True)
class SerialPort:
    """One serial port as the system reports it."""

    device: str
    description: str = ""
    vid: int | None = None
    pid: int | None = None
    manufacturer: str = ""
    product: str = ""
    serial_number: str = ""
    chip: str = ""                 # the known USB-serial chip, or Digi's board
    accessible: bool = True        # this user may open it for reading and writing

    @property
    def usb_id(self) -> str:
        return f"{self.vid:04x}:{self.pid:04x}" if self.vid is not None and self.pid is not None else ""

    @property
    def likely_xbee(self) -> bool:
        return bool(self.chip)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.update(usb_id=self.usb_id, likely_xbee=self.likely_xbee)
        return d


def _chip(info) -> str:
    vid, pid = getattr(info, "vid", None), getattr(info, "pid", None)
    if (vid, pid) in XBEE_CHIPS:
        return XBEE_CHIPS[(vid, pid)]
    words = " ".join(str(getattr(info, k, "") or "") for k in ("manufacturer", "product")).lower()
    if any(w in words for w in DIGI_WORDS):
        return "Digi"
    return ""


def _text(info, name) -> str:
    value = str(getattr(info, name, "") or "")
    return "" if value == "n/a" else value   # pyserial's word for "none" on ports without USB details


def _default_comports():
    from serial.tools import list_ports

    return list_ports.comports()


def list_serial_ports(*, comports=None, access=None) -> list[SerialPort]:
    """The system's serial ports, USB ones first, the likely XBee adapters first of all.

    Parameters
    ----------
    comports : callable, optional
        Returns pyserial ``ListPortInfo`` objects (default ``serial.tools.list_ports.comports``);
        tests pass a fake.
    access : callable, optional
        ``os.access``-like check of the read/write permission (default ``os.access``).
    """
    access = access or os.access
    ports = []
    for info in (comports or _default_comports)():
        device = getattr(info, "device", None)
        if not device:
            continue
        ports.append(SerialPort(
            device=device, description=_text(info, "description"),
            vid=getattr(info, "vid", None), pid=getattr(info, "pid", None),
            manufacturer=_text(info, "manufacturer"), product=_text(info, "product"),
            serial_number=_text(info, "serial_number"), chip=_chip(info),
            accessible=bool(access(device, os.R_OK | os.W_OK))))
    ports.sort(key=lambda p: (not p.likely_xbee, p.vid is None, p.device))
    return ports


def permission_hint(port: str) -> str:
    """How to get the right to open ``port`` (the serial group is ``dialout`` on Debian/Ubuntu)."""
    if sys.platform.startswith("linux"):
        return (f"you may not open {port}: add yourself to its group (sudo usermod -aG dialout $USER), "
                "then log out and in again")
    return f"you may not open {port}: check its permissions"


def describe(port: SerialPort) -> str:
    """One line: device, USB id, manufacturer, serial number, the XBee mark and the permission."""
    parts = [port.device]
    if port.usb_id:
        parts.append(port.usb_id)
    details = ", ".join(x for x in (port.manufacturer, port.product or port.description,
                                    f"serial {port.serial_number}" if port.serial_number else "") if x)
    if details:
        parts.append(details)
    line = "  ".join(parts)
    if port.likely_xbee:
        line += f"  <- likely the XBee ({port.chip})"
    if not port.accessible:
        line += f"\n    {permission_hint(port.device)}"
    return line


def choose_port(given: str | None, *, comports=None, access=None, option: str = "--port") -> str:
    """``given`` when set; else the one likely XBee adapter; else ``LinkError`` listing the ports.

    Raises
    ------
    LinkError
        No port given and zero or several candidates: the message lists them and asks for ``--port``.
    """
    if given:
        return given
    ports = list_serial_ports(comports=comports, access=access)
    candidates = [p for p in ports if p.likely_xbee]
    if len(candidates) == 1:
        chosen = candidates[0]
        log.info("%s: the only XBee-like adapter (%s %s)", chosen.device, chosen.usb_id, chosen.chip)
        if not chosen.accessible:
            raise LinkError(f"{permission_hint(chosen.device)} (or give another {option})")
        return chosen.device
    if not ports:
        raise LinkError(f"no serial port found: plug the XBee adapter in, or give {option} "
                        "(the simulated Nano's pty or a pyserial URL)")
    what = "no likely XBee adapter" if not candidates else f"{len(candidates)} likely XBee adapters"
    listing = "; ".join(describe(p).replace("\n    ", " - ") for p in (candidates or ports))
    raise LinkError(f"{what} among the serial ports, give {option}: {listing}")


def missing_port_hint(port: str, *, comports=None) -> str:
    """For a port that does not exist: the ports that do (or that there are none)."""
    try:
        ports = list_serial_ports(comports=comports)
    except Exception:   # listing is a courtesy: never let it hide the real error
        return ""
    if not ports:
        return "no serial port is present"
    return "present: " + ", ".join(p.device + (" (likely the XBee)" if p.likely_xbee else "") for p in ports)
