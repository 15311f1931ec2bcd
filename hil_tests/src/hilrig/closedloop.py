"""The whole rig for a closed-loop flight: the simulated Nano (the real firmware on simavr) fed live
by the simulated AR.Drone 2.0's LIDAR, both on the same clock, and :func:`fly`, which flies the
ground station's mission in it.

::

    with ClosedLoop("side-1-left-d0", workdir=folder) as rig:
        link = Link(rig.port).open()      # the Nano's UART, as the XBee's serial port
        rig.resume()                      # the Nano was held paused so that its BOOT is not missed
        drone = ARDrone(rig.address, video_latency=rig.latency_s).connect()

- the drone listens on a free 127.0.6.x address (``hilrig.ardrone.testing.free_address``), so that
  several rigs run side by side;
- its ``--lidar-udp`` datagrams go to a free UDP port that simnano reads with ``--live-udp``;
- both run in real time times ``speed`` (< 1 slows the world for a loaded machine); the rig's
  :class:`ScaledClock` then gives the ground station mission seconds at that rate -- time
  scaling is the rig's, the ground station only sees a clock with a ``rate``;
- the drone's pose log (50 Hz, true position and LIDAR distance) goes to ``workdir/sim_drone.jsonl``.

:func:`fly` builds the ground station's flight with ``groundstation.app.build_flight``, the same
function ``groundstation fly`` uses, with the rig's devices and clock plugged in.
"""

from __future__ import annotations

import json
import pathlib
import socket
import tempfile

from groundstation.clock import FlightClock

from .ardrone import SimDrone
from .ardrone.process import SimDroneProcess
from .ardrone.testing import free_address
from .nano import SimNano
from .world import load_scenario

SPEED_RANGE = (0.05, 4.0)   # simulated seconds per wall second the simulators are run at


class ScaledClock(FlightClock):
    """The mission clock of a simulation run at ``speed`` x real time: mission seconds are
    simulated seconds, and the Nano's and the drone's clocks run at that rate too."""

    def __init__(self, speed: float, **kw):
        if not (isinstance(speed, (int, float)) and SPEED_RANGE[0] <= speed <= SPEED_RANGE[1]):
            raise ValueError(f"speed: {speed!r} is outside [{SPEED_RANGE[0]:g}, {SPEED_RANGE[1]:g}]")
        self.rate = float(speed)
        super().__init__(**kw)


