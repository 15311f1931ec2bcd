"""The simulated AR.Drone 2.0: the drone's three network services around a flight model.

One simulation loop owns the simulated clock. At each fixed step (200 Hz by default) it reads the
AT and navdata datagrams that arrived, applies them, integrates the flight model, checks for
collisions, and does what is due in simulated time: navdata (15 Hz demo, 200 Hz full), the LIDAR
distance (``--lidar-udp``), a camera capture (``--fps``), the release of the video frames whose
latency has elapsed, and the pose log.

Two clocks:
- real time (``speed`` 1.0, or slower/faster): the loop runs on its own thread and the simulated time
  follows the monotonic clock times ``speed``; the camera is rendered on a thread of its own and
  encoded on another, so that the loop stays on time and frame N+1 renders (in the renderer
  process) while frame N encodes here; a capture that finds the renderer busy is skipped (counted in
  ``stats()["frames_skipped"]``), so on a slow machine the video comes at a lower rate, never late;
- lockstep (``lockstep=True``, for tests): nothing moves until :meth:`SimDrone.advance` is called;
  each step reads the sockets and renders inline, so a test's commands take effect at a known
  simulated time whatever the machine's load.
"""

from __future__ import annotations

import collections
import copy
import csv
import json
import math
import queue
import socket
import threading
import time
from dataclasses import dataclass, field, replace

from groundstation.errors import DroneError

from . import navdata as nd
from .at import AtCommand, AtParser
from .dynamics import Command, DroneState, FlightModel, FlightModelParams, FlightState
from .scene import Scene
from .video import FrameDropper, H264Encoder, PaveFramer, VideoFrame

NAVDATA_PORT, VIDEO_PORT, AT_PORT, CONTROL_PORT = 5554, 5555, 5556, 5559
WATCHDOG_S = 0.050  # no command for this long: COM watchdog bit, hover
COM_LOST_S = 2.0  # no traffic for this long: the client is gone, sequence restarts
DEMO_RATE_HZ, FULL_RATE_HZ = 15.0, 200.0
REF_EMERGENCY, REF_TAKEOFF = 1 << 8, 1 << 9
CTRL_CFG_GET, CTRL_ACK = 4, 5
CLIENT_QUEUE_FRAMES = 120  # a video client this far behind is disconnected, as a stuck TCP peer


@dataclass
class SimConfig:
    """Everything ``ardrone-sim`` can be told; the defaults are the real drone's."""

    address: str = "127.0.0.1"
    navdata_port: int = NAVDATA_PORT
    video_port: int = VIDEO_PORT
    at_port: int = AT_PORT
    control_port: int = CONTROL_PORT
    scenario: str | None = None
    latency_ms: float = 400.0
    fps: int = 30
    gop: int = 15
    drop_rate: float = 0.0
    lidar_udp: int | None = None
    lidar_rate_hz: float = 200.0
    speed: float = 1.0
    lockstep: bool = False
    physics_hz: int = 200
    video: bool = True
    log_path: str | None = None
    log_rate_hz: float = 50.0
    battery_pct: float = 100.0
    takeoff_altitude_m: float | None = None  # None: the scenario's start height, else 1.0 m
    start_flying: bool = False  # begin hovering at the start pose (saves the take-off in tests)
    seed: int = 0
    clock_offset_ms: int = 0  # added to PaVE timestamps (the drone's clock started before ours)
    # The AR.Drone 2.0 camera's flaws in the video (hilrig.world.CameraFlaws); off by default: the
    # motion blur's sub-frames cost four renders a frame, more than real time on 2 cores leaves.
    camera_flaws: bool | dict = False  # or a dict of CameraFlaws fields (a campaign draws them per flight)
    renderer: str = "gl"  # or "raycast": the former renderer, for comparisons (hilrig.bench simdrone)
    msaa: bool = True  # 4x multisampling of the camera; off: a third of the render's CPU on llvmpipe
    light: float = 1.0  # the room's brightness, a factor on every radiance (0.6 dim, 1.3 bright)
    image_noise: float = 0.0  # Gaussian noise added to the camera's image, grey levels (sigma)

    def validate(self) -> "SimConfig":
        def need(cond, name, value, what):
            if not cond:
                raise ValueError(f"{name}: {value!r} {what}")
        try:
            socket.inet_aton(self.address)
        except OSError:
            raise ValueError(f"address: {self.address!r} is not an IPv4 address") from None
        for name in ("navdata_port", "video_port", "at_port", "control_port"):
            v = getattr(self, name)
            need(isinstance(v, int) and 0 <= v <= 65535, name, v, "is not a port number")
        need(self.lidar_udp is None or (isinstance(self.lidar_udp, int) and 1 <= self.lidar_udp <= 65535),
             "lidar_udp", self.lidar_udp, "is not a port number")
        need(0 <= self.latency_ms <= 10000, "latency_ms", self.latency_ms, "is outside [0, 10000]")
        need(isinstance(self.fps, int) and 1 <= self.fps <= 60, "fps", self.fps, "is outside [1, 60]")
        need(isinstance(self.gop, int) and 1 <= self.gop <= 300, "gop", self.gop, "is outside [1, 300]")
        need(0.0 <= self.drop_rate < 1.0, "drop_rate", self.drop_rate, "is outside [0, 1)")
        need(1.0 <= self.lidar_rate_hz <= 1000.0, "lidar_rate_hz", self.lidar_rate_hz, "is outside [1, 1000]")
        need(0.01 <= self.speed <= 100.0, "speed", self.speed, "is outside [0.01, 100]")
        need(self.physics_hz in (100, 200, 400, 1000), "physics_hz", self.physics_hz, "is not 100, 200, 400 or 1000")
        need(0 < self.battery_pct <= 100, "battery_pct", self.battery_pct, "is outside (0, 100]")
        need(0.05 <= self.light <= 5.0, "light", self.light, "is outside [0.05, 5]")
        need(0.0 <= self.image_noise <= 50.0, "image_noise", self.image_noise, "is outside [0, 50] grey levels")
        need(self.takeoff_altitude_m is None or 0.3 <= self.takeoff_altitude_m <= 3.0, "takeoff_altitude_m",
             self.takeoff_altitude_m, "is outside [0.3, 3]")
        if self.log_path is not None and not str(self.log_path).endswith((".csv", ".jsonl")):
            raise ValueError(f"log: {self.log_path!r} must end with .csv or .jsonl")
        return self


