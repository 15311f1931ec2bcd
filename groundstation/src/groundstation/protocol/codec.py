"""Encoding and stream decoding of nanolink frames (the rules are in protocol/SPEC.md).

The decoder follows the same algorithm as the C decoder (protocol/c/nanolink.c), counter for
counter: both are run on the golden vectors in protocol/vectors/.
"""

from __future__ import annotations

import binascii
import enum
import hashlib
import hmac
import struct

from ..errors import ProtocolError
from . import _generated as g

_STX_BYTE = bytes([g.STX])

STAT_NAMES = (
    "frames_ok",
    "crc_errors",
    "bad_length",
    "unknown_msgid",
    "version_mismatch",
    "lost",
    "duplicates",
    "garbage_bytes",
)
REJECTION_STATS = ("crc_errors", "bad_length", "unknown_msgid", "version_mismatch")


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) of ``data``.

    ``binascii.crc_hqx`` is this CRC (XMODEM's polynomial, the start value passed in), computed in C.
    """
    return binascii.crc_hqx(data, crc)


def frame_crc(frame_without_crc: bytes, crc_extra: int) -> int:
    """The CRC of a frame: over LEN..payload (everything after STX), then over ``crc_extra``."""
    return crc16(bytes([crc_extra]), crc16(frame_without_crc[1:]))


def _crc_fits_some_extra(crc: int, received: int) -> bool:
    """Is ``received == crc16(bytes([x]), crc)`` for some byte x (without trying all 256)?

    One CRC step is ``step(c, x) = ((c << 8) & 0xFFFF) ^ T[(c >> 8) ^ x]``, where ``T[y]`` is the
    8 shift steps applied to ``y << 8``. So the question is whether ``received ^ (c << 8)`` is some
    ``T[y]``: undo the 8 shift steps (each is invertible because the polynomial's bit 0 is set) and
    see whether the low byte comes back as zero. A random ``received`` passes with probability
    1/256.
    """
    v = received ^ ((crc << 8) & 0xFFFF)
    for _ in range(8):
        v = (((v ^ 0x1021) >> 1) | 0x8000) if v & 1 else v >> 1
    return (v & 0xFF) == 0


# ---------------------------------------------------------------------------------------------
# Encoding


def _check_field(cls, name, value, lo, hi, enum_cls):
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{cls.NAME}.{name}: expected an integer, got {value!r}")
    if not lo <= value <= hi:
        raise ValueError(f"{cls.NAME}.{name}: {int(value)} is outside [{lo}, {hi}]")
    if enum_cls is not None:
        if issubclass(enum_cls, enum.IntFlag):
            allowed = 0
            for member in enum_cls:
                allowed |= member.value
            if value & ~allowed:
                raise ValueError(f"{cls.NAME}.{name}: {int(value):#x} has bits outside {enum_cls.__name__} ({allowed:#x})")
        elif value not in {m.value for m in enum_cls}:
            names = ", ".join(f"{m.name}={m.value}" for m in enum_cls)
            raise ValueError(f"{cls.NAME}.{name}: {int(value)} is not a valid {enum_cls.__name__} value ({names})")


def encode_payload(message) -> bytes:
    """The payload bytes of ``message``; ``ValueError`` naming the field when a value is invalid."""
    cls = type(message)
    if g.MESSAGES.get(getattr(cls, "ID", None)) is not cls:
        raise ValueError(f"message: {message!r} is not a nanolink message")
    values = []
    for name, _type, _code, lo, hi, enum_cls in cls.FIELDS:
        value = getattr(message, name)
        _check_field(cls, name, value, lo, hi, enum_cls)
        values.append(int(value))
    return struct.pack(cls.FORMAT, *values)


def _check_byte(name, value):
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
        raise ValueError(f"{name}: {value!r} is outside [0, 255]")


STAMP_MAX = (1 << 48) - 1
MAC_LEN = 6


def signature_mac(key: bytes, signed_bytes: bytes) -> bytes:
    """The 6-byte mac: HMAC-SHA256(``key``, ``signed_bytes``) truncated to its first 48 bits.

    ``signed_bytes`` is a signed frame from LEN up to (not including) the mac: LEN VER SEQ MSGID,
    the fields, link_id and the 6 timestamp bytes (SPEC.md section 11).
    """
    return hmac.new(key, signed_bytes, hashlib.sha256).digest()[:MAC_LEN]


def _check_key(key):
    if not isinstance(key, (bytes, bytearray)) or len(key) != g.KEY_BYTES:
        raise ValueError(f"key: expected {g.KEY_BYTES} bytes, got {type(key).__name__} of length "
                         f"{len(key) if hasattr(key, '__len__') else '?'}")


def encode(message, *, seq: int = 0, key: bytes | None = None, link_id: int = 0, timestamp: int | None = None) -> bytes:
    """The whole frame of ``message`` with sequence number ``seq`` (``message.seq`` is ignored).

    With ``key`` (32 bytes) the frame of a downlink message is signed (SPEC.md section 11) with
    ``link_id`` (0..255) and ``timestamp`` (0..2**48-1, units of 10 us since SIGN_EPOCH_UNIX; the
    caller keeps it increasing: see ``groundstation.signing``).

    Raises ``ValueError`` naming the field when a value is out of its range or not a valid enum
    value, or naming ``seq``, ``key``, ``link_id`` or ``timestamp`` when it is invalid.
    """
    _check_byte("seq", seq)
    payload = encode_payload(message)
    if key is not None:
        _check_key(key)
        _check_byte("link_id", link_id)
        if type(message).DIRECTION != "downlink":
            raise ValueError(f"message: {type(message).NAME} is an uplink message; only downlink frames are signed")
        if isinstance(timestamp, bool) or not isinstance(timestamp, int) or not 0 <= timestamp <= STAMP_MAX:
            raise ValueError(f"timestamp: {timestamp!r} is outside [0, 2**48 - 1]")
        payload += bytes([link_id]) + timestamp.to_bytes(6, "little")
        length = len(payload) + MAC_LEN
        head = bytes((g.STX, length, g.PROTOCOL_VERSION, seq, type(message).ID)) + payload
        head += signature_mac(bytes(key), head[1:])
    else:
        head = bytes((g.STX, len(payload), g.PROTOCOL_VERSION, seq, type(message).ID)) + payload
    return head + struct.pack("<H", frame_crc(head, type(message).CRC_EXTRA))


def verify_signature(frame: bytes, key: bytes) -> bool:
    """Whether the whole signed downlink ``frame`` carries the right mac for ``key``.

    Only the mac is checked (the CRC and the timestamp's freshness are the decoder's and the
    receiver's business); an unsigned or malformed frame gives False.
    """
    _check_key(key)
    frame = bytes(frame)
    if len(frame) < g.OVERHEAD + g.SIGNATURE_LEN or frame[1] + g.OVERHEAD != len(frame):
        return False
    cls = g.MESSAGES.get(frame[4])
    if cls is None or cls.DIRECTION != "downlink" or frame[1] != cls.SIGNED_LENGTH:
        return False
    mac_at = len(frame) - g.CRC_LEN - MAC_LEN
    return hmac.compare_digest(signature_mac(bytes(key), frame[1:mac_at]), frame[mac_at:mac_at + MAC_LEN])


class Encoder:
    """Encodes messages with consecutive sequence numbers (one Encoder per direction of a link).

    A retried command is a new frame with a new sequence number: only a frame repeated by the
    radio (same SEQ, same bytes) is a duplicate for the receiver.
    """

    def __init__(self, first_seq: int = 0):
        if isinstance(first_seq, bool) or not isinstance(first_seq, int) or not 0 <= first_seq <= 255:
            raise ValueError(f"first_seq: {first_seq!r} is outside [0, 255]")
        self.next_seq = first_seq

    def encode(self, message) -> bytes:
        frame = encode(message, seq=self.next_seq)
        self.next_seq = (self.next_seq + 1) & 0xFF
        return frame


# ---------------------------------------------------------------------------------------------
# Decoding


def _enum_or_int(enum_cls, value):
    if enum_cls is None:
        return value
    try:
        return enum_cls(value)
    except ValueError:
        return value  # a value this version does not name: keep the number, never raise


def decode_payload(msgid: int, payload: bytes, *, seq: int = 0):
    """The message of a payload already known to be valid (right length, or signed length).

    A signed downlink payload gives the message with its ``signature`` (link_id, timestamp, mac);
    whether the mac is right is for ``verify_signature`` with the key.
    """
    cls = g.MESSAGES[msgid]
    signature = None
    if cls.DIRECTION == "downlink" and len(payload) == cls.SIGNED_LENGTH:
        block = bytes(payload[cls.LENGTH:])
        signature = g.Signature(link_id=block[0], timestamp=int.from_bytes(block[1:7], "little"), mac=block[7:13])
        payload = payload[:cls.LENGTH]
    values = struct.unpack(cls.FORMAT, payload)
    kwargs = {f[0]: _enum_or_int(f[5], v) for f, v in zip(cls.FIELDS, values)}
    if signature is not None:
        return cls(**kwargs, seq=seq, signature=signature)
    return cls(**kwargs, seq=seq)


_NEED_MORE = 0
_REJECT = -1
_MAX_FOREIGN = 4  # candidates of another version followed at once (more in a burst are noise)


class StreamDecoder:
    """Turns a byte stream into messages; never raises, whatever the input.

    ``feed(data)`` returns the complete valid messages found so far, each with its ``seq``.
    A frame repeated by the radio (same SEQ and CRC as the previous frame) is dropped and counted
    as a duplicate. ``stats`` holds the same counters as the C decoder. ``peer_version`` is the
    version of the last rejected frame of another version whose CRC is consistent (so not noise
    after a stray 0xA5: that passes with probability 1/256), ``peer_version_frames`` how many such
    frames were seen; ``peer_boot`` the last BOOT received.
    """

    def __init__(self):
        self._buf = bytearray()
        self._stats = dict.fromkeys(STAT_NAMES, 0)
        self._last = None  # (seq, crc) of the last accepted frame
        self._foreign = []  # (bytes so far, frame length) of candidates of another version
        self.peer_version: int | None = None
        self.peer_version_frames = 0
        self.peer_boot: g.Boot | None = None

    @property
    def stats(self) -> dict:
        """A copy of the counters: frames_ok, the rejections, lost, duplicates, garbage_bytes."""
        return dict(self._stats)

    @property
    def rejected(self) -> int:
        """Rejected candidate frames (as HEALTH.rx_rejected counts them on the Nano)."""
        return sum(self._stats[k] for k in REJECTION_STATS)

    @property
    def pending(self) -> int:
        """Bytes held for an undecided candidate frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> list:
        # Any content is fine; only a non-bytes argument (a programming error) raises TypeError.
        data = memoryview(data).cast("B")
        if self._foreign:
            self._judge_foreign(bytes(data))
        out = []
        buf = self._buf
        buf += data
        stats = self._stats
        pos, n = 0, len(buf)
        while pos < n:
            start = buf.find(_STX_BYTE, pos)
            if start < 0:
                stats["garbage_bytes"] += n - pos
                pos = n
                break
            stats["garbage_bytes"] += start - pos
            pos = start
            result = self._check(buf, pos, n)
            if result == _NEED_MORE:
                break
            if result == _REJECT:
                stats["garbage_bytes"] += 1
                pos += 1
                continue
            message = self._deliver(bytes(buf[pos:pos + result]))
            if message is not None:
                out.append(message)
            pos += result
        del buf[:pos]
        return out

    def _check(self, buf: bytearray, pos: int, n: int) -> int:
        # Same decisions, in the same order, as nl_check in nanolink.c.
        avail = n - pos
        stats = self._stats
        if avail < 2:
            return _NEED_MORE
        length = buf[pos + 1]
        if length > g.MAX_PAYLOAD:
            stats["bad_length"] += 1
            return _REJECT
        frame_len = length + g.OVERHEAD
        if avail < 3:
            return _NEED_MORE
        version = buf[pos + 2]
        if version != g.PROTOCOL_VERSION:
            stats["version_mismatch"] += 1
            # Rejected at once (so it holds nothing back), but followed on the side: when its CRC
            # fits some crc_extra, it is a frame of another version rather than noise.
            if len(self._foreign) < _MAX_FOREIGN:
                self._foreign.append((bytearray(buf[pos:min(n, pos + frame_len)]), frame_len))
                self._judge_foreign()
            return _REJECT
        if avail < g.HEADER_LEN:
            return _NEED_MORE
        cls = g.MESSAGES.get(buf[pos + 4])
        if cls is None:
            stats["unknown_msgid"] += 1
            return _REJECT
        if length != cls.LENGTH and not (cls.DIRECTION == "downlink" and length == cls.SIGNED_LENGTH):
            stats["bad_length"] += 1
            return _REJECT
        if avail < frame_len:
            return _NEED_MORE
        crc = crc16(bytes([cls.CRC_EXTRA]), crc16(buf[pos + 1:pos + g.HEADER_LEN + length]))
        received = buf[pos + frame_len - 2] | buf[pos + frame_len - 1] << 8
        if crc != received:
            stats["crc_errors"] += 1
            return _REJECT
        return frame_len

    def _judge_foreign(self, data: bytes = b""):
        still = []
        for frame, frame_len in self._foreign:
            frame += data[:frame_len - len(frame)]
            if len(frame) < frame_len:
                still.append((frame, frame_len))
                continue
            crc = crc16(frame[1:-2])
            if _crc_fits_some_extra(crc, frame[-2] | frame[-1] << 8):
                self.peer_version = frame[2]
                self.peer_version_frames += 1
        self._foreign = still

    def _deliver(self, frame: bytes):
        stats = self._stats
        seq, msgid = frame[3], frame[4]
        crc = frame[-2] | frame[-1] << 8
        if self._last == (seq, crc):
            stats["duplicates"] += 1
            return None
        if self._last is not None and msgid != g.Boot.ID:
            stats["lost"] += (seq - self._last[0] - 1) & 0xFF
        self._last = (seq, crc)
        stats["frames_ok"] += 1
        message = decode_payload(msgid, frame[g.HEADER_LEN:-g.CRC_LEN], seq=seq)
        if isinstance(message, g.Boot):
            self.peer_boot = message
        return message

    @property
    def compatibility_problem(self) -> str | None:
        """What to tell the user when the peer speaks another protocol, or None when all is well."""
        if self.peer_boot is not None:
            problem = boot_problem(self.peer_boot)
            if problem:
                return problem
        if self.peer_version is not None:
            return (
                f"the Nano sends frames of nanolink protocol version {self.peer_version}, this ground station "
                f"speaks version {g.PROTOCOL_VERSION}: those frames are ignored; flash the firmware built from "
                f"the same revision as this ground station (make -C firmware/arduino_nano)"
            )
        return None


def boot_problem(boot) -> str | None:
    """The user-facing message when a BOOT shows a firmware built from another messages.json."""
    if boot.protocol_version != g.PROTOCOL_VERSION or boot.layout_hash != g.LAYOUT_HASH:
        return (
            f"the Nano firmware {boot.fw_major}.{boot.fw_minor}.{boot.fw_patch} was built for nanolink version "
            f"{boot.protocol_version} layout {boot.layout_hash:#06x}; this ground station speaks version "
            f"{g.PROTOCOL_VERSION} layout {g.LAYOUT_HASH:#06x}: messages whose layout changed are rejected; "
            f"flash the firmware built from the same revision (make -C firmware/arduino_nano)"
        )
    return None


def decode_frame(frame: bytes):
    """The message of exactly one whole frame; ``ProtocolError`` saying why when it is not valid."""
    decoder = StreamDecoder()
    messages = decoder.feed(frame)
    if len(messages) == 1 and decoder.pending == 0 and decoder.stats["garbage_bytes"] == 0:
        return messages[0]
    reasons = [k for k in REJECTION_STATS if decoder.stats[k]]
    if decoder.pending:
        reasons.append("truncated")
    if decoder.stats["garbage_bytes"] and not reasons:
        reasons.append("bytes outside a frame")
    raise ProtocolError(f"not one valid nanolink frame ({', '.join(reasons) or 'empty'}): {bytes(frame).hex()}")


# ---------------------------------------------------------------------------------------------


def _show(value) -> str:
    if isinstance(value, enum.IntFlag):
        names = [m.name for m in type(value) if m.value and value & m.value == m.value]
        rest = int(value) & ~sum(m.value for m in type(value))
        if rest:
            names.append(hex(rest))
        return "|".join(names) or "0"
    if isinstance(value, enum.Enum):
        return value.name
    return str(value)


def describe(message) -> str:
    """One line for a person: ``TRIGGER seq=7 time_ms=123456 index=2 threshold_cm=135 measured_cm=134``."""
    cls = type(message)
    if g.MESSAGES.get(getattr(cls, "ID", None)) is not cls:
        return repr(message)
    parts = [cls.NAME, f"seq={message.seq}"]
    for name, *_ in cls.FIELDS:
        value = getattr(message, name)
        if name in ("cmd_msgid",) and value in g.MESSAGES:
            parts.append(f"{name}={g.MESSAGES[value].NAME}")
        else:
            parts.append(f"{name}={_show(value)}")
    return " ".join(parts)
