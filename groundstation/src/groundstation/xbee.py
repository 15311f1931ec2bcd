"""XBee Pro S1 (802.15.4) set-up and status over the radio's AT command mode.

The two radios of the link run in transparent mode (``AP=0``): bytes in on one serial port come
out of the other. Digi's ``digi-xbee`` library talks to a radio through API frames only: on a radio
with ``AP=0`` its ``XBeeDevice.open()`` enters command mode just to read ``AP`` and then raises
``InvalidOperatingModeException`` (digi/xbee/devices.py, ``_do_open``), and every
``get_parameter``/``set_parameter``/``write_changes`` is an API frame the radio would forward over
the air as data. Switching the radios to API mode for the set-up and back would leave a radio in
API mode (silent on the link) whenever the set-up is interrupted. So this module uses digi-xbee for
what fits (its serial port class with exclusive access, its hardware-version and baud-rate tables)
and does the AT command mode itself, as the product manual (XBee/XBee-PRO RF Modules, 802.15.4,
"AT Command Mode") describes: silence for the guard time ``GT`` (1 s by default), ``+++``, silence
again, ``OK\\r``; then ``AT<cmd>[param]\\r`` lines answered by a value (hex, no leading zeros),
``OK\\r`` or ``ERROR\\r``; ``ATWR`` writes to non-volatile memory, ``ATCN`` leaves command mode and
applies the changes (a new ``BD`` takes effect only then). ``KY`` is write-only: a query answers
``OK``, never the key. Command mode is open in API mode too (802.15.4 firmware: "+++" answers OK
whatever ``AP`` says), so a radio left in API mode is found the same way and set back to ``AP=0``.

:func:`open_radio` finds the baud rate the radio answers at (the link's 57600 first, then the usual
rates); :func:`read_status` reads what ``groundstation xbee status`` shows; :func:`configure`
writes, stores and verifies one radio of the pair (``groundstation xbee setup``).
"""

from __future__ import annotations

import secrets
import time
from dataclasses import dataclass

import serial

from .checks import check_range
from .errors import LinkError

LINK_BAUD = 57600                       # the Nano's UART rate on the link (firmware config)
LINK_BD = 6                             # BD index of 57600 (digi.xbee.profile.FirmwareBaudrate)
# The rates tried to find a radio, in that order: the link's, the factory default, then the others
# an XBee 802.15.4 supports (BD 0-7).
USUAL_BAUDS = (57600, 9600, 115200, 38400, 19200, 4800, 2400, 1200)
GUARD_TIME_S = 1.0                      # GT default 0x3E8 ms: silence needed before and after "+++"
GUARD_MARGIN_S = 0.1                    # on top of the guard time: USB adapters buffer a little
ANSWER_SLACK_S = 0.5                    # at least this long is waited for the OK past the guard time
QUIET_S = 0.15                          # silence after the OK that proves command mode (Nano frames: 10 Hz)
COMMAND_TIMEOUT_S = 2.0                 # an AT command is answered within a few ms; this is generous
NODE_NAME_MAX = 20                      # NI: 1-20 printable ASCII characters, no leading space
KEY_BYTES = 16                          # KY: AES-128
CHANNELS = (0x0C, 0x17)                 # CH range both the XBee (0x0B-0x1A) and the PRO (0x0C-0x17) take
DEFAULT_CHANNEL = 0x0F                  # 2425 MHz: in the gap between Wi-Fi channels 1 and 6 (the drone's Wi-Fi)
NO_PACKET_RSSI = 0                      # DB before any packet was received


class XBeeError(LinkError):
    """The radio is missing, does not answer, or refused or lost a setting."""


class XBeeRefused(XBeeError):
    """The radio answered ERROR to a command."""


@dataclass(frozen=True)
class RadioStatus:
    """What a radio reports in command mode (numbers as the radio gives them)."""

    port: str
    baud: int                # the rate it answered at
    firmware: int            # VR, e.g. 0x10EF for 802.15.4 firmware 10EF
    hardware: int            # HV, e.g. 0x1842 for an XBee-PRO S1
    channel: int             # CH
    pan_id: int              # ID
    encryption: bool         # EE
    baud_setting: int        # BD index (6 = 57600)
    api_mode: int            # AP (0 = transparent)
    node_name: str           # NI
    rssi_dbm: int | None     # -DB of the last packet received, None before any
    serial_number: int       # SH << 32 | SL
    address: int = 0         # MY, its own 16-bit address
    destination: int = 0     # DH << 32 | DL, where it sends

    @property
    def hardware_name(self) -> str:
        from digi.xbee.models.hw import HardwareVersion  # digi-xbee takes ~0.3 s to import: only when used

        version = HardwareVersion.get(self.hardware >> 8)
        return version.description if version is not None else "unknown hardware"

    @property
    def baud_setting_rate(self) -> int | None:
        from digi.xbee.profile import FirmwareBaudrate

        rate = FirmwareBaudrate.get(self.baud_setting)
        return rate.baudrate if rate is not None else None

    def problems(self) -> list[str]:
        """Why this radio cannot carry the link, one phrase each (empty when it can)."""
        found = []
        if self.baud != LINK_BAUD:
            found.append(f"it answers at {self.baud} baud, the link runs at {LINK_BAUD}")
        if self.api_mode != 0:
            found.append(f"it is in API mode (AP={self.api_mode}), the link needs transparent mode (AP=0)")
        if not self.encryption:
            found.append("AES encryption is off (EE=0)")
        return found


