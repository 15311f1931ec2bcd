"""An XBee-PRO S1 (802.15.4 firmware) on its serial side, AT command mode included (pure: bytes and times in).

What it follows, from the product manual (XBee/XBee-PRO RF Modules, 802.15.4, "AT Command Mode"
and the command reference):

- Transparent mode: bytes in are sent over the air (appended to ``air``; ``hilrig.xbee.Air`` carries
  them to the other radios that would hear them); :meth:`receive` puts bytes from the air on the
  serial side and sets DB, the RSSI of the last packet. The characters of a ``+++`` are held back
  and dropped when command mode follows.
- ``+++``: ``GT`` of silence before, the three command characters ``CC`` each less than ``GT``
  apart, ``GT`` of silence after; then ``OK\\r``. A byte inside the sequence makes it data.
- In command mode, ``AT<cmd>[ ][param]\\r``, several separated by commas. A query answers the value
  in upper-case hex without leading zeros (NI: its text), a setting ``OK``, anything invalid
  ``ERROR``. Settings are pending until ``AC`` or ``CN`` applies them; a query shows the pending
  value. ``WR`` stores the settings in non-volatile memory (a power cycle keeps them), ``RE``
  restores the factory defaults, ``KY`` is write-only (a query answers ``OK``).
- A new ``BD`` takes effect when command mode is left (``CN``, or ``CT`` without a command); the
  ``OK`` to ``CN`` still goes out at the old rate.
- The radio hears the serial port only at its own rate: bytes that arrive at another rate are
  noise (the pty transport tells it the rate the host set, see ``hilrig.xbee.device``).
"""

from __future__ import annotations

import string
from dataclasses import dataclass, field

BAUD_RATES = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)  # BD 0-7

# name: (default, lowest, highest); all hex numbers on the wire.
NUMERIC = {
    "CH": (0x0C, 0x0C, 0x17),       # the PRO's channel range (the non-PRO XBee takes 0x0B-0x1A)
    "ID": (0x3332, 0, 0xFFFF),
    "DH": (0, 0, 0xFFFFFFFF),
    "DL": (0, 0, 0xFFFFFFFF),
    "MY": (0, 0, 0xFFFF),
    "BD": (3, 0, 7),                # 9600 baud
    "AP": (0, 0, 2),
    "EE": (0, 0, 1),
    "PL": (4, 0, 4),
    "GT": (0x3E8, 2, 0xCE4),        # ms
    "CT": (0x64, 2, 0xFFFF),        # 100 ms units
    "CC": (0x2B, 0, 0xFF),          # "+"
}
READ_ONLY = ("VR", "HV", "SH", "SL", "DB")
NODE_NAME_MAX = 20
KEY_HEX_MAX = 32                    # 128 bits


@dataclass
class Settings:
    numbers: dict = field(default_factory=lambda: {k: v[0] for k, v in NUMERIC.items()})
    node_name: str = " "
    key: int = 0

    def copy(self) -> "Settings":
        return Settings(dict(self.numbers), self.node_name, self.key)


