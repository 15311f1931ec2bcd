"""``ARDrone``: the AT sender, the navdata client and the video client of one AR.Drone 2.0."""

from __future__ import annotations

import logging
import math
import socket
import time

from ..errors import DroneError, VideoError
from . import at
from .framesync import FrameMatch, FrameSelector
from .navdata import AIRBORNE, ControlState, DroneState, Navdata
from .navdata_client import ConfigHandshake, NavdataClient
from .sender import AtSender, CommandState, UdpCommandTransport
from .video import FrameBuffer, VideoClient, VideoPipeline

log = logging.getLogger(__name__)

DEFAULT_ADDRESS = "192.168.1.1"
DEFAULT_VIDEO_LATENCY_S = 0.4  # the paper's measured latency; calibrate per set-up (docs/drone.md)


def check_address(address, name: str = "address") -> str:
    """``address`` when it is an IPv4 address or a host name that resolves to one, else ``ValueError``.

    Without this check a typo would only show as "no navdata": the sockets swallow a send to an
    address that cannot exist, as they must for a drone that is merely not there yet.
    """
    text = str(address).strip() if address is not None else ""
    if not text:
        raise ValueError(f"{name}: give the drone's IPv4 address (the AR.Drone 2.0's own is 192.168.1.1)")
    try:
        socket.inet_aton(text)
        if text.count(".") == 3:
            return text
        raise OSError  # "10.1" is valid for inet_aton but surely a typo here
    except OSError:
        pass
    try:
        socket.getaddrinfo(text, None, socket.AF_INET)
    except (OSError, UnicodeError):
        raise ValueError(f"{name}: {text!r} is not an IPv4 address or a known host name") from None
    return text


def check_seconds(value, name: str) -> float:
    """``value`` as a finite number of seconds > 0, else ``ValueError`` naming ``name``."""
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: {value!r} is not a number of seconds") from None
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"{name}: {value!r} must be a finite number of seconds > 0")
    return seconds


