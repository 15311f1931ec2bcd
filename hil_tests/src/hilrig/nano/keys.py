"""The link key of the rig's simulated Nanos: the EEPROM image simnano is given carries it, and the
ground station's link in the rig signs with it.

The layout is the firmware's (firmware/arduino_nano/src/sign.h), written here from that
description: a key record (version, 32 key bytes, CRC-16) at byte 16 and two high-water-mark slots
(6 timestamp bytes, CRC-16) at bytes 52 and 60. A test that gets it wrong sees every command
refused, so the rig checks the firmware as much as it is checked by it.
"""

from __future__ import annotations

import hashlib
import pathlib

from groundstation.protocol import crc16

# Not a secret: the key of simulated Nanos only.
RIG_KEY = hashlib.sha256(b"hilrig simulated Nano link key").digest()

EEPROM_SIZE = 1024
KEY_ADDR = 16
KEY_VERSION = 1
MARK_ADDR = 52
MARK_SLOT = 8


def eeprom_image(key: bytes | None = RIG_KEY, base: bytes | None = None) -> bytes:
    """A 1024-byte EEPROM image: ``base`` (erased, 0xFF, by default) with ``key`` and zero marks."""
    image = bytearray(base if base is not None else b"\xff" * EEPROM_SIZE)
    if len(image) != EEPROM_SIZE:
        raise ValueError(f"base: expected {EEPROM_SIZE} bytes, got {len(image)}")
    if key is not None:
        if len(key) != 32:
            raise ValueError("key: expected 32 bytes")
        record = bytes([KEY_VERSION]) + bytes(key)
        image[KEY_ADDR:KEY_ADDR + 35] = record + crc16(record).to_bytes(2, "little")
        zero = bytes(6)
        for slot in range(2):
            at = MARK_ADDR + slot * MARK_SLOT
            image[at:at + MARK_SLOT] = zero + crc16(zero).to_bytes(2, "little")
    return bytes(image)


def provision(path, key: bytes = RIG_KEY) -> pathlib.Path:
    """Create the EEPROM file at ``path`` holding ``key`` (an existing file is left as it is)."""
    path = pathlib.Path(path)
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(eeprom_image(key))
    return path