class ATCommandMode:
    """One radio's AT command mode on a serial port: enter, commands, exit.

    ``clock`` and ``sleep`` are injectable for tests; ``guard_time`` must be at least the radio's
    GT. The port is opened with exclusive access, so a running ``groundstation link`` is not
    disturbed by a set-up on the same port.
    """

    def __init__(self, port: str, baud: int, *, guard_time: float = GUARD_TIME_S,
                 clock=time.monotonic, sleep=time.sleep) -> None:
        self.port_name = port
        self.baud = baud
        self.guard_time = check_range(guard_time, "guard_time", 0.0, 10.0)
        self.clock = clock
        self.sleep = sleep
        from digi.xbee.serial import XBeeSerialPort

        self._serial = XBeeSerialPort(baud, port, timeout=0.02)
        try:
            self._serial.open()
        except serial.SerialException as exc:
            raise XBeeError(f"XBee port {port}: cannot open it ({_reason(exc)}); is the radio plugged in?") from None
        self.in_command_mode = False
        self._lines = bytearray()  # read but not yet returned by _read_line

    def close(self) -> None:
        self._serial.close()

    def __enter__(self) -> "ATCommandMode":
        return self

    def __exit__(self, *exc) -> None:
        try:
            if self.in_command_mode:
                self.exit()
        except (XBeeError, serial.SerialException, OSError):
            pass  # leaving anyway: the radio drops out of command mode after CT (10 s) on its own
        finally:
            self.close()

    def set_baud(self, baud: int) -> None:
        self.baud = baud
        self._serial.baudrate = baud

    def enter(self) -> bool:
        """Send ``+++`` between two guard times; True when the radio answered ``OK``."""
        with self._port_errors():
            return self._enter()

    def _port_errors(self):
        """Context: an adapter unplugged in the middle becomes one XBeeError naming the port."""
        return _PortErrors(self.port_name)

    def _enter(self) -> bool:
        ser = self._serial
        self.sleep(self.guard_time + GUARD_MARGIN_S)
        ser.reset_input_buffer()  # whatever came over the air meanwhile is not an answer
        self._lines.clear()
        ser.write(b"+++")
        ser.flush()
        # The OK comes one guard time after the last '+'; half a guard time more (at least 0.5 s)
        # covers a slow USB adapter without making the search over eight baud rates slow. Until
        # then the other radio's packets still come out (the Nano sends ten a second): lines of
        # binary junk, possibly glued to the front of the OK, and which may hold "OK\r" itself. So
        # an OK counts only from 0.9 guard times after the "+++" (the radio waits the whole guard
        # time), and only when the port then stays quiet: in command mode the radio forwards nothing.
        sent = self.clock()
        deadline = sent + self.guard_time + GUARD_MARGIN_S + max(ANSWER_SLACK_S, self.guard_time / 2)
        while True:
            answer = self._read_line(deadline - self.clock())
            if answer is None:
                return False
            if answer.endswith("OK") and self.clock() - sent >= 0.9 * self.guard_time and self._quiet():
                self.in_command_mode = True
                return True

    def _quiet(self) -> bool:
        """True when nothing arrives for QUIET_S (the other radio sends every 100 ms or more often)."""
        if self._lines:
            return False
        deadline = self.clock() + QUIET_S
        while self.clock() < deadline:
            data = self._serial.read(64)
            if data:
                self._lines += data
                return False
        return True

    def command(self, name: str, parameter: str = "") -> str:
        """Send ``AT<name><parameter>``; the answer line (without CR), or :class:`XBeeError`."""
        line = f"AT{name}{parameter}\r".encode("ascii")
        with self._port_errors():
            self._serial.write(line)
            self._serial.flush()
            answer = self._read_line(COMMAND_TIMEOUT_S)
        if answer is None:
            raise XBeeError(f"XBee on {self.port_name}: no answer to AT{name} (radio left command mode?)")
        if answer == "ERROR":
            shown = f"AT{name} {parameter}" if name != "KY" else "ATKY (key not shown)"
            raise XBeeRefused(f"XBee on {self.port_name}: the radio refused {shown.strip()}")
        return answer

    def query(self, name: str) -> int:
        """A numeric register (hex on the wire)."""
        answer = self.command(name)
        try:
            return int(answer, 16)
        except ValueError:
            raise XBeeError(f"XBee on {self.port_name}: AT{name} answered {answer!r}, not a hex number") from None

    def set(self, name: str, parameter: str) -> None:
        answer = self.command(name, parameter)
        if answer != "OK":
            raise XBeeError(f"XBee on {self.port_name}: AT{name} answered {answer!r}, expected OK")

    def exit(self) -> None:
        """ATCN: leave command mode; pending changes (a new BD too) take effect now."""
        self.in_command_mode = False
        self.set("CN", "")

    def _read_line(self, timeout: float) -> str | None:
        """The next CR-terminated line (bytes after it are kept for the next call), or None."""
        deadline = self.clock() + timeout
        buffer = self._lines
        while b"\r" not in buffer:
            if self.clock() >= deadline:
                return None
            buffer += self._serial.read(64)
        end = buffer.index(b"\r")
        line = bytes(buffer[:end])
        del buffer[:end + 1]
        return line.decode("ascii", "replace").strip("\x00\n ")


