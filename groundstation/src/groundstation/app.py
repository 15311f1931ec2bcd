"""The composition root: the one place that wires link, drone, vision, mission runner and flight log.

::

    flight = build_flight(FlightConfig(mission=MissionConfig(), out_dir="flights/f1"),
                          Devices(port="/dev/ttyUSB0", drone_address="192.168.1.1"), FlightClock())
    with flight.open():                 # the link, then the drone and its first video frame
        finished = flight.run(max_seconds=300)

``groundstation fly`` calls it with the real devices; the test rig (``hilrig``) calls the same
function with its simulated Nano's pty and its simulated drone's address, and a clock of its own
(a slowed simulation runs at a ``rate`` under 1). Nothing here knows which it is given.

``build_flight`` checks everything it can before touching a device or the disk: a bad value is a
``ValueError`` naming it, a folder that already holds a flight a ``GroundStationError``.
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib

from . import signing
from .checks import check_positive
from .clock import FlightClock
from .drone import ARDrone
from .drone.client import DEFAULT_ADDRESS, DEFAULT_VIDEO_LATENCY_S, check_address
from .errors import GroundStationError
from .link import Link
from .mission.config import MissionConfig
from .mission.flightlog import check_new_flight_folder
from .mission.runner import CONTROL_HZ, Runner
from .protocol import BAUD_DEFAULT
from .vision import Analyzer

log = logging.getLogger(__name__)


@dataclasses.dataclass
class Devices:
    """Where the devices are.

    Attributes
    ----------
    port : str or serial-like object
        The XBee's serial port: a path (``/dev/ttyUSB0``, a pty), a pyserial URL, or an open port object.
    baudrate : int
        The XBee's rate (57600).
    drone_address : str
        The drone's IPv4 address.
    drone_ports : dict
        ``{"at_port": 5556, "navdata_port": 5554, "video_port": 5555}``, any subset.
    video_latency_s : float
        The video's shortest capture-to-arrival delay, laptop seconds (docs/drone.md).
    connect_timeout_s, first_frame_timeout_s : float
        Laptop seconds to wait for the drone's navdata, then for its first video frame.
    on_link_open : callable, optional
        Called once the link is open, before the drone is contacted (the rig lets its paused Nano
        run there, so that the link sees its BOOT and CONFIG).
    truth : callable, optional
        ``truth() -> {"x": .., "y": ..}``: the true pose of a simulated drone, logged.
    world : dict, optional
        What the trajectory picture draws besides the flight (a simulation's boxes, start, goal).
    key_file : path, optional
        The link key the commands are signed with (default: ``groundstation.signing.default_key_path``).
    """

    port: object
    baudrate: int = BAUD_DEFAULT
    drone_address: str = DEFAULT_ADDRESS
    drone_ports: dict = dataclasses.field(default_factory=dict)
    video_latency_s: float = DEFAULT_VIDEO_LATENCY_S
    connect_timeout_s: float = 3.0
    first_frame_timeout_s: float = 3.0
    on_link_open: object = None
    truth: object = None
    world: dict | None = None
    key_file: object = None


@dataclasses.dataclass
class FlightConfig:
    """What to fly and where to write it.

    Attributes
    ----------
    mission : MissionConfig
    out_dir : path
        The flight folder (must not hold a flight yet).
    vision : dict
        ``groundstation.vision.Analyzer`` options (``{"detector": "sift"}``).
    header : dict
        Extra fields for the log's header (where the flight ran).
    on_log : callable, optional
        ``on_log(t, LogEvent)``: progress for a console.
    control_hz : float
        The runner's control rate.
    """

    mission: MissionConfig = dataclasses.field(default_factory=MissionConfig)
    out_dir: object = "flight"
    vision: dict = dataclasses.field(default_factory=dict)
    header: dict = dataclasses.field(default_factory=dict)
    on_log: object = None
    control_hz: float = CONTROL_HZ


def check_flight_config(config: FlightConfig) -> pathlib.Path:
    """Checks ``config`` without touching a device; returns the flight folder.

    ``ValueError`` naming a bad value (the mission's numbers, a vision option, the control rate);
    ``GroundStationError`` when the folder already holds a flight or is a file. Nothing is created.
    """
    if not isinstance(config, FlightConfig):
        raise ValueError(f"config: expected a FlightConfig, got {type(config).__name__}")
    if not isinstance(config.mission, MissionConfig):
        raise ValueError(f"config.mission: expected a MissionConfig, got {type(config.mission).__name__}")
    config.mission.validate()
    if not isinstance(config.vision, dict):
        raise ValueError(f"config.vision: expected a dict of Analyzer options, got {config.vision!r}")
    check_positive(config.control_hz, "config.control_hz")
    Analyzer(**config.vision)   # a bad detector or option: ValueError, before anything connects
    return check_new_flight_folder(config.out_dir)


def _check_devices(devices: Devices) -> None:
    if not isinstance(devices, Devices):
        raise ValueError(f"devices: expected Devices, got {type(devices).__name__}")
    check_address(devices.drone_address, "devices.drone_address")
    for name in ("connect_timeout_s", "first_frame_timeout_s"):
        check_positive(getattr(devices, name), f"devices.{name}")
    if not 0.0 <= float(devices.video_latency_s) < 10.0:
        raise ValueError(f"devices.video_latency_s: {devices.video_latency_s!r} s is outside [0, 10)")
    unknown = set(devices.drone_ports) - {"at_port", "navdata_port", "video_port"}
    if unknown:
        raise ValueError(f"devices.drone_ports: unknown {', '.join(sorted(unknown))} "
                         "(at_port, navdata_port, video_port)")
    if devices.on_link_open is not None and not callable(devices.on_link_open):
        raise ValueError(f"devices.on_link_open: {devices.on_link_open!r} is not callable")


class Flight:
    """The parts of one flight, wired; made by :func:`build_flight`.

    ``open()`` warms the vision up (seconds of one-time start-up on a loaded machine, better
    spent before anything connects than on frame 1 in flight), opens the link (``LinkError``
    when the port is missing), calls ``devices.on_link_open``, connects the drone and waits for
    its first frame (a warning on stderr when none comes: the preflight waits for it); use it as
    a context manager, which
    lands the drone if it was told to take off and closes everything. ``runner`` is built on
    first use (it creates the flight folder); ``run`` flies.
    """

    def __init__(self, config: FlightConfig, devices: Devices, clock, link: Link, drone: ARDrone,
                 analyzer: Analyzer, folder: pathlib.Path):
        self.config, self.devices, self.clock = config, devices, clock
        self.link, self.drone, self.analyzer = link, drone, analyzer
        self.folder = folder
        self._runner: Runner | None = None
        self._opened = False

    def open(self) -> "Flight":
        if self._opened:
            return self
        warm_up = getattr(self.analyzer, "warm_up", None)
        if warm_up is not None:
            warm_up()
        self.link.open()
        self._opened = True
        try:
            if self.devices.on_link_open is not None:
                self.devices.on_link_open()
            self.drone.connect()
            try:
                self.drone.wait_frame(timeout=self.devices.first_frame_timeout_s)
            except GroundStationError as exc:
                log.warning("%s (the preflight will wait for it)", exc)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        try:
            self.drone.__exit__(None, None, None)   # lands first if it was told to take off
        finally:
            self.link.close()
            self._opened = False

    def __enter__(self) -> "Flight":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def runner(self) -> Runner:
        if self._runner is None:
            c, d = self.config, self.devices
            self._runner = Runner(self.link, self.drone, self.analyzer, self.folder, config=c.mission,
                                  clock=self.clock, truth=d.truth, world=d.world, on_log=c.on_log,
                                  header=c.header, rate_hz=c.control_hz, vision_options=c.vision)
        return self._runner

    def run(self, *, max_seconds: float | None = None):
        """Flies the mission until it finishes; returns its ``Finished``."""
        if max_seconds is not None:
            check_positive(max_seconds, "max_seconds")
        if not self._opened:
            raise GroundStationError("the flight is not open: call open() first (or use 'with flight.open()')")
        return self.runner.run(max_seconds=max_seconds)


def build_flight(config: FlightConfig, devices: Devices, clock=None) -> Flight:
    """Wires one flight: the link on ``devices.port``, the drone at ``devices.drone_address``, a
    fresh analyzer, and (on first use) the runner and its flight log, all on ``clock``.

    Parameters
    ----------
    config : FlightConfig
    devices : Devices
    clock : FlightClock, optional
        The mission clock; its ``rate`` (device seconds per laptop second) is also given to the
        Nano's and the video's clock estimates. Real time by default.

    Returns
    -------
    Flight
        Not yet open: nothing is connected and nothing is written until ``open()`` / ``run()``.
    """
    clock = FlightClock() if clock is None else clock
    for name in ("rate", "start", "now", "to_mission", "local_seconds"):
        if not hasattr(clock, name):
            raise ValueError(f"clock: {clock!r} has no {name} (see groundstation.clock.FlightClock)")
    folder = check_flight_config(config)
    _check_devices(devices)
    # The key first: without one, one line saying to pair, before anything is connected.
    signer = signing.Signer.from_key_file(devices.key_file)
    link = Link(devices.port, devices.baudrate, clock_rate=clock.rate, signer=signer)   # ValueError: a bad port or rate
    drone = ARDrone(devices.drone_address, video_latency=devices.video_latency_s,
                    connect_timeout=devices.connect_timeout_s, clock_rate=clock.rate, **devices.drone_ports)
    analyzer = Analyzer(**config.vision)
    return Flight(config, devices, clock, link, drone, analyzer, folder)
