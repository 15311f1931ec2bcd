"""Signed commands to the Nano (protocol/SPEC.md section 11, docs/security.md): the link key file,
the timestamps, and the signer the link sends every command through.

Pure Python (standard library: ``secrets``, ``hmac``, ``os``); no serial port here::

    from groundstation.signing import Signer, generate_key, save_key
    save_key(generate_key())              # ~/.config/groundstation/link.key, mode 0600
    signer = Signer.from_key_file()       # KeyFileError when missing: run `groundstation pair`
    frame = signer.encode(SetMode(mode=OpMode.PASSIVE), seq=4)

The key file holds the 32-byte key as 64 hexadecimal digits and a newline. Its path is
``$GROUNDSTATION_LINK_KEY`` when set, else ``$XDG_CONFIG_HOME/groundstation/link.key`` (by default
``~/.config/groundstation/link.key``); every command taking a key also takes ``--key-file``.
"""

from __future__ import annotations

import os
import pathlib
import secrets
import stat
import threading
import time

from .errors import GroundStationError
from .protocol import _generated as g
from .protocol import codec

KEY_ENV = "GROUNDSTATION_LINK_KEY"
TICKS_PER_S = 1_000_000 // g.SIGN_TICK_US
DEFAULT_LINK_ID = 1
PAIR_HINT = "pair the Nano first: groundstation pair --port PORT (docs/security.md)"
# A Nano's floor is at most its newest accepted timestamp + SIGN_RESERVE_S (its EEPROM mark), and a
# Nano reset twice in a row jumps once more: a floor further ahead than this did not come from it.
MAX_FLOOR_LEAD_S = 3 * g.SIGN_RESERVE_S


class KeyFileError(GroundStationError):
    """The link key file is missing, unreadable, malformed, or readable by other users."""


def default_key_path() -> pathlib.Path:
    """Where the link key lives: ``$GROUNDSTATION_LINK_KEY``, else the XDG config folder."""
    env = os.environ.get(KEY_ENV)
    if env:
        return pathlib.Path(env).expanduser()
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return pathlib.Path(base) / "groundstation" / "link.key"


def generate_key() -> bytes:
    """A new random 32-byte link key (``secrets``, the operating system's CSPRNG)."""
    return secrets.token_bytes(g.KEY_BYTES)


def _key_path(path) -> pathlib.Path:
    if path is None:
        return default_key_path()
    if not isinstance(path, (str, os.PathLike)) or not str(path):
        raise ValueError(f"path: expected a file path, got {path!r}")
    return pathlib.Path(path).expanduser()