@dataclass
class SentFrame:
    """What the simulator sent, for tests: numbers and simulated times (s)."""

    frame_number: int
    frame_type: int
    capture_t: float
    release_t: float
    sent_t: float
    size: int


@dataclass
class _NavdataSession:
    mode: str = "bootstrap"  # "bootstrap" | "demo" | "full"
    ack: bool = False
    options_mask: int = 1 << nd.TAG_DEMO
    sequence: int = 1
    next_t: float = 0.0
    clients: dict = field(default_factory=dict)  # address -> last time it asked (sim s)


class _VideoClient:
    def __init__(self, sock: socket.socket, peer, on_close):
        self.sock, self.peer = sock, peer
        self.queue: queue.Queue = queue.Queue(maxsize=CLIENT_QUEUE_FRAMES)
        self._on_close = on_close
        self.thread = threading.Thread(target=self._run, name=f"ardrone-video-{peer[1]}", daemon=True)
        self.closed = False

    def offer(self, data: bytes) -> None:
        try:
            self.queue.put_nowait(data)
        except queue.Full:
            self.close()

    def _run(self) -> None:
        try:
            while not self.closed:
                data = self.queue.get()
                if data is None:
                    break
                self.sock.sendall(data)
        except OSError:
            pass
        finally:
            self.close()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.queue.put_nowait(None)
        except queue.Full:
            pass
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        self._on_close(self)


