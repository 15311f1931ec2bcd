"""The drone's video chain: 640x360 BGR image -> 640x368 H.264 (PyAV libx264) -> PaVE frames.

The encoder is set up to give what the real drone's encoder gives (compare pave.bin): baseline
profile, one slice per frame, no B-frames, an IDR every ``gop`` frames that carries its SPS and PPS
in front (header1_size/header2_size), 4-byte start codes, no SEI, P-frames in between.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from fractions import Fraction

import av
import cv2
import numpy as np

from . import pave

DISPLAY_W, DISPLAY_H = 640, 360
CODED_W, CODED_H = 640, 368

NAL_SLICE, NAL_IDR, NAL_SEI, NAL_SPS, NAL_PPS, NAL_AUD = 1, 5, 6, 7, 8, 9


def split_nals(data: bytes) -> list[bytes]:
    """NAL units of an Annex B byte string, without their start codes."""
    starts = []
    i = data.find(b"\x00\x00\x01")
    while i >= 0:
        starts.append(i + 3)
        i = data.find(b"\x00\x00\x01", i + 3)
    nals = []
    for k, s in enumerate(starts):
        end = starts[k + 1] - 3 if k + 1 < len(starts) else len(data)
        # A 4-byte start code leaves its leading zero at the end of the previous NAL; a NAL itself
        # never ends in a zero byte (its RBSP trailing bits end with a 1), so stripping is safe.
        nals.append(data[s:end].rstrip(b"\x00"))
    return [n for n in nals if n]


@dataclass(frozen=True)
class EncodedFrame:
    """One access unit ready to be wrapped: the payload and what the PaVE header says of it."""

    payload: bytes
    frame_type: int
    sps_size: int
    pps_size: int


class H264Encoder:
    """libx264 through a PyAV codec context, one access unit per ``encode`` call."""

    def __init__(self, fps: int = 30, gop: int = 15, bitrate_kbps: int | None = None):
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height = CODED_W, CODED_H
        ctx.pix_fmt = "yuv420p"
        ctx.time_base = Fraction(1, fps)
        ctx.framerate = Fraction(fps, 1)
        ctx.gop_size = gop
        if bitrate_kbps:
            ctx.bit_rate = bitrate_kbps * 1000
        ctx.options = {
            "preset": "ultrafast",
            "tune": "zerolatency",
            "profile": "baseline",
            "level": "3.0",
            # One thread and no sliced threads: one slice per frame, as the drone's encoder;
            # repeat-headers puts SPS/PPS before every IDR so a client can join at any IDR.
            "x264-params": f"keyint={gop}:min-keyint={gop}:scenecut=0:bframes=0:repeat-headers=1:"
                           "threads=1:sliced-threads=0:aud=0",
        }
        self._ctx = ctx
        self._pts = 0

    def encode(self, image: np.ndarray) -> EncodedFrame:
        """``image``: (360 or 368, 640, 3) uint8 BGR. Returns the access unit of this frame."""
        if image.shape[0] == DISPLAY_H:
            # Coded height is a whole number of macroblocks; repeat the last row (cheap to code).
            image = cv2.copyMakeBorder(image, 0, CODED_H - DISPLAY_H, 0, 0, cv2.BORDER_REPLICATE)
        # BT.601 limited range as libswscale's, by OpenCV straight into the encoder's planes: a third
        # of the encode's CPU less than a bgr24 VideoFrame reformatted (its copy in and its conversion)
        planes = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_BGR2YUV_I420)
        frame = av.VideoFrame.from_ndarray(planes, format="yuv420p")
        frame.pts = self._pts
        self._pts += 1
        data = b"".join(bytes(p) for p in self._ctx.encode(frame))
        return self._wrap(data)

    def close(self) -> None:
        try:
            for _ in self._ctx.encode(None):
                pass
        except (av.error.EOFError, ValueError):
            pass

    @staticmethod
    def _wrap(data: bytes) -> EncodedFrame:
        nals = [n for n in split_nals(data) if n[0] & 0x1F not in (NAL_SEI, NAL_AUD)]
        types = [n[0] & 0x1F for n in nals]
        sps = sum(4 + len(n) for n in nals if n[0] & 0x1F == NAL_SPS)
        pps = sum(4 + len(n) for n in nals if n[0] & 0x1F == NAL_PPS)
        payload = b"".join(b"\x00\x00\x00\x01" + n for n in nals)
        frame_type = pave.FRAME_TYPE_IDR if NAL_IDR in types else pave.FRAME_TYPE_P
        return EncodedFrame(payload, frame_type, sps, pps)


@dataclass
class VideoFrame:
    """A frame on its way to the clients: captured at ``capture_t``, sent at ``release_t`` (sim s)."""

    frame_number: int
    capture_t: float
    release_t: float
    data: bytes  # PaVE header + payload
    frame_type: int
    sent_t: float | None = None


class PaveFramer:
    """Numbers frames and keeps the stream byte position, as the drone does."""

    def __init__(self, stream_id: int = 5, clock_offset_ms: int = 0):
        self.stream_id = stream_id
        self.clock_offset_ms = clock_offset_ms
        self.byte_position = 0

    def frame(self, enc: EncodedFrame, frame_number: int, capture_t: float) -> bytes:
        header = pave.PaveHeader(
            payload_size=len(enc.payload), frame_number=frame_number,
            timestamp_ms=int(round(capture_t * 1000.0)) + self.clock_offset_ms,
            frame_type=enc.frame_type, stream_byte_position=self.byte_position,
            header1_size=enc.sps_size, header2_size=enc.pps_size, stream_id=self.stream_id,
        )
        self.byte_position += len(enc.payload)
        return header.pack() + enc.payload


class FrameDropper:
    """Frame loss: with probability ``rate`` a frame is lost, and the rest of its GOP with it.

    The real drone drops frames when the Wi-Fi cannot carry them and resumes at the next IDR, so the
    stream a client receives always decodes; a lost P-frame alone would leave it corrupt.
    """

    def __init__(self, rate: float = 0.0, seed: int = 0):
        self.rate = rate
        self._rng = random.Random(seed)
        self._dropping = False
        self.dropped = 0

    def keep(self, frame_type: int) -> bool:
        if frame_type == pave.FRAME_TYPE_IDR:
            self._dropping = False
        if not self._dropping and self.rate > 0 and self._rng.random() < self.rate:
            self._dropping = True
        if self._dropping:
            self.dropped += 1
            return False
        return True