class XBeeModel:
    """The radio's serial-side behaviour; ``feed(data, now)`` and ``tick(now)`` return bytes to send.

    ``now`` is in seconds on any monotonic clock. ``answers=False`` makes a radio that hears
    nothing (unpowered, wrong wiring): it never answers. ``chatter``, when given, is a packet the
    other radio of the pair sends every ``chatter_period`` seconds (the Nano's frames), which comes
    out of the serial port whenever the radio is not in command mode.
    """

    def __init__(self, *, firmware: int = 0x10EF, hardware: int = 0x1842, serial_number: int = 0x0013A20040A1B2C3,
                 baud: int = 9600, guard_time_ms: int = 0x3E8, answers: bool = True,
                 chatter: bytes = b"", chatter_period: float = 0.1) -> None:
        self.firmware, self.hardware, self.serial_number = firmware, hardware, serial_number
        self.answers = answers
        self.chatter, self.chatter_period = chatter, chatter_period
        self._next_chatter = 0.0
        self.stored = Settings()            # non-volatile memory
        self.stored.numbers["BD"] = BAUD_RATES.index(baud)
        self.stored.numbers["GT"] = guard_time_ms
        self.power_cycle()
        self.air: bytearray = bytearray()   # bytes sent over the air in transparent mode
        self.log: list[str] = []            # every AT command line received, for tests ("ATKY" masked)

    # --- state -----------------------------------------------------------------------------
    def power_cycle(self) -> None:
        self.active = self.stored.copy()    # in force
        self.pending = self.stored.copy()   # set in command mode, not applied yet
        self.command_mode = False
        self.rssi = 0
        self._last_byte = float("-inf")     # time of the last byte heard
        self._plus = 0                      # command characters of a possible "+++" so far
        self._plus_done_at = None           # time the third one arrived
        self._held = bytearray()            # those characters: sent as data only if no command mode follows
        self._last_command = 0.0
        self._line = bytearray()

    @property
    def baud(self) -> int:
        return BAUD_RATES[self.active.numbers["BD"]]

    @property
    def guard_time(self) -> float:
        return self.active.numbers["GT"] / 1000.0

    @property
    def command_timeout(self) -> float:
        return self.active.numbers["CT"] / 10.0

    def hears(self, sender: Settings) -> bool:
        """Whether a packet sent with ``sender``'s settings reaches this radio's serial port.

        Same channel and PAN, addressed to this radio (DH 0 and DL = its MY, or DL 0xFFFF for all),
        and the same encryption: a packet with another key (or none) fails 802.15.4 security and
        is dropped.
        """
        mine, theirs = self.active.numbers, sender.numbers
        if not self.answers or mine["CH"] != theirs["CH"] or mine["ID"] != theirs["ID"]:
            return False
        if theirs["DL"] != 0xFFFF and (theirs["DH"] != 0 or theirs["DL"] != mine["MY"]):
            return False
        return mine["EE"] == theirs["EE"] and (not mine["EE"] or self.active.key == sender.key)

    def receive(self, data: bytes, rssi_dbm: int = -40) -> bytes:
        """A packet from the air: its bytes for the serial side (none in command mode); sets DB."""
        self.rssi = min(0xFF, -rssi_dbm)
        return b"" if self.command_mode else bytes(data)

    # --- serial side ------------------------------------------------------------------------
    def feed(self, data: bytes, now: float, host_baud: int | None = None) -> bytes:
        """Bytes from the host at ``now``; ``host_baud`` is the rate the host sends at."""
        if not self.answers:
            return b""
        if host_baud is not None and host_baud != self.baud:
            # Framing errors: the UART delivers junk bytes, which break a "+++" and reset the guard.
            self._last_byte = now
            self._plus, self._plus_done_at = 0, None
            self._held.clear()
            return b""
        out = bytearray()
        for byte in data:
            out += self._byte(byte, now)
        return bytes(out)

    def tick(self, now: float) -> bytes:
        """Time passing: the OK after a "+++", the command mode timeout."""
        if not self.answers:
            return b""
        if 0 < self._plus < 3 and now - self._last_byte >= self.guard_time:
            self._flush_held()  # "+" or "++" and then silence: data after all
        if self._plus_done_at is not None and now - self._plus_done_at >= self.guard_time:
            self._plus, self._plus_done_at = 0, None
            self._held.clear()  # the command sequence is not sent over the air
            self.command_mode = True
            self._last_command = now
            self._line.clear()
            return b"OK\r"
        if self.command_mode and now - self._last_command >= self.command_timeout:
            self._leave()
        if self.chatter and now >= self._next_chatter:
            self._next_chatter = now + self.chatter_period
            return self.receive(self.chatter, rssi_dbm=-61)
        return b""

    def _byte(self, byte: int, now: float) -> bytes:
        quiet = now - self._last_byte
        self._last_byte = now
        if self.command_mode:
            self._last_command = now
            if byte == 0x0D:
                line, self._line = bytes(self._line), bytearray()
                return self._line_in(line)
            if len(self._line) < 128:
                self._line.append(byte)
            return b""
        command_char = self.active.numbers["CC"]
        if self._plus_done_at is not None:
            self._flush_held()  # a byte within the guard time after "+++": it was data after all
        if byte == command_char and (self._plus == 0 and quiet >= self.guard_time
                                     or 0 < self._plus < 3 and quiet < self.guard_time):
            self._plus += 1
            self._held.append(byte)
            if self._plus == 3:
                self._plus_done_at = now
            return b""
        self._flush_held()
        self.air.append(byte)
        return b""

    def _flush_held(self) -> None:
        self.air += self._held
        self._held.clear()
        self._plus, self._plus_done_at = 0, None

    def _leave(self) -> None:
        """CN or CT: apply the pending settings (a new BD included) and go back to data."""
        self.command_mode = False
        self.active = self.pending.copy()

    # --- commands ---------------------------------------------------------------------------
    def _line_in(self, line: bytes) -> bytes:
        try:
            text = line.decode("ascii").strip("\n")
        except UnicodeDecodeError:
            return b"ERROR\r"
        if not text.upper().startswith("AT"):
            return b"ERROR\r"
        out = bytearray()
        body = text[2:]
        if not body:
            return b"OK\r"  # a bare "AT": the radio is listening
        for part in body.split(","):
            answer, leave = self._command(part)
            out += answer.encode("ascii") + b"\r"
            if leave:
                break
        return bytes(out)

    def _command(self, part: str) -> tuple[str, bool]:
        name, param = part[:2].upper(), part[2:]
        self.log.append("ATKY" if name == "KY" else f"AT{part}")
        if param.startswith(" ") and name != "NI":
            param = param.strip()
        if name == "CN":
            self._leave()
            return "OK", True
        if name == "AC":
            self.active = self.pending.copy()
            return "OK", False
        if name == "WR":
            self.stored = self.pending.copy()
            return "OK", False
        if name == "RE":
            self.pending = Settings()
            return "OK", False
        if name == "NI":
            if not param:
                return self.pending.node_name, False
            name_text = param.lstrip(" ")
            if len(name_text) > NODE_NAME_MAX or not all(c in string.printable and c >= " " for c in name_text):
                return "ERROR", False
            self.pending.node_name = name_text
            return "OK", False
        if name == "KY":
            if not param:
                return "OK", False  # write-only: the key is never given out
            if len(param) > KEY_HEX_MAX or not all(c in string.hexdigits for c in param):
                return "ERROR", False
            self.pending.key = int(param, 16)
            return "OK", False
        if name in READ_ONLY:
            if param:
                return "ERROR", False
            value = {"VR": self.firmware, "HV": self.hardware, "SH": self.serial_number >> 32,
                     "SL": self.serial_number & 0xFFFFFFFF, "DB": self.rssi}[name]
            return f"{value:X}", False
        if name in NUMERIC:
            if not param:
                return f"{self.pending.numbers[name]:X}", False
            _default, low, high = NUMERIC[name]
            try:
                value = int(param, 16)
            except ValueError:
                return "ERROR", False
            if not low <= value <= high:
                return "ERROR", False
            self.pending.numbers[name] = value
            return "OK", False
        return "ERROR", False