class SimDrone:
    """A simulated AR.Drone 2.0 listening on ``address`` (navdata 5554/udp, video 5555/tcp, AT 5556/udp).

    >>> with SimDrone(address="127.0.0.5", lockstep=True) as drone:   # doctest: +SKIP
    ...     drone.advance(1.0)
    """

    def __init__(self, config: SimConfig | None = None, *, scene: Scene | None = None, on_event=None, **kwargs):
        self.config = replace(config or SimConfig(), **kwargs).validate()
        cfg = self.config
        self.scene = scene if scene is not None else Scene.load(cfg.scenario, camera_flaws=cfg.camera_flaws,
                                                                 seed=cfg.seed, renderer=cfg.renderer,
                                                                 msaa=cfg.msaa, light=cfg.light,
                                                                 noise_sigma=cfg.image_noise)
        start = self.scene.start
        altitude = cfg.takeoff_altitude_m if cfg.takeoff_altitude_m is not None else start.z
        params = FlightModelParams(takeoff_altitude_m=altitude)
        self.model = FlightModel(DroneState(x=start.x, y=start.y, yaw_deg=start.yaw_deg,
                                            battery_pct=cfg.battery_pct), params=params)
        if cfg.start_flying:
            self.model.state.z = altitude
            self.model.state.flight = FlightState.HOVERING
        self.dt = 1.0 / cfg.physics_hz
        self.t = 0.0
        self._step_count = 0
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._sockets: list[socket.socket] = []
        self._started = False
        self._on_event = on_event
        self.events: list[dict] = []

        self.at = AtParser()
        self.last_at_t = -math.inf
        self.last_traffic_t = -math.inf
        self.watchdog = True  # a drone nobody talks to has its COM watchdog bit set
        self._commands_fresh = False
        self.com_lost = False
        self.emergency_cause: str | None = None
        self._ref_emergency_held = False
        self.config_values: dict[str, str] = {
            "general:navdata_demo": "FALSE", "general:navdata_options": str(1 << nd.TAG_DEMO),
            "video:codec_fps": str(cfg.fps), "video:video_codec": "129", "video:bitrate": "1000",
            "control:euler_angle_max": f"{self.model.limits.euler_angle_max_rad:.7f}",
            "control:control_vz_max": f"{self.model.limits.control_vz_max_mm_s:.0f}",
            "control:control_yaw": f"{self.model.limits.control_yaw_rad_s:.7f}",
            "control:altitude_max": f"{self.model.limits.altitude_max_mm:.0f}",
            "control:altitude_min": f"{self.model.limits.altitude_min_mm:.0f}",
            "custom:session_id": "00000000", "custom:profile_id": "00000000",
            "custom:application_id": "00000000",
            "general:num_version_soft": "2.4.8",   # the firmware version, as a real drone's file says it
        }
        self._config_ids = ("00000000", "00000000", "00000000")
        self._config_requests = 0  # CTRL=4 not yet answered on the control port
        self.config_refused = 0
        self.ftrim_count = 0
        self.nav = _NavdataSession()

        self._fps = cfg.fps
        self._next_frame_t = 0.0
        self._frame_number = 0
        self._encoder = H264Encoder(cfg.fps, cfg.gop) if cfg.video else None
        self._framer = PaveFramer(clock_offset_ms=cfg.clock_offset_ms)
        self._dropper = FrameDropper(cfg.drop_rate, cfg.seed)
        self._delay_line: collections.deque[VideoFrame] = collections.deque()
        self._delay_lock = threading.Lock()
        self._render_queue: queue.Queue = queue.Queue(maxsize=1)
        # rendered pictures waiting for the encoder: one, so that frame N+1 renders (in the renderer
        # process) while frame N encodes here
        self._encode_queue: queue.Queue = queue.Queue(maxsize=1)
        self._video_clients: list[_VideoClient] = []
        self._clients_lock = threading.Lock()
        self.sent_frames: collections.deque[SentFrame] = collections.deque(maxlen=10000)
        self.frames_rendered = 0
        self.frames_skipped = 0
        self.stage_seconds = {"render": 0.0, "gl_draw": 0.0, "gl_readback": 0.0, "encode": 0.0, "pave": 0.0}
        self.failure: str | None = None  # why the simulator stopped itself (a failed render thread)
        self._rate_reported = False

        self._lidar_sock: socket.socket | None = None
        self._next_lidar_t = 0.0
        self.last_lidar_m: float | None = None
        self.lidar_sent = 0

        self._log_file = None
        self._log_writer = None
        self._next_log_t = 0.0

        # Faults the rig injects (docs/hil.md, "The simulated drone's faults"), set from any thread:
        # the ground station must see them exactly as it would see the real drone's.
        self.video_stalled = False          # frames due are lost on the way (Wi-Fi stall): none reaches a client
        self.navdata_lost = False           # navdata packets are lost on the way (the sequence still counts)
        self.lidar_intruder_m: float | None = None   # something in the LIDAR's beam this far from it (a hand)
        self.frames_stalled = 0
        self.navdata_withheld = 0

    # --- life cycle ------------------------------------------------------------------------------
    def start(self) -> "SimDrone":
        if self._started:
            return self
        cfg = self.config
        try:
            self._at_sock = self._udp(cfg.at_port, "AT")
            self._nav_sock = self._udp(cfg.navdata_port, "navdata")
            self._video_sock = self._tcp(cfg.video_port, "video")
            self._control_sock = self._tcp(cfg.control_port, "control")
            if cfg.lidar_udp is not None:
                self._lidar_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._sockets.append(self._lidar_sock)
            if cfg.log_path:
                self._open_log(cfg.log_path)
            if cfg.video:
                # After binding (the ports are ours), before serving: no EGL is one clear error now
                # (GLUnavailableError, an OSError), not a silent camera, and the textures are built
                # before the first capture.
                self.scene.warm_up()
        except BaseException:
            self._close_sockets()
            raise
        self._started = True
        self._spawn(self._accept_loop, "ardrone-accept")
        self._spawn(self._control_loop, "ardrone-control")
        if not cfg.lockstep:
            if self._encoder is not None:
                self._spawn(self._render_loop, "ardrone-render")
                self._spawn(self._encode_loop, "ardrone-encode")
            self._wall0 = time.monotonic()
            self._spawn(self._realtime_loop, "ardrone-sim")
        if cfg.lockstep:
            self._event("start", address=cfg.address, scene=self.scene.name)
        else:
            # The clock's origin, so that another process can map PaVE timestamps onto its own
            # time.monotonic (CLOCK_MONOTONIC is one clock for every process of the machine).
            self._event("start", address=cfg.address, scene=self.scene.name,
                        monotonic0=round(self._wall0, 6), speed=cfg.speed, clock_offset_ms=cfg.clock_offset_ms)
        return self

    def stop(self) -> None:
        """Close every socket and join every thread; safe to call twice."""
        if not self._started:
            self._close_sockets()
            return
        self._started = False
        self._stop.set()
        try:
            self._render_queue.put_nowait(None)
        except queue.Full:
            pass
        for th in self._threads:
            if th is not threading.current_thread():
                th.join(timeout=5.0)
        with self._clients_lock:
            clients = list(self._video_clients)
        for c in clients:
            c.close()
            c.thread.join(timeout=5.0)
        self._close_sockets()
        if self._encoder is not None:
            self._encoder.close()
        if self._log_file is not None:
            with self._lock:
                self._log_file.close()
                self._log_file = self._log_writer = None
        self._event("stop")

    def __enter__(self) -> "SimDrone":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until :meth:`stop` (from another thread or a signal); True when stopped."""
        return self._stop.wait(timeout)

    # --- lockstep --------------------------------------------------------------------------------
    def advance(self, seconds: float) -> None:
        """Run ``seconds`` of simulated time now (lockstep mode only)."""
        if not self.config.lockstep:
            raise RuntimeError("advance() is for lockstep mode; this simulator runs in real time")
        if not self._started:
            raise RuntimeError("start() the simulator first")
        for _ in range(max(0, int(round(seconds / self.dt)))):
            self._poll(self.t)
            self._step()

    def monotonic_of(self, sim_t: float) -> float:
        """The ``time.monotonic()`` at which the simulated time was ``sim_t`` (real-time mode only).

        PaVE timestamps are ``sim_t`` in ms (plus ``clock_offset_ms``): tests use this to know when a
        frame was really captured, on the laptop's clock.
        """
        if self.config.lockstep or not hasattr(self, "_wall0"):
            raise RuntimeError("monotonic_of() needs a started real-time simulator")
        return self._wall0 + sim_t / self.config.speed

    def pave_to_monotonic(self, timestamp_ms: int) -> float:
        """The ``time.monotonic()`` at which the frame stamped ``timestamp_ms`` was captured.

        The true capture time of a received frame (real-time mode only): PaVE timestamps are the
        simulated time of the capture in ms, plus ``clock_offset_ms``. The ground truth against which
        a client's frame selection is measured.
        """
        # The header's field is a uint32 that wraps (49.7 days); simulated time never gets that far.
        return self.monotonic_of(((timestamp_ms - self.config.clock_offset_ms) & 0xFFFFFFFF) / 1000.0)

    def wait_video_clients(self, count: int = 1, timeout: float = 5.0) -> bool:
        """Wait (wall time) until ``count`` video clients are connected; for tests in lockstep."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._clients_lock:
                if len(self._video_clients) >= count:
                    return True
            time.sleep(0.01)
        return False

    # --- faults -----------------------------------------------------------------------------------
    def stall_video(self, on: bool = True) -> None:
        """Lose every video frame due from now until ``stall_video(False)`` (the stream stays open, silent)."""
        with self._lock:
            self.video_stalled = bool(on)
            self._event("fault", what="video_stall", on=bool(on))

    def drop_video_clients(self) -> int:
        """Close every video connection (the drone's video server restarting): clients must reconnect.
        Returns how many were closed."""
        with self._clients_lock:
            clients = list(self._video_clients)
        for c in clients:
            c.close()
        self._event("fault", what="video_reconnect", closed=len(clients))
        return len(clients)

    def lose_navdata(self, on: bool = True) -> None:
        """Lose every navdata packet from now until ``lose_navdata(False)``; AT commands still arrive."""
        with self._lock:
            self.navdata_lost = bool(on)
            self._event("fault", what="navdata_loss", on=bool(on))

    def set_battery(self, pct: float) -> None:
        """The battery reads ``pct`` % from now on (a tired pack sags under load); it drains on from there."""
        if isinstance(pct, bool) or not isinstance(pct, (int, float)) or not 0.0 <= pct <= 100.0:
            raise ValueError(f"pct: expected a battery level in [0, 100] %, got {pct!r}")
        with self._lock:
            self.model.state.battery_pct = float(pct)
            self._event("fault", what="battery", pct=float(pct))

    def intrude_lidar(self, distance_m: float | None) -> None:
        """Something enters the LIDAR's beam ``distance_m`` from it (None: it leaves): the LIDAR reads the
        nearer of it and the world. Only the LIDAR sees it (no collision): a hand, a person passing."""
        if distance_m is not None and (isinstance(distance_m, bool) or not isinstance(distance_m, (int, float))
                                       or not 0.05 <= distance_m <= 40.0):
            raise ValueError(f"distance_m: expected None or a distance in [0.05, 40] m, got {distance_m!r}")
        with self._lock:
            self.lidar_intruder_m = None if distance_m is None else float(distance_m)
            self._event("fault", what="lidar_intruder", distance_m=self.lidar_intruder_m)

    # --- read-outs --------------------------------------------------------------------------------
    @property
    def render_seconds(self) -> float:
        """Render + encode + PaVE seconds of every frame (each stage is written by one thread only)."""
        stages = self.stage_seconds
        return stages["render"] + stages["encode"] + stages["pave"]

    @property
    def state(self) -> DroneState:
        with self._lock:
            return copy.copy(self.model.state)

    def ardrone_state(self) -> int:
        """The 32-bit state word navdata carries now."""
        with self._lock:
            return self._state_word()

    def stats(self) -> dict:
        with self._lock, self._clients_lock:
            return {
                "time_s": self.t, "at": self.at.stats.as_dict(), "config_refused": self.config_refused,
                "navdata_sequence": self.nav.sequence, "navdata_mode": self.nav.mode,
                "frames_rendered": self.frames_rendered, "frames_skipped": self.frames_skipped,
                "frames_dropped": self._dropper.dropped, "frames_sent": len(self.sent_frames),
                "render_ms_mean": 1000.0 * self.render_seconds / max(1, self.frames_rendered),
                "stage_ms_mean": {k: round(1000.0 * v / max(1, self.frames_rendered), 2)
                                  for k, v in self.stage_seconds.items()},
                "failure": self.failure, "frames_stalled": self.frames_stalled,
                "navdata_withheld": self.navdata_withheld,
                "video_clients": len(self._video_clients), "lidar_sent": self.lidar_sent,
            }

    # --- the loop ---------------------------------------------------------------------------------
    def _realtime_loop(self) -> None:
        speed = self.config.speed
        while not self._stop.is_set():
            target = (time.monotonic() - self._wall0) * speed
            # Stamp what arrived with the time it is now, then catch up: a stalled loop never makes
            # a client's commands look older than they are (no false COM watchdog).
            self._poll(max(target, self.t))
            while self.t + self.dt <= target and not self._stop.is_set():
                self._step()
            wake = self._wall0 + (self.t + self.dt) / speed
            self._stop.wait(max(0.0, wake - time.monotonic()))

    def _step(self) -> None:
        with self._lock:
            airborne_before = self.model.state.airborne
            self.model.step(self.dt)
            self._step_count += 1
            self.t = t = self._step_count * self.dt
            if self._commands_fresh and t - self.last_at_t > WATCHDOG_S + 1e-9:
                # The bit stays up until AT*COMWDG (the real drone's capture with node-ar-drone, which
                # never sends one, has it set); the hover happens at every silence.
                self._commands_fresh = False
                self.model.hover()
                if not self.watchdog:
                    self.watchdog = True
                    self._event("com_watchdog")
            if not self.com_lost and t - max(self.last_traffic_t, self.last_at_t) > COM_LOST_S + 1e-9 \
                    and (self.nav.clients or self.last_at_t > -math.inf):
                self.com_lost = True
                self.at.reset_sequence()
                self.nav.clients.clear()
                self.model.hover()
                self._event("com_lost")
            s = self.model.state
            if s.airborne and not s.emergency:
                hit = self.scene.collision(s)
                if hit is not None:
                    self.model.cut_motors()
                    self.emergency_cause = "collision"
                    self._event("collision", what=hit.what, x=round(hit.x, 3), y=round(hit.y, 3), z=round(hit.z, 3),
                                speed=round(math.hypot(s.vx, s.vy), 3))
            if airborne_before and not s.airborne and not s.emergency:
                self._event("landed", x=round(s.x, 3), y=round(s.y, 3))
            if self.t + 1e-9 >= self.nav.next_t:
                self._send_navdata()
            snapshot = copy.copy(s)
        if self._lidar_sock is not None and self.t + 1e-9 >= self._next_lidar_t:
            self._next_lidar_t += 1.0 / self.config.lidar_rate_hz
            self._send_lidar(snapshot)
        if self._encoder is not None and self.t + 1e-9 >= self._next_frame_t:
            self._next_frame_t += 1.0 / self._fps
            self._capture(snapshot)
            if not self._rate_reported and self.t >= 5.0:
                self._rate_reported = True
                rendered = self.frames_rendered / self.t
                if rendered < 0.95 * self._fps:
                    self._event("video_rate", requested_fps=self._fps, rendered_fps=round(rendered, 1),
                                render_ms=round(1000.0 * self.render_seconds / max(1, self.frames_rendered), 1),
                                note="the renderer cannot keep up in real time: captures are skipped")
        self._release_frames()
        if self._log_writer is not None and self.t + 1e-9 >= self._next_log_t:
            self._next_log_t += 1.0 / self.config.log_rate_hz
            with self._lock:
                self._log_pose(snapshot)

    # --- input ------------------------------------------------------------------------------------
    def _poll(self, stamp: float) -> None:
        while True:
            try:
                data, peer = self._nav_sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                return
            with self._lock:
                if not self.nav.clients and peer not in self.nav.clients:
                    self.nav.next_t = max(self.nav.next_t, stamp)
                self.nav.clients[peer] = stamp
                self.last_traffic_t = stamp
                self.com_lost = False
        while True:
            try:
                data = self._at_sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                return
            with self._lock:
                for cmd in self.at.feed(data):
                    self._apply(cmd)
                self.last_at_t = self.last_traffic_t = stamp
                self._commands_fresh = True
                self.com_lost = False

    def _apply(self, cmd: AtCommand) -> None:
        m = self.model
        if cmd.name == "REF":
            bits = cmd.args[0]
            emergency = bool(bits & REF_EMERGENCY)
            if emergency and not self._ref_emergency_held:
                # The emergency bit toggles on its rising edge: clients repeat the command every 30 ms.
                if m.state.emergency:
                    if m.reset_emergency():
                        self.emergency_cause = None
                        self._event("emergency_reset")
                else:
                    m.cut_motors()
                    self.emergency_cause = "user"
                    self._event("emergency", cause="user")
            self._ref_emergency_held = emergency
            if not emergency:
                if bits & REF_TAKEOFF:
                    if m.takeoff():
                        self._event("takeoff")
                elif m.land():
                    self._event("landing")
        elif cmd.name in ("PCMD", "PCMD_MAG"):
            flag, roll, pitch, gaz, yaw = cmd.args[:5]
            if flag & 1:
                m.command = Command(True, _finite(roll), _finite(pitch), _finite(gaz), _finite(yaw))
            else:
                m.hover()
        elif cmd.name == "FTRIM":
            if m.state.flight == FlightState.LANDED:
                self.ftrim_count += 1
        elif cmd.name == "CONFIG_IDS":
            self._config_ids = tuple(cmd.args)
        elif cmd.name == "CONFIG":
            self._configure(*cmd.args)
        elif cmd.name == "CTRL":
            mode = cmd.args[0]
            if mode == CTRL_ACK:
                self.nav.ack = False
            elif mode == CTRL_CFG_GET:
                self.nav.ack = True
                self._config_requests += 1
        elif cmd.name == "COMWDG":
            self.watchdog = False

    def _configure(self, key: str, value: str) -> None:
        current = (self.config_values["custom:session_id"], self.config_values["custom:profile_id"],
                   self.config_values["custom:application_id"])
        ids_keys = ("custom:session_id", "custom:profile_id", "custom:application_id")
        if key not in ids_keys and self._config_ids != current:
            # Multi-configuration (SDK 2.0): a CONFIG whose CONFIG_IDS name another session is refused.
            self.config_refused += 1
            return
        self.config_values[key] = value
        lim = self.model.limits
        try:
            if key == "general:navdata_demo":
                self.nav.mode = "demo" if value.upper() == "TRUE" else "full"
            elif key == "general:navdata_options":
                self.nav.options_mask = int(value) | (1 << nd.TAG_DEMO)
            elif key == "video:codec_fps":
                self._fps = max(1, min(60, int(value)))
            elif key == "control:euler_angle_max":
                lim.euler_angle_max_rad = min(max(float(value), 0.0), math.radians(30))
            elif key == "control:control_vz_max":
                lim.control_vz_max_mm_s = min(max(float(value), 0.0), 2000.0)
            elif key == "control:control_yaw":
                lim.control_yaw_rad_s = min(max(float(value), 0.0), math.radians(350))
            elif key == "control:altitude_max":
                lim.altitude_max_mm = min(max(float(value), 500.0), 100000.0)
            elif key == "control:altitude_min":
                lim.altitude_min_mm = min(max(float(value), 50.0), 1000.0)
        except ValueError:
            pass  # the real drone keeps its value when the new one does not parse
        self.nav.ack = True

    # --- output: navdata ----------------------------------------------------------------------------
    def _state_word(self) -> int:
        s = self.model.state
        w = nd.State.ALWAYS | nd.State.ALTITUDE | nd.State.CAMERA
        if s.airborne and not s.emergency:
            w |= nd.State.FLY
        if self.nav.mode == "bootstrap":
            w |= nd.State.NAVDATA_BOOTSTRAP
        elif self.nav.mode == "demo":
            w |= nd.State.NAVDATA_DEMO
        if self.nav.ack:
            w |= nd.State.COMMAND_ACK
        if self.watchdog:
            w |= nd.State.COM_WATCHDOG
        if self.com_lost:
            w |= nd.State.COM_LOST
        if s.battery_pct < 20.0:
            w |= nd.State.VBAT_LOW
        if s.emergency:
            w |= nd.State.EMERGENCY
            if self.emergency_cause == "user":
                w |= nd.State.USER_EMERGENCY
            elif self.emergency_cause == "collision":
                w |= nd.State.CUTOUT
        return w

    def _demo_data(self) -> nd.DemoData:
        s = self.model.state
        fwd, left, up = s.body_velocity()
        # navdata uses the drone's body frame (x front, y right, z down), psi clockwise.
        return nd.DemoData(
            ctrl_state=int(s.flight) << 16, battery_pct=int(s.battery_pct),
            theta_mdeg=s.pitch_deg * 1000.0, phi_mdeg=s.roll_deg * 1000.0, psi_mdeg=-s.yaw_deg * 1000.0,
            altitude_mm=int(round(s.z * 1000.0)), vx_mm_s=fwd * 1000.0, vy_mm_s=-left * 1000.0,
            vz_mm_s=-up * 1000.0, num_frames=self._frame_number,
        )

    def _send_navdata(self) -> None:
        nav = self.nav
        rate = FULL_RATE_HZ if nav.mode == "full" else DEMO_RATE_HZ
        nav.next_t += 1.0 / rate
        if nav.next_t < self.t:
            nav.next_t = self.t + 1.0 / rate
        if not nav.clients:
            return
        if nav.mode == "bootstrap":
            options = []
        elif nav.mode == "demo":
            demo = self._demo_data()
            options = [o for o, (tag, _) in zip(nd.full_options(demo, self.t), nd.FULL_OPTIONS)
                       if tag == nd.TAG_DEMO or nav.options_mask & (1 << tag)]
        else:
            options = nd.full_options(self._demo_data(), self.t)
        packet = nd.build_packet(self._state_word(), nav.sequence, options)
        nav.sequence += 1
        if self.navdata_lost:
            self.navdata_withheld += 1
            return
        for peer in list(nav.clients):
            try:
                self._nav_sock.sendto(packet, peer)
            except OSError:
                nav.clients.pop(peer, None)

    # --- output: LIDAR ----------------------------------------------------------------------------------
    def _send_lidar(self, s: DroneState) -> None:
        d = self.scene.lidar_m(s)
        self.last_lidar_m = d   # the world's distance (the pose log's truth), intruder or not
        intruder = self.lidar_intruder_m
        if intruder is not None:
            d = min(d, intruder)
        try:
            self._lidar_sock.sendto(f"{d * 100.0:.1f}".encode(), ("127.0.0.1", self.config.lidar_udp))
            self.lidar_sent += 1
        except OSError:
            pass  # nobody listening yet: the Nano simulator may start later

    # --- output: video -------------------------------------------------------------------------------
    def _capture(self, s: DroneState) -> None:
        job = (self.t, s)
        if self.config.lockstep:
            try:
                self._render(job)
            except Exception as exc:  # noqa: BLE001 - recorded, then raised to the caller of advance()
                self.failure = f"render: {type(exc).__name__}: {exc}"
                self._event("failed", reason=self.failure)
                raise
            return
        try:
            self._render_queue.put_nowait(job)
        except queue.Full:
            self.frames_skipped += 1

    def _render_loop(self) -> None:
        """Real time: pictures of the captures, handed to the encoder thread."""
        try:
            while not self._stop.is_set():
                job = self._render_queue.get()
                if job is None:
                    break
                try:
                    picture = (job[0], self._picture(job[1]))
                except Exception as exc:  # noqa: BLE001 - any failure must stop the drone, with its reason
                    self._fail(f"render thread: {type(exc).__name__}: {exc}")
                    return
                while not self._stop.is_set():
                    try:
                        self._encode_queue.put(picture, timeout=0.1)
                        break
                    except queue.Full:
                        continue
        finally:
            try:
                self._encode_queue.put_nowait(None)
            except queue.Full:
                pass  # the encoder sees the stop flag within 0.1 s anyway

    def _encode_loop(self) -> None:
        while not self._stop.is_set():
            try:
                picture = self._encode_queue.get(timeout=0.1)
            except queue.Empty:
                continue
            if picture is None:
                break
            try:
                self._encode(*picture)
            except Exception as exc:  # noqa: BLE001 - any failure must stop the drone, with its reason
                self._fail(f"encode thread: {type(exc).__name__}: {exc}")
                return

    def _fail(self, reason: str) -> None:
        # A drone that silently serves no video looks like a Wi-Fi fault to the ground station:
        # stop everything, and say why.
        self.failure = reason
        self._event("failed", reason=self.failure)
        self.stop()  # joins every thread but the calling one

    def _render(self, job) -> None:
        """Lockstep: render and encode one capture inline."""
        capture_t, s = job
        self._encode(capture_t, self._picture(s))

    def _picture(self, s: DroneState):
        from hilrig.world.glrender import renderer

        t0 = time.perf_counter()
        image = self.scene.image(s)
        elapsed = time.perf_counter() - t0
        stages = self.stage_seconds
        stages["render"] += elapsed
        if getattr(self.scene, "renderer", "gl") == "gl":
            gl_times = renderer().last_timings
            stages["gl_draw"] += gl_times.get("draw", 0.0)
            stages["gl_readback"] += gl_times.get("readback", 0.0)
        return image

    def _encode(self, capture_t: float, image) -> None:
        t1 = time.perf_counter()
        encoded = self._encoder.encode(image)
        t2 = time.perf_counter()
        number = self._frame_number
        self._frame_number += 1
        data = self._framer.frame(encoded, number, capture_t)
        t3 = time.perf_counter()
        stages = self.stage_seconds
        stages["encode"] += t2 - t1
        stages["pave"] += t3 - t2
        self.frames_rendered += 1
        if not self._dropper.keep(encoded.frame_type):
            return
        frame = VideoFrame(number, capture_t, capture_t + self.config.latency_ms / 1000.0, data, encoded.frame_type)
        with self._delay_lock:
            self._delay_line.append(frame)

    def _release_frames(self) -> None:
        due = []
        with self._delay_lock:
            while self._delay_line and self._delay_line[0].release_t <= self.t + 1e-9:
                due.append(self._delay_line.popleft())
        if not due:
            return
        if self.video_stalled:
            self.frames_stalled += len(due)
            return
        with self._clients_lock:
            clients = list(self._video_clients)
        for f in due:
            for c in clients:
                c.offer(f.data)
            self.sent_frames.append(SentFrame(f.frame_number, f.frame_type, f.capture_t, f.release_t, self.t,
                                              len(f.data)))

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                sock, peer = self._video_sock.accept()
            except socket.timeout:
                continue
            except OSError:
                break
            sock.settimeout(5.0)
            client = _VideoClient(sock, peer, self._forget_client)
            with self._clients_lock:
                self._video_clients.append(client)
            client.thread.start()
            self._event("video_client", peer=f"{peer[0]}:{peer[1]}")

    def _control_loop(self) -> None:
        """5559/tcp: the drone writes its configuration, ``key = value`` lines, after each ``CTRL=4``."""
        clients: list[socket.socket] = []
        try:
            while not self._stop.is_set():
                try:
                    sock, _ = self._control_sock.accept()
                    sock.settimeout(2.0)
                    clients.append(sock)
                except socket.timeout:
                    pass
                except OSError:
                    break
                if not clients:
                    continue  # a request waits for a reader, as the drone's file waits on its socket
                with self._lock:
                    pending, self._config_requests = self._config_requests, 0
                    text = "".join(f"{k} = {v}\n" for k, v in sorted(self.config_values.items())) if pending else ""
                if text:
                    for sock in list(clients):
                        try:
                            sock.sendall(text.encode())
                        except OSError:
                            clients.remove(sock)
                            sock.close()
        finally:
            for sock in clients:
                sock.close()

    def _forget_client(self, client: _VideoClient) -> None:
        with self._clients_lock:
            if client in self._video_clients:
                self._video_clients.remove(client)

    # --- log and events ---------------------------------------------------------------------------
    LOG_FIELDS = ("t", "x", "y", "z", "yaw_deg", "pitch_deg", "roll_deg", "vx", "vy", "vz", "state",
                  "emergency", "battery_pct", "lidar_m", "event")

    def _open_log(self, path: str) -> None:
        try:
            self._log_file = open(path, "w", newline="")
        except OSError as exc:
            raise ValueError(f"log: cannot write {path!r}: {exc.strerror}") from None
        if path.endswith(".csv"):
            self._log_writer = csv.DictWriter(self._log_file, self.LOG_FIELDS)
            self._log_writer.writeheader()
        else:
            self._log_writer = _JsonlWriter(self._log_file)

    def _log_pose(self, s: DroneState) -> None:
        row = {"t": round(self.t, 4), "x": round(s.x, 4), "y": round(s.y, 4), "z": round(s.z, 4),
               "yaw_deg": round(s.yaw_deg, 3), "pitch_deg": round(s.pitch_deg, 3), "roll_deg": round(s.roll_deg, 3),
               "vx": round(s.vx, 4), "vy": round(s.vy, 4), "vz": round(s.vz, 4), "state": s.flight.name.lower(),
               "emergency": int(s.emergency), "battery_pct": round(s.battery_pct, 2),
               "lidar_m": None if self.last_lidar_m is None else round(self.last_lidar_m, 4), "event": ""}
        self._log_writer.writerow(row)

    def _event(self, kind: str, **info) -> None:
        with self._lock:  # the accept thread reports too; keep log rows whole
            self._record_event(kind, info)

    def _record_event(self, kind: str, info: dict) -> None:
        event = {"t": round(self.t, 4), "event": kind, **info}
        self.events.append(event)
        if self._log_writer is not None and kind not in ("start", "stop"):
            s = self.model.state
            self._log_writer.writerow({"t": event["t"], "x": round(s.x, 4), "y": round(s.y, 4), "z": round(s.z, 4),
                                       "state": s.flight.name.lower(), "emergency": int(s.emergency),
                                       "event": kind + ("" if not info else " " + json.dumps(info, sort_keys=True))})
        if self._on_event is not None:
            self._on_event(event)

    # --- plumbing ---------------------------------------------------------------------------------
    def _udp(self, port: int, what: str) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sockets.append(sock)
        try:
            sock.bind((self.config.address, port))
        except OSError as exc:
            raise DroneError(f"cannot listen on {self.config.address}:{port}/udp ({what}): {exc.strerror}") from None
        sock.setblocking(False)
        return sock

    def _tcp(self, port: int, what: str) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sockets.append(sock)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.config.address, port))
        except OSError as exc:
            raise DroneError(f"cannot listen on {self.config.address}:{port}/tcp ({what}): {exc.strerror}") from None
        sock.listen(4)
        sock.settimeout(0.1)
        return sock

    def _spawn(self, target, name: str) -> None:
        th = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(th)
        th.start()

    def _close_sockets(self) -> None:
        for sock in self._sockets:
            try:
                sock.close()
            except OSError:
                pass
        self._sockets.clear()


class _JsonlWriter:
    def __init__(self, f):
        self._f = f

    def writerow(self, row: dict) -> None:
        self._f.write(json.dumps({k: v for k, v in row.items() if v not in ("", None)}) + "\n")


def _finite(v: float) -> float:
    return v if math.isfinite(v) else 0.0