class ARDrone:
    """One AR.Drone 2.0 (or the simulator) at ``address``.

    ``connect()`` starts three threads: AT commands every 30 ms (hover when idle), navdata (with
    the navdata_demo handshake) and video (decoded into ``video``, a ring buffer). Use it as a
    context manager: leaving the block lands the drone if it was told to take off (waiting up to
    5 s), then closes. ``close()`` alone does not land.

    ``video_latency`` is the shortest capture-to-arrival delay of the video stream in seconds;
    :meth:`frame_for` uses it to turn PaVE timestamps into laptop times. ``clock_rate`` is the
    drone's seconds per laptop second (1 for a real drone; see ``groundstation.clock``).
    """

    def __init__(self, address: str = DEFAULT_ADDRESS, *, at_port: int = 5556, navdata_port: int = 5554,
                 video_port: int = 5555, video: bool = True, video_latency: float = DEFAULT_VIDEO_LATENCY_S,
                 command_timeout: float = 0.5, connect_timeout: float = 3.0,
                 config_ids: tuple[str, str, str] | None = None, at_local_port: int | None = None,
                 record=None, clock_rate: float = 1.0) -> None:
        for name, port in (("at_port", at_port), ("navdata_port", navdata_port), ("video_port", video_port)):
            if not isinstance(port, int) or not 0 < port < 65536:
                raise ValueError(f"{name}: {port!r} is not a port number")
        connect_timeout = check_seconds(connect_timeout, "connect_timeout")
        check_seconds(command_timeout, "command_timeout")
        self.address = check_address(address)
        self.ports = {"at": at_port, "navdata": navdata_port, "video": video_port}
        self.connect_timeout = connect_timeout
        self.commands = CommandState(command_timeout=command_timeout)
        self.selector = FrameSelector(video_latency, rate=clock_rate)
        self.handshake = ConfigHandshake(ids=config_ids)
        self._want_video = video
        self._record = record
        self._at_local_port = at_local_port
        self._sender: AtSender | None = None
        self._navdata: NavdataClient | None = None
        self._video: VideoClient | None = None
        self.video = FrameBuffer()

    # -- life cycle -------------------------------------------------------------------------------
    def connect(self, *, timeout: float | None = None) -> "ARDrone":
        """Start talking; :class:`DroneError` when no navdata arrives within ``timeout`` seconds."""
        timeout = self.connect_timeout if timeout is None else check_seconds(timeout, "timeout")
        if self._sender is not None:
            return self
        log.info("drone: connecting to %s (navdata %d, AT %d, video %s)", self.address, self.ports["navdata"],
                 self.ports["at"], self.ports["video"] if self._want_video else "off")
        try:
            transport = UdpCommandTransport(self.address, self.ports["at"], local_port=self._at_local_port)
            self._sender = AtSender(transport, self.commands).start()
            self._navdata = NavdataClient(self.address, self.ports["navdata"], handshake=self.handshake,
                                          on_state=self.commands.on_state,
                                          send_commands=self.commands.send_once).start()
            demo = self.handshake.request("general:navdata_demo", "TRUE")
            if self._want_video:
                pipeline = VideoPipeline(self.video, on_pave=lambda f: self.selector.observe(f.timestamp_ms, f.arrival))
                self._video = VideoClient(self.address, self.ports["video"], pipeline, record=self._record).start()
            if self._navdata.wait(timeout=timeout) is None:
                raise DroneError(f"no navdata from {self.address}:{self.ports['navdata']} within {timeout:g} s "
                                 "(is this computer on the drone's Wi-Fi, and the drone switched on?)")
            self._wait(lambda: self.handshake.is_done(demo), timeout,
                       "the drone did not acknowledge general:navdata_demo")
        except BaseException as exc:
            log.info("drone: connecting to %s failed: %s", self.address, exc)   # the caller reports it
            self.close()
            raise
        log.info("drone: connected to %s (navdata_demo acknowledged)", self.address)
        return self

    def close(self) -> None:
        for part in (self._video, self._navdata, self._sender):
            if part is not None:
                part.stop()
        if self._sender is not None:
            self._sender.transport.close()
        self._sender = self._navdata = self._video = None

    def __enter__(self) -> "ARDrone":
        return self.connect()

    def __exit__(self, *exc) -> None:
        # Leaving the block while flying (an exception, a forgotten land()): land rather than leave
        # the drone hovering until its battery runs out.
        if self._sender is not None and self.commands.takeoff_requested:
            try:
                self.land(timeout=5.0)
            except DroneError:
                pass
        self.close()

    def _require(self) -> None:
        if self._sender is None:
            raise DroneError("not connected: call connect() first (or use 'with ARDrone(...) as drone')")

    def _wait(self, condition, timeout: float, message: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise DroneError(f"{message} within {timeout:g} s")
            time.sleep(0.01)

    # -- navdata ---------------------------------------------------------------------------------
    @property
    def navdata(self) -> Navdata | None:
        """The latest navdata packet (None before the first one)."""
        return self._navdata.latest if self._navdata is not None else None

    def wait_navdata(self, predicate=lambda nav: True, timeout: float = 1.0) -> Navdata:
        """The latest navdata once ``predicate(navdata)`` holds; :class:`DroneError` after ``timeout``."""
        self._require()
        nav = self._navdata.wait(predicate, timeout)
        if nav is None:
            raise DroneError(f"no matching navdata from {self.address} within {timeout:g} s")
        return nav

    @property
    def stats(self) -> dict:
        out = {"at_datagrams": self._sender.datagrams_sent if self._sender else 0,
               "watchdog_resets": self.commands.watchdog_resets}
        if self._navdata is not None:
            out.update(("navdata_" + k, v) for k, v in self._navdata.stats.items())
        if self._video is not None:
            out.update(("video_" + k, v) for k, v in self._video.stats.items())
            out.update(("video_" + k, v) for k, v in self._video.pipeline.stats.items())
        return out

    # -- flight ----------------------------------------------------------------------------------
    def config(self, key: str, value, *, timeout: float = 2.0) -> None:
        """Set a configuration key and wait for the drone's acknowledgement."""
        self._require()
        ticket = self.handshake.request(key, value)
        self._wait(lambda: self.handshake.is_done(ticket), timeout, f"the drone did not acknowledge {key}")

    def flat_trim(self) -> None:
        """Calibrate the horizontal plane; only while landed on level ground."""
        self._require()
        self.commands.send_once(at.ftrim)

    def takeoff(self, *, wait: bool = True, timeout: float = 10.0) -> None:
        """Take off; with ``wait``, return once navdata reports flying or hovering."""
        self._require()
        nav = self.navdata
        if nav is not None and nav.has(DroneState.EMERGENCY):
            raise DroneError("the drone is in emergency state: call reset_emergency() before takeoff")
        self.commands.set_takeoff(True)
        if wait:
            self._wait_control(AIRBORNE, timeout, "the drone did not take off")

    def land(self, *, wait: bool = True, timeout: float = 10.0) -> None:
        """Land; with ``wait``, return once navdata reports landed."""
        self._require()
        self.commands.set_takeoff(False)
        if wait:
            self._wait_control({ControlState.LANDED}, timeout, "the drone did not land")

    def emergency(self) -> None:
        """Cut the motors at once (the drone falls): for a crash about to happen, not for landing."""
        self._require()
        self.commands.emergency(time.monotonic(), enter=True)

    def reset_emergency(self) -> None:
        """Leave the emergency state (after a cut-out or a crash), so that takeoff is possible again."""
        self._require()
        nav = self.navdata
        if nav is None or nav.has(DroneState.EMERGENCY):
            self.commands.emergency(time.monotonic(), enter=False)

    def move(self, roll: float = 0.0, pitch: float = 0.0, gaz: float = 0.0, yaw: float = 0.0) -> None:
        """Fly with tilts and rates as fractions of the configured maxima, each clamped to [-1, 1].

        The command holds for ``command_timeout`` seconds (0.5 by default); repeat it to keep flying,
        otherwise the drone hovers. roll > 0: right; pitch < 0: forward; gaz > 0: up; yaw > 0: clockwise.
        """
        self._require()
        self.commands.set_motion(roll, pitch, gaz, yaw, time.monotonic())

    def hover(self) -> None:
        self._require()
        self.commands.hover()

    def _wait_control(self, states, timeout: float, message: str) -> None:
        def reached(nav: Navdata) -> bool:
            return nav.demo is not None and nav.demo.control_state in states
        nav = self._navdata.wait(reached, timeout)
        if nav is None:
            last = self.navdata
            detail = ""
            if last is not None and last.demo is not None:
                detail = f" (control state {getattr(last.demo.control_state, 'name', last.demo.control_state)})"
            if last is not None and last.has(DroneState.EMERGENCY):
                detail += " (emergency state)"
            raise DroneError(f"{message} within {timeout:g} s{detail}")

    # -- video -----------------------------------------------------------------------------------
    def wait_frame(self, timeout: float = 2.0):
        """The newest decoded frame, waiting up to ``timeout`` seconds for the first one."""
        self._require_video()
        if not self.video.wait_for(lambda frames: len(frames) > 0, timeout):
            raise VideoError(f"no video frame from {self.address}:{self.ports['video']} within {timeout:g} s")
        return self.video.latest()

    def frame_for(self, local_time: float, *, timeout: float = 1.0, max_error: float = 0.1) -> FrameMatch:
        """The buffered frame captured nearest ``local_time`` (a ``time.monotonic`` value).

        For a Nano trigger pass its local time (``Received.local_time`` from ``groundstation.link``).
        Waits until a frame captured after ``local_time`` has arrived (about ``video_latency``
        after it), at most ``timeout`` seconds; :class:`VideoError` when no frame is within
        ``max_error`` seconds of the time.
        """
        self._require_video()
        return match_frame(self.video, self.selector, local_time, timeout=timeout, max_error=max_error)

    def _require_video(self) -> None:
        self._require()
        if self._video is None:
            raise VideoError("video is disabled for this connection (ARDrone(..., video=False))")


def match_frame(buffer: FrameBuffer, selector: FrameSelector, local_time: float, *, timeout: float = 1.0,
                max_error: float = 0.1) -> FrameMatch:
    """``ARDrone.frame_for`` on any buffer and selector: wait until the choice is final, then choose."""
    buffer.wait_for(lambda frames: selector.is_final(frames, local_time), timeout)
    match = selector.select(buffer.snapshot(), local_time)
    if match is None:
        raise VideoError(f"no video frame to match time {local_time:.3f}")
    if abs(match.error_s) > max_error:
        raise VideoError(f"the nearest video frame was captured {match.error_s * 1000:+.0f} ms from the "
                         f"requested time (limit {max_error * 1000:.0f} ms): video stalled or the time is "
                         "outside the buffer")
    return match