class _PortErrors:
    def __init__(self, port: str) -> None:
        self.port = port

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind, exc, _tb) -> None:
        if exc is not None and isinstance(exc, (serial.SerialException, OSError)):
            raise XBeeError(f"XBee port {self.port}: lost in the middle ({_reason(exc)}); unplugged?") from None


def _reason(exc: Exception) -> str:
    text = str(exc)
    if "No such file" in text or "could not open port" in text and "2]" in text:
        return "no such device"
    if "Permission denied" in text:
        return "permission denied (add yourself to the dialout group)"
    if "Resource temporarily unavailable" in text or "exclusively lock" in text:
        return "in use by another program"
    if "Inappropriate ioctl" in text or "Is a directory" in text:
        return "not a serial port"
    return text


def open_radio(port: str, *, bauds=USUAL_BAUDS, guard_time: float = GUARD_TIME_S,
               clock=time.monotonic, sleep=time.sleep, progress=None) -> ATCommandMode:
    """The radio on ``port`` in command mode, at the first of ``bauds`` where it answers ``+++``.

    ``progress(baud)`` is called before each attempt (each costs two guard times).
    """
    radio = ATCommandMode(port, bauds[0], guard_time=guard_time, clock=clock, sleep=sleep)
    try:
        for baud in bauds:
            if progress is not None:
                progress(baud)
            radio.set_baud(baud)
            if radio.enter():
                return radio
    except (serial.SerialException, OSError) as exc:
        radio.close()
        raise XBeeError(f"XBee port {port}: {_reason(exc)}") from None
    except XBeeError:
        radio.close()
        raise
    radio.close()
    tried = ", ".join(map(str, bauds))
    raise XBeeError(f"XBee on {port}: no answer to +++ at {tried} baud "
                    "(is it an XBee 802.15.4 radio, powered, with the factory guard time?)")


def read_status(radio: ATCommandMode) -> RadioStatus:
    """Every register ``groundstation xbee status`` shows, from a radio in command mode."""
    q = radio.query
    try:
        rssi = q("DB")
    except XBeeRefused:  # some firmware answers ERROR to DB until a packet has been received
        rssi = NO_PACKET_RSSI
    return RadioStatus(port=radio.port_name, baud=radio.baud, firmware=q("VR"), hardware=q("HV"),
                       channel=q("CH"), pan_id=q("ID"), encryption=bool(q("EE")), baud_setting=q("BD"),
                       api_mode=q("AP"), node_name=radio.command("NI"),
                       rssi_dbm=None if rssi == NO_PACKET_RSSI else -rssi,
                       serial_number=q("SH") << 32 | q("SL"), address=q("MY"), destination=q("DH") << 32 | q("DL"))


