"""The whole rig for a closed-loop flight: the simulated Nano (the real firmware on simavr) fed live
by the simulated AR.Drone 2.0's LIDAR, both on the same clock.

::

    with ClosedLoop("side-1-left-d0", workdir=folder) as rig:
        link = Link(rig.port, signer=Signer(RIG_KEY)).open()      # the Nano's UART, as the XBee's serial port
        rig.resume()                      # the Nano was held paused so that its BOOT is not missed
        drone = ARDrone(rig.address, video_latency=rig.latency_s).connect()

- the drone listens on a free 127.0.6.x address (``hilrig.ardrone.testing.free_address``), so that
  several rigs run side by side;
- its ``--lidar-udp`` datagrams go to a free UDP port that simnano reads with ``--live-udp``;
- both run in real time times ``speed`` (< 1 slows the world for a loaded machine; the ground
  station then scales its mission clock by the same factor: ``Runner(time_scale=speed)``);
- the drone's pose log (50 Hz, true position and LIDAR distance) goes to ``workdir/sim_drone.jsonl``.
"""

from __future__ import annotations

import json
import pathlib
import socket
import tempfile

from .ardrone import SimDrone
from .ardrone.testing import free_address
from .nano import SimNano
from .world import load_scenario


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
    """

    def __init__(self, scenario: str, *, latency_ms: float = 400.0, speed: float = 1.0, workdir=None,
                 address: str | None = None, seed: int = 1, nano_options=None, drone_options=None):
        if not 0.05 <= speed <= 4.0:
            raise ValueError(f"speed: {speed!r} is outside [0.05, 4]")
        self.scenario_name = scenario
        self.scenario = load_scenario(scenario)
        self.latency_ms = float(latency_ms)
        self.speed = float(speed)
        self._tmp = None
        if workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="closedloop-")
            workdir = self._tmp.name
        self.workdir = pathlib.Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.address = address
        self.seed = seed
        self.nano_options = dict(nano_options or {})
        self.drone_options = dict(drone_options or {})
        self.nano: SimNano | None = None
        self.drone: SimDrone | None = None
        self.lidar_port = None
        self.drone_log = self.workdir / "sim_drone.jsonl"

    @property
    def latency_s(self) -> float:
        """The video latency in wall seconds (what ``ARDrone(video_latency=...)`` wants)."""
        return self.latency_ms / 1000.0 / self.speed

    @property
    def port(self) -> str:
        return self.nano.port

    def start(self) -> "ClosedLoop":
        try:
            self.lidar_port = free_udp_port()
            self.nano = SimNano(fast=False, speed=self.speed, paused=True, live_udp=self.lidar_port,
                                workdir=self.workdir / "nano", seed=self.seed, **self.nano_options).start()
            self.address = self.address or free_address()
            self.drone = SimDrone(address=self.address, scenario=self.scenario_name, latency_ms=self.latency_ms,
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
        s = self.drone.state
        return {"x": round(s.x, 4), "y": round(s.y, 4), "z": round(s.z, 4),
                "lidar_m": None if self.drone.last_lidar_m is None else round(self.drone.last_lidar_m, 4)}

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
        on_runner=None) -> FlightResult:
    """Fly ``scenario`` in the rig with the ground station's runner; write the flight folder ``out_dir``.

    ``config``: a ``MissionConfig`` (its ``goal_m`` is set from the scenario); ``on_log(t, LogEvent)``
    for progress; ``on_runner(runner, rig)`` is called before the flight starts (tests use it to
    inject faults). Raises ``GroundStationError`` when the rig or the ground station cannot start.
    """
    import dataclasses

    from groundstation.drone import ARDrone
    from groundstation.link import Link
    from groundstation.mission.config import MissionConfig
    from groundstation.signing import Signer

    from .nano import RIG_KEY
    from groundstation.mission.runner import Runner
    from groundstation.vision import Analyzer

    from groundstation.mission.flightlog import check_new_flight_folder

    out = check_new_flight_folder(out_dir)
    rig = ClosedLoop(scenario, latency_ms=latency_ms, speed=speed, workdir=out / "rig",
                     nano_options=nano_options, drone_options=drone_options)
    sc = rig.scenario
    cfg = config or MissionConfig()
    cfg = dataclasses.replace(cfg, goal_m=round(sc.goal - sc.start.x, 3)).validate()
    vision_options = dict(vision_options or {})
    with rig:
        link = Link(rig.port, signer=Signer(RIG_KEY)).open()
        try:
            rig.resume()
            drone = ARDrone(rig.address, video_latency=rig.latency_s, connect_timeout=5.0 / max(speed, 0.2))
            drone.connect()
            try:
                drone.wait_frame(timeout=5.0 / speed)
                runner = Runner(link, drone, Analyzer(**vision_options), out, config=cfg, time_scale=speed,
                                truth=rig.truth, world=rig.world_for_picture(), on_log=on_log,
                                vision_options=vision_options,
                                header={"where": "simulation", "scenario": scenario, "latency_ms": latency_ms,
                                        "speed": speed, "drone_address": rig.address, "nano_port": rig.port,
                                        "world": rig.world_for_picture()})
                if on_runner is not None:
                    on_runner(runner, rig)
                finished = runner.run(max_seconds=max_seconds)
                truth_end = rig.truth()
                collisions = rig.collisions()
            finally:
                drone.close()
        finally:
            link.close()
    checks = evaluate(sc, runner, truth_end, collisions, rig.pose_log())
    summary = dict(runner.summary)
    summary["simulation"] = checks
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    return FlightResult(finished, summary, out, checks)


def _true_distance_at(rows, t_s):
    if not rows:
        return None
    best = min(rows, key=lambda r: abs(r["t"] - t_s))
    return best["lidar_m"] * 100.0 if abs(best["t"] - t_s) < 0.1 else None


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
        "outcome": finished.outcome if finished else "unfinished", "reason": finished.reason if finished else "",
    }
    checks["ok"] = bool(finished and finished.success and not collisions and checks["side_free"]
                        and checks["past_obstacle"] and checks["landed"])
    return checks
