"""The Parrot AR.Drone 2.0 over Wi-Fi: AT commands (UDP 5556), navdata (UDP 5554), video (TCP 5555).

Pure codecs (``at``, ``navdata``, ``pave``, ``framesync``) see only bytes and numbers; the transports
(``sender``, ``navdata_client``, ``video``) own the sockets and threads; ``client.ARDrone`` ties them
together. See docs/drone.md.
"""

from .client import ARDrone
from .framesync import FrameMatch, FrameSelector, PaveClock
from .navdata import ControlState, DroneState, Navdata, NavdataDemo, NavdataError, parse_navdata, state_names
from .pave import FrameType, PaveFrame, PaveParser
from .video import DecodedFrame, FrameBuffer, VideoClient, VideoPipeline, decode_file

__all__ = [
    "ARDrone", "PaveClock", "FrameMatch", "FrameSelector", "ControlState", "DroneState", "Navdata",
    "NavdataDemo", "NavdataError", "parse_navdata", "state_names", "FrameType", "PaveFrame", "PaveParser",
    "DecodedFrame", "FrameBuffer", "VideoClient", "VideoPipeline", "decode_file",
]