def free_udp_port() -> int:
    """A UDP port of 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ClosedLoop:
    """Start/stop simnano and the simulated drone wired together (a context manager).

    Parameters
    ----------
    scenario : str
        A catalogue name or scenario file (``hilrig.world``).
    latency_ms : float
        Video latency of the simulated drone (the paper's 400 ms).
    speed : float
        Simulated seconds per wall second, on both simulators.
    workdir : path, optional
        Where the pty, the Nano's files and the drone's pose log go (a temporary folder otherwise).
    address : str, optional
        The drone's loopback address (a free 127.0.6.x by default).
    nano_options, drone_options : dict
        More ``SimNano`` / ``SimDrone`` options (e.g. ``{"drop": 0.01}``, ``{"drop_rate": 0.01}``).
    drone_process : bool
        Run the simulated drone in a process of its own (``hilrig.ardrone.process``), as a real drone
        shares nothing with the ground station, instead of as threads of this process (the default).
    """

    def __init__(self, scenario: str, *, latency_ms: float = 400.0, speed: float = 1.0, workdir=None,
                 address: str | None = None, seed: int = 1, nano_options=None, drone_options=None,
                 drone_process: bool = False):
        if not (isinstance(speed, (int, float)) and SPEED_RANGE[0] <= speed <= SPEED_RANGE[1]):
            raise ValueError(f"speed: {speed!r} is outside [{SPEED_RANGE[0]:g}, {SPEED_RANGE[1]:g}]")
        if not (isinstance(latency_ms, (int, float)) and 0.0 <= latency_ms < 5000.0):
            raise ValueError(f"latency_ms: {latency_ms!r} is outside [0, 5000) ms")
        self.scenario_name = scenario
        self.scenario = load_scenario(scenario)
        self.latency_ms = float(latency_ms)
        self.speed = float(speed)
        self._tmp = None
        # nothing is created until start(): a refused argument leaves no folder behind
        self.workdir = None if workdir is None else pathlib.Path(workdir)
        self.key_file = None   # the link key the ground station signs with (written at start)
        self.address = address
        self.seed = seed
        self.nano_options = dict(nano_options or {})
        self.drone_options = dict(drone_options or {})
        self.drone_process = bool(drone_process)
        self.nano: SimNano | None = None
        self.drone: SimDrone | None = None
        self.lidar_port = None
        self.drone_log = None if self.workdir is None else self.workdir / "sim_drone.jsonl"

    @property
    def latency_s(self) -> float:
        """The video latency in wall seconds (what ``ARDrone(video_latency=...)`` wants)."""
        return self.latency_ms / 1000.0 / self.speed

    @property
    def port(self) -> str:
        return self.nano.port

    def start(self) -> "ClosedLoop":
        try:
            if self.workdir is None:
                self._tmp = tempfile.TemporaryDirectory(prefix="closedloop-")
                self.workdir = pathlib.Path(self._tmp.name)
            self.workdir.mkdir(parents=True, exist_ok=True)
            self.drone_log = self.workdir / "sim_drone.jsonl"
            self.lidar_port = free_udp_port()
            self.nano = SimNano(fast=False, speed=self.speed, paused=True, live_udp=self.lidar_port,
                                workdir=self.workdir / "nano", seed=self.seed, **self.nano_options).start()
            # the ground station signs with the simulated Nano's key (hilrig.nano.RIG_KEY by default)
            self.key_file = None
            if self.nano.link_key is not None:
                from groundstation.signing import save_key

                self.key_file = save_key(self.nano.link_key, self.workdir / "link.key")
            self.address = self.address or free_address()
            drone_class = SimDroneProcess if self.drone_process else SimDrone
            self.drone = drone_class(address=self.address, scenario=self.scenario_name, latency_ms=self.latency_ms,
                                     lidar_udp=self.lidar_port, speed=self.speed, log_path=str(self.drone_log),
                                     seed=self.seed, **self.drone_options).start()
        except BaseException:
            self.stop()
            raise
        return self

    def resume(self) -> None:
        """Let the Nano run (it starts paused so that a link opened first sees its BOOT)."""
        self.nano.resume()

    def stop(self) -> None:
        if self.drone is not None:
            self.drone.stop()
        if self.nano is not None:
            self.nano.stop()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> "ClosedLoop":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- ground truth ------------------------------------------------------------------------
    def truth(self) -> dict:
        """The drone's true position now (world frame) and the true LIDAR distance."""
        if isinstance(self.drone, SimDroneProcess):
            x, y, z, lidar = self.drone.pose()   # from shared memory: the runner's tick waits for nothing
        else:
            s = self.drone.state
            x, y, z, lidar = s.x, s.y, s.z, self.drone.last_lidar_m
        return {"x": round(x, 4), "y": round(y, 4), "z": round(z, 4),
                "lidar_m": None if lidar is None else round(lidar, 4)}

    def world_for_picture(self) -> dict:
        """Boxes, start and goal for ``groundstation.mission.pictures.trajectory``."""
        sc = self.scenario
        boxes = []
        roles = _roles(sc)
        for i, b in enumerate(sc.world.boxes):
            lo, hi = _footprint(b)
            boxes.append({"lo": lo, "hi": hi, "role": roles.get(i, "box")})
        return {"start": (sc.start.x, sc.start.y), "goal_x": sc.goal, "boxes": boxes}

    def collisions(self) -> list[dict]:
        return [e for e in self.drone.events if e.get("event") == "collision"]

    def pose_log(self) -> list[dict]:
        """The drone's pose rows so far (t, x, y, z, lidar_m, ...)."""
        return read_pose_log(self.drone_log)


def blind_lidar(below_cm: float, seconds: float = 0.5):
    """An ``on_runner`` hook for :func:`fly`: the LIDAR reads invalid (simnano's ``fault invalid``)
    for ``seconds`` of simulated time once the true distance first falls under ``below_cm`` while the
    mission cruises. Just before a threshold, the firmware's TRIGGER then comes late, carrying the
    distance measured when it is sent (docs/flying.md, "A broken approach")."""
    import threading
    import time

    def hook(runner, rig):
        def watch():
            while runner.finished is None:
                d = rig.truth().get("lidar_m")
                if d is not None and d * 100.0 < below_cm and runner.mission.state.value == "CRUISE":
                    rig.nano.fault("invalid", True)
                    time.sleep(seconds / rig.speed)
                    rig.nano.fault("invalid", False)
                    return
                time.sleep(0.01)

        threading.Thread(target=watch, name="blind-lidar", daemon=True).start()

    return hook


def read_pose_log(path) -> list[dict]:
    """Pose rows (t, x, y, z, lidar_m, ...) of a simulated drone's JSONL log; events left out."""
    rows = []
    path = pathlib.Path(path)
    if path.exists():
        with open(path, encoding="utf-8") as f:
            for line in f:
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue  # the last line of a log still being written
                if not row.get("event") and row.get("lidar_m") is not None:
                    rows.append(row)
    return rows


def _roles(sc) -> dict:
    roles = dict(enumerate(sc.roles)) if sc.roles else {}
    roles[sc.frontal] = "frontal"
    if sc.side is not None:
        roles[sc.side] = "side"
    return roles


def _footprint(box):
    """(x, y) lower and upper corners of a box's footprint (axis-aligned bound when yawed)."""
    x0, x1, y0, y1 = box.footprint()
    return (x0, y0), (x1, y1)


# --- one simulated flight, end to end ---------------------------------------------------------------
class FlightResult:
    """What a simulated flight did, checked against the simulator's ground truth.

    Attributes: ``finished`` (the mission's Finished), ``summary`` (summary.json), ``folder``,
    ``checks`` (dict: goal, collisions, side, frames with their true distances, re-arm, landing).
    """

    def __init__(self, finished, summary, folder, checks):
        self.finished, self.summary, self.folder, self.checks = finished, summary, folder, checks

    @property
    def ok(self) -> bool:
        return bool(self.checks.get("ok"))


def fly(scenario: str, out_dir, *, latency_ms: float = 400.0, speed: float = 1.0, config=None, on_log=None,
        max_seconds: float = 240.0, vision_options=None, nano_options=None, drone_options=None,
        on_runner=None, on_ready=None, seed: int = 1, address: str | None = None,
        drone_process: bool = False) -> FlightResult:
    """Fly ``scenario`` in the rig with the ground station's runner; write the flight folder ``out_dir``.

    ``config``: a ``MissionConfig`` (its ``goal_m`` is set from the scenario); ``on_log(t, LogEvent)``
    for progress; ``on_runner(runner, rig)`` is called before the flight starts (tests use it to
    inject faults); ``on_ready()`` once every argument is checked, before anything starts (the
    command line prints its first lines there). ``seed``: both simulators' noise; ``address``: the
    drone's loopback address (a free 127.0.6.x by default). A bad argument is a ``ValueError`` (or
    ``GroundStationError``) before any folder is created; ``GroundStationError`` when the rig or
    the ground station cannot start. ``drone_process``: the simulated drone in a process of its own
    (:class:`ClosedLoop`).
    """
    import dataclasses

    from groundstation.app import Devices, FlightConfig, build_flight, check_flight_config
    from groundstation.checks import check_positive
    from groundstation.mission.config import MissionConfig

    check_positive(max_seconds, "max_seconds")
    clock = ScaledClock(speed)
    rig_dir = pathlib.Path(out_dir) / "rig"
    rig = ClosedLoop(scenario, latency_ms=latency_ms, speed=speed, workdir=rig_dir, seed=seed, address=address,
                     nano_options=nano_options, drone_options=drone_options, drone_process=drone_process)
    sc = rig.scenario
    cfg = dataclasses.replace(config or MissionConfig(), goal_m=round(sc.goal - sc.start.x, 3))
    vision_options = dict(vision_options or {})
    world = rig.world_for_picture()
    flight_config = FlightConfig(mission=cfg, out_dir=out_dir, vision=vision_options, on_log=on_log,
                                 header={"where": "simulation", "scenario": scenario, "latency_ms": latency_ms,
                                         "speed": speed, "world": world})
    out = check_flight_config(flight_config)   # before the rig creates its folder inside it
    if on_ready is not None:
        on_ready()
    from groundstation.vision import Analyzer

    Analyzer.warm_up()   # its seconds of start-up before the simulators start, not while they run
    with rig:
        flight_config.header.update(drone_address=rig.address, nano_port=rig.port)
        flight = build_flight(flight_config, Devices(
            port=rig.port, drone_address=rig.address, video_latency_s=rig.latency_s,
            connect_timeout_s=5.0 / max(speed, 0.2), first_frame_timeout_s=5.0 / speed,
            on_link_open=rig.resume, truth=rig.truth, world=world, key_file=rig.key_file), clock)
        with flight.open():
            runner = flight.runner
            if on_runner is not None:
                on_runner(runner, rig)
            finished = flight.run(max_seconds=max_seconds)
            truth_end = rig.truth()
            collisions = rig.collisions()
    pose_log = rig.pose_log()   # complete once the simulated drone has stopped
    checks = evaluate(sc, runner, truth_end, collisions, pose_log)
    summary = dict(runner.summary)
    summary["simulation"] = checks
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    return FlightResult(finished, summary, out, checks)


def _true_distance_at(rows, t_s):
    if not rows:
        return None
    best = min(rows, key=lambda r: abs(r["t"] - t_s))
    return best["lidar_m"] * 100.0 if abs(best["t"] - t_s) < 0.1 else None


def obstacle_passages(sc, rows) -> list[dict]:
    """How the true path went past each frontal obstacle of ``sc`` (nearest the start first).

    For each: ``passed`` (the drone got beyond its back face), ``side`` ("left", "right", or None
    when it was never beside it), ``side_free`` / ``side_preferred`` against the scenario, and
    ``min_gap_m``, the smallest sideways gap between the drone's centre and the box's side while the
    drone's x overlapped the box (hull included: 0.26 m is touching).

    A box whose preferred side is the shorter way round (``Obstacle.preferred_by``) is judged from
    where the drone met it (:func:`shorter_way_round`); ``preferred_side`` is then that side, or
    None when both ways are as short, and ``preferred_from_line`` the scenario's."""
    out = []
    for o in sc.obstacles:
        x0, x1, y0, y1 = sc.world.boxes[o.index].footprint()
        preferred = o.preferred_side
        extra = {}
        if o.preferred_by == "shorter":
            preferred, met_y = shorter_way_round(rows, x0, y0, y1, default=o.preferred_side)
            extra = {"preferred_from_line": o.preferred_side, "met_at_y_m": met_y}
        beside = [r for r in rows if x0 - 0.26 <= r["x"] <= x1 + 0.26]
        gaps = [max(y0 - r["y"], r["y"] - y1) for r in beside]
        side = None
        if beside:
            mean_y = sum(r["y"] for r in beside) / len(beside)
            side = "left" if mean_y > (y0 + y1) / 2 else "right"
        passed = any(r["x"] > x1 for r in rows)
        out.append({"box": sc.world.boxes[o.index].name, "passed": passed, "side": side,
                    "free_sides": list(o.free_sides), "preferred_side": preferred,
                    "side_free": side in o.free_sides if passed else None,
                    "side_preferred": (preferred in (None, side)) if passed else None,
                    "min_gap_m": round(min(gaps), 3) if gaps else None, **extra})
    return out


# Where the drone meets a box: on coming this close to its front face (the paper's first trigger).
MEET_DISTANCE_M = 1.5
# Two ways round differing by less than this (m) are as short: the drone's odometry drifts by
# centimetres and the vision's sidestep tie (safepath.SIDESTEP_MARGIN_M) is 5 cm.
SHORTER_TIE_M = 0.1


def shorter_way_round(rows, x_front: float, y_right: float, y_left: float, *, default: str | None):
    """The shorter way round a box from where the drone met it, and the drone's y there.

    ``rows``: the true poses (``x``, ``y``, positive left); the box spans ``y_right`` to ``y_left``.
    The meeting point is the first pose within :data:`MEET_DISTANCE_M` of its front face. Returns
    (side or None when the two sidesteps differ by less than :data:`SHORTER_TIE_M`, y); ``default``
    and None when the drone never came that close.

    >>> shorter_way_round([{"x": 4.0, "y": 0.19}], 5.0, -0.2, 0.6, default="right")
    (None, 0.19)
    >>> shorter_way_round([{"x": 4.0, "y": 0.0}], 5.0, -0.2, 0.6, default="right")
    ('right', 0.0)
    """
    met = next((r for r in rows if r["x"] >= x_front - MEET_DISTANCE_M), None)
    if met is None:
        return default, None
    y = float(met["y"])
    left, right = y_left - y, y - y_right
    if abs(left - right) < SHORTER_TIE_M:
        return None, round(y, 3)
    return ("left" if left < right else "right"), round(y, 3)


HULL_HALF_WIDTH_M = 0.26   # the AR.Drone 2.0 with its indoor hull, 0.52 m across


def min_clearance(sc, rows) -> float | None:
    """The smallest gap (m) between the hull (a 0.26 m circle round the drone's true centre) and any
    box's footprint over the airborne rows; 0 or less is a touch. None without airborne rows."""
    best = None
    feet = [b.footprint() for b in sc.world.boxes]
    for r in rows:
        if r.get("z", 0.0) < 0.1:
            continue
        for x0, x1, y0, y1 in feet:
            dx = max(x0 - r["x"], 0.0, r["x"] - x1)
            dy = max(y0 - r["y"], 0.0, r["y"] - y1)
            gap = (dx * dx + dy * dy) ** 0.5 - HULL_HALF_WIDTH_M
            best = gap if best is None else min(best, gap)
    return None if best is None else round(best, 3)


def left_room(sc, rows) -> bool:
    """Whether the hull ever crossed a wall of the room (true positions)."""
    lo, hi = sc.world.room.lo, sc.world.room.hi
    h = HULL_HALF_WIDTH_M
    return any(not (lo[0] + h <= r["x"] <= hi[0] - h and lo[1] + h <= r["y"] <= hi[1] - h) for r in rows)


def evaluate(sc, runner, truth_end, collisions, rows) -> dict:
    """The flight against the simulator's truth: goal, collisions, side, frames, re-arm."""
    m = runner.mission
    frames = []
    for (cycle, index), rec in sorted(runner.frames.items()):
        true_cm = _true_distance_at(rows, rec["timestamp_ms"] / 1000.0)
        frames.append({"cycle": cycle, "index": index, "frame_number": rec["frame_number"],
                       "error_ms": round(rec["error_ms"], 1), "measured_cm": rec["measured_cm"],
                       "true_cm_at_capture": None if true_cm is None else round(true_cm, 1)})
    # the decision flown: the last approach's (an approach retried after bad triggers has none)
    decision = runner.decisions[max(runner.decisions)] if runner.decisions else None
    side = decision.side if decision is not None else None
    records = []
    with open(runner.out / "flight.jsonl", encoding="utf-8") as f:
        for line in f:
            records.append(json.loads(line))
    states = [r["data"]["to"] for r in records if r.get("kind") == "log" and r.get("what") == "state"]
    rearm_ack = any(r.get("kind") == "log" and r.get("what") == "nano_command" and r["data"].get("ok")
                    for r in records) and "REARM" in states and states[states.index("REARM") + 1:][:1] == ["CRUISE"]
    triggers = [r["data"]["index"] for r in records if r.get("kind") == "log" and r.get("what") == "trigger"]
    fx0, frontal_far, fy0, fy1 = sc.frontal_box.footprint()
    # the true path beside the frontal obstacle: the smallest sideways gap between the drone's
    # centre and the obstacle's side while the drone's x overlapped it (None: never beside it)
    beside = [max(fy0 - r["y"], r["y"] - fy1) for r in rows if fx0 - 0.26 <= r["x"] <= frontal_far + 0.26]
    finished = runner.finished
    checks = {
        "scenario": sc.name, "preferred_side": sc.preferred_side, "free_sides": list(sc.free_sides),
        "side": side, "side_free": side in sc.free_sides, "side_preferred": sc.preferred_side in (None, side),
        "confidence": None if decision is None else round(float(decision.confidence), 3),
        "triggers": triggers, "frames": frames, "collisions": collisions, "rearm_ack": bool(rearm_ack),
        "states": states, "final_true_position": truth_end, "past_obstacle": truth_end["x"] > frontal_far,
        "start_x": sc.start.x, "start_y": sc.start.y, "goal_x": sc.goal,
        "min_gap_beside_obstacle_m": round(min(beside), 3) if beside else None,
        "max_true_offset_m": round(max((abs(r["y"] - sc.start.y) for r in rows), default=0.0), 3),
        "landed": m.state.value == "DONE" and truth_end["z"] < 0.05,
        "obstacles": obstacle_passages(sc, rows),
        "min_clearance_m": min_clearance(sc, rows),
        "left_room": left_room(sc, rows),
        "outcome": finished.outcome if finished else "unfinished", "reason": finished.reason if finished else "",
    }
    passages = checks["obstacles"]
    checks["past_obstacle"] = all(p["passed"] for p in passages)
    checks["ok"] = bool(finished and finished.success and not collisions and checks["past_obstacle"]
                        and all(p["side_free"] for p in passages) and checks["landed"])
    return checks