def load_key(path=None) -> bytes:
    """The 32-byte key of the key file at ``path`` (default: :func:`default_key_path`).

    Raises
    ------
    KeyFileError
        One line naming the file: missing (with how to pair), unreadable, not 64 hex digits, or
        readable or writable by group or others (a key others can read is no secret).
    """
    path = _key_path(path)
    try:
        info = path.stat()
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        raise KeyFileError(f"no link key at {path}: {PAIR_HINT}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"cannot read the link key {path}: {exc}") from None
    if not stat.S_ISREG(info.st_mode):
        raise KeyFileError(f"the link key {path} is not a regular file")
    if info.st_mode & 0o077:
        raise KeyFileError(f"the link key {path} is accessible to other users (mode {stat.S_IMODE(info.st_mode):04o}): "
                           f"chmod 600 {path}, and pair again if others may have read it")
    digits = text.strip()
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        key = b""
    if len(key) != g.KEY_BYTES or len(digits) != 2 * g.KEY_BYTES:
        raise KeyFileError(f"the link key {path} is not {2 * g.KEY_BYTES} hexadecimal digits: {PAIR_HINT}")
    return key


def save_key(key: bytes, path=None) -> pathlib.Path:
    """Write ``key`` to ``path`` (default: :func:`default_key_path`) with mode 0600; returns the path.

    The folder is created with mode 0700 when missing. The file is written under a temporary
    name and renamed, so a crash leaves either the old key or the new one, never half of one.
    """
    if not isinstance(key, (bytes, bytearray)) or len(key) != g.KEY_BYTES:
        raise ValueError(f"key: expected {g.KEY_BYTES} bytes")
    path = _key_path(path)
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.fchmod(fd, 0o600)  # O_CREAT's mode does not apply to an existing file
            os.write(fd, (bytes(key).hex() + "\n").encode("ascii"))
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        raise KeyFileError(f"cannot write the link key {path}: {exc}") from None
    return path


def check_key_path_writable(path=None) -> pathlib.Path:
    """Make sure a key can be written at ``path`` (creating its folder, mode 0700) before a Nano is
    given the key: ``KeyFileError`` naming the path otherwise. Returns the path."""
    path = _key_path(path)
    if path.is_dir():
        raise KeyFileError(f"cannot write the link key {path}: it is a folder")
    probe = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise KeyFileError(f"cannot write the link key {path}: {exc}") from None
    return path


def timestamp_now(now: float | None = None) -> int:
    """The signature timestamp of ``now`` (Unix seconds, default the current time): 10 us units
    since 2015-01-01 00:00:00 UTC."""
    now = time.time() if now is None else now
    return max(0, int((now - g.SIGN_EPOCH_UNIX) * TICKS_PER_S))


class Signer:
    """Signs downlink commands with one key and one link id, timestamps strictly increasing.

    Parameters
    ----------
    key : bytes
        The 32-byte link key.
    link_id : int
        0..255; one per ground station (default 1).
    clock : callable
        Unix time in seconds (``time.time``); injected by tests.

    Notes
    -----
    A timestamp is the largest of: the clock, the last one plus one, and the Nano's floor plus one
    (``note_health``: after a reset of the Nano its floor is the high-water mark it reserved,
    possibly ahead of this clock). ``note_boot`` jumps ``SIGN_RESERVE_S`` ahead, so a command sent
    right after a reset, before the next HEALTH, is not refused either.
    """

    def __init__(self, key: bytes, link_id: int = DEFAULT_LINK_ID, *, clock=time.time):
        codec._check_key(key)
        codec._check_byte("link_id", link_id)
        self.key = bytes(key)
        self.link_id = link_id
        self._clock = clock
        self._last = -1
        self._floor = -1
        self.ignored_floors = 0
        self._lock = threading.Lock()
        self.path: pathlib.Path | None = None

    @classmethod
    def from_key_file(cls, path=None, link_id: int = DEFAULT_LINK_ID) -> "Signer":
        """A signer with the key of the key file (``KeyFileError`` saying to pair when missing)."""
        signer = cls(load_key(path), link_id)
        signer.path = _key_path(path)
        return signer

    def next_timestamp(self) -> int:
        with self._lock:
            stamp = max(timestamp_now(self._clock()), self._last + 1, self._floor + 1)
            if stamp > codec.STAMP_MAX:
                raise GroundStationError("signature timestamps exhausted (clock past 2104): pair with a new key")
            self._last = stamp
            return stamp

    def note_health(self, health) -> bool:
        """Take the Nano's timestamp floor from a HEALTH message; returns whether it was taken.

        The uplink is not signed, so a HEALTH may be a stranger's: a floor further ahead of this
        clock than a Nano can reserve (``MAX_FLOOR_LEAD_S``) is ignored, else one forged HEALTH
        could push our timestamps to the end of their range and lock the link until a new pairing.
        """
        floor = int(health.stamp_floor_lo) | int(health.stamp_floor_hi) << 32
        with self._lock:
            limit = max(timestamp_now(self._clock()), self._last) + MAX_FLOOR_LEAD_S * TICKS_PER_S
            if floor > limit:
                self.ignored_floors += 1
                return False
            self._floor = max(self._floor, floor)
            return True

    def note_boot(self) -> None:
        """The Nano restarted: its floor (its EEPROM mark) may be up to SIGN_RESERVE_S ahead of the
        newest timestamp it accepted, ours or an earlier session's (opening a Nano's USB port resets
        it): jump that far ahead of our clock and our last timestamp."""
        with self._lock:
            base = max(self._last, timestamp_now(self._clock()))
            self._floor = max(self._floor, base + g.SIGN_RESERVE_S * TICKS_PER_S)

    def encode(self, message, seq: int) -> bytes:
        """The signed frame of downlink ``message`` with ``seq``."""
        return codec.encode(message, seq=seq, key=self.key, link_id=self.link_id, timestamp=self.next_timestamp())

    def verify(self, frame: bytes) -> bool:
        """Whether ``frame`` is a downlink frame signed with this key (the mac only)."""
        return codec.verify_signature(frame, self.key)


def key_to_set_key(key: bytes):
    """The SET_KEY message carrying ``key`` (its 8 u32 fields are the key's bytes, little-endian)."""
    codec._check_key(key)
    words = [int.from_bytes(key[4 * i:4 * i + 4], "little") for i in range(8)]
    return g.SetKey(*words)