@dataclass(frozen=True)
class LinkSettings:
    """What both radios of the pair get; ``key`` is never shown or read back."""

    channel: int
    pan_id: int
    key: bytes

    @classmethod
    def generate(cls, channel: int = DEFAULT_CHANNEL, pan_id: int | None = None) -> "LinkSettings":
        """Fresh settings: a random AES-128 key and, unless given, a random PAN ID."""
        check_range(channel, "channel", *CHANNELS)
        if pan_id is None:
            pan_id = secrets.randbelow(0xFFFF)  # 0..0xFFFE: 0xFFFF would mean "any PAN"
            if pan_id == 0x3332:               # the factory default: any stranger's radio has it
                pan_id ^= 0x8000
        check_range(pan_id, "pan_id", 0, 0xFFFE)
        return cls(channel, pan_id, secrets.token_bytes(KEY_BYTES))


def check_node_name(name: str, parameter: str = "node_name") -> str:
    """``name`` when the radio takes it as NI, else ``ValueError`` naming ``parameter``."""
    if not 1 <= len(name) <= NODE_NAME_MAX:
        raise ValueError(f"{parameter}: {name!r} must have 1 to {NODE_NAME_MAX} characters")
    if name.startswith(" ") or "," in name or not all(" " <= c <= "~" for c in name):
        raise ValueError(f"{parameter}: {name!r} must be printable ASCII, no comma, not starting with a space")
    return name


# 16-bit addresses (MY) of the pair: each radio sends to the other only (DH 0, DL = the other's MY).
GROUND_ADDRESS, NANO_ADDRESS = 1, 2


def configure(radio: ATCommandMode, settings: LinkSettings, node_name: str, *,
              address: int = GROUND_ADDRESS, destination: int = NANO_ADDRESS) -> RadioStatus:
    """Write the link's settings into one radio (in command mode), store them (WR), verify.

    The radio is then left in transparent mode at 57600 baud; the returned status was read back
    after entering command mode again at that rate, so it shows what the radio really kept.
    """
    check_node_name(node_name)
    check_range(address, "address", 0, 0xFFFE)
    check_range(destination, "destination", 0, 0xFFFE)
    writes = [("CH", f"{settings.channel:X}"), ("ID", f"{settings.pan_id:X}"), ("MY", f"{address:X}"),
              ("DH", "0"), ("DL", f"{destination:X}"), ("AP", "0"),
              ("EE", "1"), ("KY", settings.key.hex().upper()), ("NI", node_name), ("BD", f"{LINK_BD:X}")]
    for name, value in writes:
        radio.set(name, value)
    radio.set("WR", "")
    radio.exit()  # the new BD takes effect here
    radio.set_baud(LINK_BAUD)
    if not radio.enter():
        raise XBeeError(f"XBee on {radio.port_name}: no answer at {LINK_BAUD} baud after the set-up "
                        "(the baud rate change did not take)")
    status = read_status(radio)
    expected = {"channel": settings.channel, "pan_id": settings.pan_id, "encryption": True,
                "baud_setting": LINK_BD, "api_mode": 0, "node_name": node_name, "address": address,
                "destination": destination}
    wrong = [f"{field} is {getattr(status, field)!r}, not {want!r}" for field, want in expected.items()
             if getattr(status, field) != want]
    if wrong:
        raise XBeeError(f"XBee on {radio.port_name}: read back after writing: " + "; ".join(wrong))
    radio.exit()
    return status


def _send_and_expect(sender, receiver, timeout: float, clock) -> bool:
    token = b"xbee-check-" + secrets.token_hex(6).encode("ascii")  # no "+": never a command sequence
    receiver.reset_input_buffer()
    sender.write(token)
    sender.flush()
    deadline = clock() + timeout
    seen = bytearray()
    while clock() < deadline:
        seen += receiver.read(64)
        if token in seen:
            return True
    return False


def check_pair(first_port: str, second_port: str, *, timeout: float = 2.0, clock=time.monotonic) -> None:
    """Send a random token through each radio and expect it out of the other; XBeeError if not.

    The only proof that both radios got the same key: ``KY`` cannot be read back, and a radio with
    another key drops the packets. Both radios must be in data mode, at 57600 baud.
    """
    from digi.xbee.serial import XBeeSerialPort

    ports = []
    try:
        for name in (first_port, second_port):
            port = XBeeSerialPort(LINK_BAUD, name, timeout=0.02)
            try:
                port.open()
            except serial.SerialException as exc:
                raise XBeeError(f"XBee port {name}: cannot open it ({_reason(exc)})") from None
            ports.append(port)
        first, second = ports
        for sender, receiver, direction in ((first, second, f"{first_port} -> {second_port}"),
                                            (second, first, f"{second_port} -> {first_port}")):
            if not _send_and_expect(sender, receiver, timeout, clock):
                raise XBeeError(f"the radios do not hear each other ({direction}): different key, channel, "
                                "PAN or address, or out of range")
    finally:
        for port in ports:
            port.close()
