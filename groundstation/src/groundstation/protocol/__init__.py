"""The nanolink wire protocol between the Arduino Nano and the ground station (pure bytes).

Generated from protocol/messages.json (see protocol/SPEC.md)::

    from groundstation.protocol import Trigger, encode, StreamDecoder
    frame = encode(Trigger(time_ms=1200, index=1, threshold_cm=150, measured_cm=149), seq=3)
    decoder = StreamDecoder()
    decoder.feed(frame)        # [Trigger(time_ms=1200, index=1, ...)], seq 3
    decoder.stats              # {'frames_ok': 1, 'crc_errors': 0, ...}
"""

from ._generated import *  # noqa: F401,F403 - the message classes, enums and constants
from ._generated import (  # noqa: F401 - named for readers and linters
    BAUD_DEFAULT,
    LAYOUT_HASH,
    MAX_FRAME,
    MAX_PAYLOAD,
    MESSAGES,
    MESSAGES_BY_NAME,
    PROTOCOL_VERSION,
    STX,
    TRIGGER_REPEAT,
    TRIGGER_REPEAT_MS,
    Ack,
    Boot,
    Config,
    Distance,
    DistFlag,
    GetConfig,
    Health,
    Mode,
    ModeReason,
    Nack,
    NackReason,
    OpMode,
    Ping,
    ResetCause,
    Safety,
    SetConfig,
    SetKey,
    SetMode,
    Signature,
    SIGNATURE_LEN,
    KEY_BYTES,
    KeyState,
    SIGN_EPOCH_UNIX,
    SIGN_TICK_US,
    SIGN_RESERVE_S,
    Trigger,
)
from .codec import (  # noqa: F401
    REJECTION_STATS,
    STAT_NAMES,
    Encoder,
    StreamDecoder,
    boot_problem,
    crc16,
    decode_frame,
    decode_payload,
    describe,
    encode,
    encode_payload,
    signature_mac,
    verify_signature,
)
