"""The closed loop: the runner flying (1) the rig -- the real firmware on simnano fed live by the
simulated AR.Drone 2.0, its H.264 video, the vision -- and (2) a fake world (fake link and drone, real
rendered frames and the real vision) for the failsafes, which are hard to provoke in the rig on cue.
"""

from __future__ import annotations

import json
import math
import threading
import time

import pytest

from groundstation.drone.framesync import FrameSelector
from groundstation.drone.navdata import ControlState, DroneState
from groundstation.link import CommandOutcome, Received
from groundstation.mission import MissionConfig
from groundstation.mission.replay import replay
from groundstation.mission.runner import Runner
from groundstation.protocol import Ack, Config, Distance, DistFlag, Health, Mode, ModeReason, OpMode, Safety, Trigger
from groundstation.vision import Analyzer

SCENARIO = "side-1-left-d0"   # frontal obstacle, side obstacle on its left: only the right is free


def log_records(folder):
    with open(folder / "flight.jsonl", encoding="utf-8") as f:
        return [json.loads(line) for line in f]


# --- (1) the rig --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rig_flight(tmp_path_factory):
    from hilrig.closedloop import fly
    from hilrig.nano import build

    build()
    folder = tmp_path_factory.mktemp("flight")
    # Real time (speed 1.0, the default): the GL camera delivers ~30 fps to the ground station in flight
    # (docs/benchmarks/simdrone.md), so each trigger's frame is within a frame period of its distance.
    return fly(SCENARIO, folder, max_seconds=150.0)


def test_closed_loop_flight_avoids_on_the_free_side_and_reaches_the_goal(rig_flight):
    c = rig_flight.checks
    assert c["triggers"] == [1, 2, 3]
    frames = [f for f in c["frames"] if f["cycle"] == 1]
    assert [f["index"] for f in frames] == [1, 2, 3]
    for f, threshold in zip(frames, (150, 135, 120)):
        # matched within two frame periods of the trigger (15 fps: 133 ms), and the frame was really
        # taken near the trigger's distance (0.3 m/s x 133 ms = 4 cm, plus the LIDAR's noise)
        assert abs(f["error_ms"]) <= 133, f
        assert abs(f["true_cm_at_capture"] - threshold) <= 6.0, f
    assert c["side"] == "right" and c["side_free"]
    assert c["collisions"] == []
    assert c["rearm_ack"]
    assert c["states"][:8] == ["TAKEOFF", "CRUISE", "BRAKE_FOR_DECISION", "DECIDE", "SIDESTEP", "PASS", "RETURN_TO_LINE",
                             "REARM"]
    assert c["states"][-3:] == ["BRAKE_FOR_GOAL", "LAND", "DONE"]
    assert c["landed"] and c["past_obstacle"]
    # all against the simulator's truth, not the mission's own estimate
    assert c["final_true_position"]["x"] >= c["goal_x"] - 0.2
    assert c["min_gap_beside_obstacle_m"] is not None and c["min_gap_beside_obstacle_m"] > 0.26  # hull clear
    assert c["max_true_offset_m"] > 0.65                   # it did go round the frontal obstacle's right edge
    assert abs(c["final_true_position"]["y"] - c["start_y"]) < 0.35   # and came back to the take-off line
    assert rig_flight.finished.success and rig_flight.ok


def test_flight_folder_has_log_pictures_and_replays_to_the_same_decision(rig_flight):
    folder = rig_flight.folder
    for name in ("flight.jsonl", "trigger1.png", "trigger2.png", "trigger3.png", "decision.png", "decision.json",
                 "trajectory.png", "timeseries.png", "summary.json"):
        assert (folder / name).is_file(), name
    kinds = {r["kind"] for r in log_records(folder)}
    assert {"header", "in", "out", "log", "frame", "decision", "truth", "summary"} <= kinds
    report = replay(folder)
    assert report.same_decision and report.same_flight, report.lines()
    assert report.replayed_states[-1] == "DONE"


def test_flight_folder_exports_to_csv_and_mcap_read_back_with_the_mcap_reader(rig_flight, tmp_path):
    """The exports hold what the log holds (judged against the log itself, whatever the flight did)."""
    import csv

    from mcap.reader import make_reader

    from groundstation.cli import main

    folder = rig_flight.folder
    records = log_records(folder)
    logged_triggers = [str(r["data"]["index"]) for r in records
                       if r.get("kind") == "log" and r.get("what") == "trigger"]
    distances = [r for r in records if r.get("event") == "NanoMessage" and r["message"]["name"] == "DISTANCE"]
    states = [r for r in records if r.get("kind") == "log" and r.get("what") == "state"]
    truth = [r for r in records if r.get("kind") == "truth"]
    assert main(["replay", str(folder), "--export", "csv", "--to", str(tmp_path / "csv")]) == 0
    with open(tmp_path / "csv" / "triggers.csv", newline="") as f:
        assert [t["index"] for t in csv.DictReader(f)] == logged_triggers
    with open(tmp_path / "csv" / "distance.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == len(distances) > 100
    assert main(["replay", str(folder), "--export", "mcap", "--to", str(tmp_path / "f.mcap")]) == 0
    counts, trigger_indices = {}, []
    with open(tmp_path / "f.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/mission/log" and json.loads(message.data)["what"] == "trigger":
                trigger_indices.append(str(json.loads(message.data)["data"]["index"]))
    assert counts["/nano/distance"] == len(distances) and counts["/sim/truth"] == len(truth) > 100
    assert counts["/mission/state"] == len(states) and trigger_indices == logged_triggers
    assert (folder / "timeseries.png").is_file() and (folder / "trajectory.png").is_file()


# --- (2) a fake world ------------------------------------------------------------------------------
class FakeWorld:
    """A point drone flying the runner's commands (first-order velocity, 0.2 s), a frontal obstacle
    0.8 m wide whose face is ``obstacle_x`` ahead of the start, and a Nano that triggers on the LIDAR
    distance as the firmware does (150, 135, 120 cm, then PASSIVE with SAFETY under 60 cm)."""

    def __init__(self, images, obstacle_x=3.0):
        self.images = images            # {150: image, 135: image, 120: image}
        self.obstacle_x = obstacle_x
        self.lock = threading.RLock()
        self.t0 = time.monotonic()
        self.last = self.t0
        self.x = self.y = self.vx = self.vy = 0.0
        self.min_y = 0.0
        self.target = (0.0, 0.0)
        self.control = ControlState.LANDED
        self.altitude = 0.0
        self.change_at = None
        self.mode = OpMode.ACTIVE
        self.fired = 0
        self.link_alive = True
        self.inject_safety_in = None     # a mission state: send one SAFETY when the runner is in it
        self.runner = None
        self.safety_sent = 0
        self.outbox = []                 # messages the Nano sends next (the CONFIG answering GET_CONFIG)
        self.next_health = self.next_distance = self.t0
        self.nano_ms0 = self.t0

    def advance(self):
        with self.lock:
            now = time.monotonic()
            dt, self.last = now - self.last, now
            k = min(1.0, dt / 0.2)
            self.vx += (self.target[0] - self.vx) * k
            self.vy += (self.target[1] - self.vy) * k
            if self.control in (ControlState.HOVERING, ControlState.FLYING):
                self.x += self.vx * dt
                self.y += self.vy * dt
                self.min_y = min(self.min_y, self.y)
            if self.change_at is not None and now >= self.change_at[0]:
                self.control, self.altitude = self.change_at[1], self.change_at[2]
                self.change_at = None
            return now

    glance = None                        # (far_cm, near_cm): the first approach reads 500 cm in between
    thresholds = (150, 135, 120)         # the fake Nano's configuration (its CONFIG says so too)

    def lidar_cm(self):
        if abs(self.y) < 0.4 and self.x + 0.15 < self.obstacle_x:
            d = (self.obstacle_x - self.x - 0.15) * 100.0
            if self.glance is not None and self.glance[1] < d < self.glance[0]:
                return 500.0                 # a glancing surface: valid readings of the wall behind
            if self.glance is not None and d <= self.glance[1]:
                self.glance = None           # only once
            return d
        return 500.0

    def nano_messages(self):
        now = self.advance()
        out = []
        ms = int((now - self.nano_ms0) * 1000)
        if not self.link_alive:
            return out
        out, self.outbox = self.outbox, []
        d = self.lidar_cm()
        if now >= self.next_distance:
            self.next_distance = now + 0.1
            out.append(Distance(time_ms=ms, distance_cm=int(d), raw_cm=int(d), signal=90, flags=DistFlag.VALID))
        if now >= self.next_health:
            self.next_health = now + 1.0
            out.append(Health(time_ms=ms, i2c_errors=0, sensor_resets=0, invalid_readings=0, measure_rate_hz=100,
                              tx_dropped=0, rx_rejected=0, mode=self.mode, flags=DistFlag.VALID))
        if self.mode == OpMode.ACTIVE and self.fired < 3 and d <= self.thresholds[self.fired]:
            self.fired += 1
            out.append(Trigger(time_ms=ms, index=self.fired, threshold_cm=self.thresholds[self.fired - 1],
                               measured_cm=int(d)))
            if self.fired == 3:
                self.mode = OpMode.PASSIVE
                out.append(Mode(time_ms=ms, mode=OpMode.PASSIVE, reason=ModeReason.THIRD_TRIGGER))
        if (self.inject_safety_in and self.runner is not None and self.safety_sent == 0
                and self.runner.mission.state.value == self.inject_safety_in and self.mode == OpMode.PASSIVE):
            self.safety_sent += 1
            out.append(Safety(time_ms=ms, distance_cm=55, safety_cm=60))
        return [Received(m, now, self.nano_ms0 + m.time_ms / 1000.0) for m in out]

    def image_for(self):
        # the pictures were rendered at 150, 135 and 120 cm: with other thresholds, the same approach
        d = self.lidar_cm() - (self.thresholds[0] - 150)
        return self.images[min(self.images, key=lambda k: abs(k - d))]


class FakeCommander:
    """``groundstation.link.Commander``'s interface: every command acknowledged at once."""

    def __init__(self, world):
        self.world = world
        self.commands = []

    def send(self, message, timeout=0.5, retries=3):
        self.commands.append(message)
        if message.NAME == "SET_MODE":
            self.world.mode, self.world.fired = OpMode(message.mode), 0
        elif message.NAME == "GET_CONFIG":
            t1, t2, t3 = self.world.thresholds
            ms = int((time.monotonic() - self.world.nano_ms0) * 1000)
            self.world.outbox.append(Config(time_ms=ms, threshold1_cm=t1, threshold2_cm=t2, threshold3_cm=t3,
                                            hysteresis_cm=3, safety_cm=60, distance_rate_hz=10))
        ack = Ack(time_ms=0, cmd_msgid=message.ID, cmd_seq=len(self.commands) - 1)
        return CommandOutcome(message.NAME, True, ack, 1, f"ack seq {ack.cmd_seq}")


class FakeLink:
    """A Link's interface to the runner: ``drain`` (Received, with the local time of each Nano
    time) and ``commander``."""

    def __init__(self, world):
        self.world = world
        self.commander = FakeCommander(world)
        self.stats = {}

    def drain(self):
        return self.world.nano_messages()


class _Frame:
    def __init__(self, n, image, t):
        self.frame_number, self.image, self.arrival, self.timestamp_ms = n, image, t, int(t * 1000)


class _Video:
    """15 fps of frames from the fake camera, no latency."""

    def __init__(self, world, selector):
        self.world, self.selector = world, selector
        self.frames = []
        self.total = 0

    def _update(self):
        now = self.world.advance()
        while not self.frames or now - self.frames[-1].arrival >= 1 / 15:
            t = now if not self.frames else self.frames[-1].arrival + 1 / 15
            f = _Frame(self.total, self.world.image_for(), t)
            self.selector.observe(f.timestamp_ms, f.arrival)
            self.frames = (self.frames + [f])[-150:]   # 10 s: the vision of frames 1-2 may be slow on a loaded machine
            self.total += 1

    def latest(self):
        self._update()
        return self.frames[-1]

    def snapshot(self):
        self._update()
        return list(self.frames)

    def wait_for(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while not predicate(self.snapshot()):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True


class FakeDrone:
    def __init__(self, world):
        self.world = world
        self.selector = FrameSelector(0.0)
        self.video = _Video(world, self.selector)
        self.calls = []
        self._seq = 0

    @property
    def navdata(self):
        from groundstation.drone.navdata import Navdata, NavdataDemo

        w = self.world
        w.advance()
        self._seq += 1
        demo = NavdataDemo(ctrl_state=int(w.control) << 16, battery_percent=80, theta_deg=0.0, phi_deg=0.0,
                           psi_deg=0.0, altitude_m=w.altitude, vx=w.vx, vy=-w.vy, vz=0.0, num_frames=0)
        return Navdata(state=DroneState(0), sequence=self._seq, vision_flag=0, demo=demo)

    def _later(self, seconds, control, altitude):
        self.world.change_at = (time.monotonic() + seconds, control, altitude)

    def flat_trim(self):
        self.calls.append("flat_trim")

    def takeoff(self, wait=False):
        self.calls.append("takeoff")
        self._later(0.5, ControlState.HOVERING, 1.0)

    def land(self, wait=False):
        self.calls.append("land")
        self.world.target = (0.0, 0.0)
        self._later(0.5, ControlState.LANDED, 0.0)

    def hover(self):
        self.world.target = (0.0, 0.0)

    def move(self, roll=0.0, pitch=0.0, gaz=0.0, yaw=0.0):
        # the same tilt-to-speed relation as the mission's feed-forward: full tilt ~2.1 m/s
        self.world.target = (-pitch / 0.48, -roll / 0.48)

    def emergency(self):
        self.calls.append("emergency")


@pytest.fixture(scope="module")
def approach_images():
    from hilrig.world import approach_frames, load_scenario

    frames = approach_frames(load_scenario(SCENARIO))
    return dict(zip((150, 135, 120), (f.image for f in frames)))


def fake_runner(tmp_path, images, **config):
    world = FakeWorld(images)
    cfg = MissionConfig(goal_m=5.0, cruise_speed=0.5, avoid_speed=0.5, obstacle_depth_m=0.3, **config)
    runner = Runner(FakeLink(world), FakeDrone(world), Analyzer(), tmp_path / "flight", config=cfg)
    world.runner = runner
    return world, runner


def test_runner_link_loss_hovers_then_lands(tmp_path, approach_images):
    world, runner = fake_runner(tmp_path, approach_images)

    def cut():
        while runner.mission.state.value != "CRUISE":
            time.sleep(0.02)
        time.sleep(0.5)
        world.link_alive = False

    threading.Thread(target=cut, daemon=True).start()
    finished = runner.run(max_seconds=30)
    assert finished.outcome == "landed" and finished.reason == "link lost"
    states = log_records(tmp_path / "flight")
    path = [r["data"]["to"] for r in states if r["kind"] == "log" and r.get("what") == "state"]
    # the LIDAR's DISTANCE stops with the link: hover at once (0.5 s), link lost (1.5 s), land 1 s later
    assert path == ["TAKEOFF", "CRUISE", "HOLD_LIDAR_CRUISE", "HOLD_LINK", "LAND", "DONE"]
    holds = [r for r in states if r["kind"] == "log" and r.get("what") == "state"
             and r["data"]["to"] in ("HOLD_LIDAR_CRUISE", "HOLD_LINK")]
    assert holds[1]["t"] - holds[0]["t"] == pytest.approx(1.0, abs=0.3)
    assert "LIDAR not valid" in holds[0]["data"]["why"] and "link to the Nano lost" in holds[1]["data"]["why"]
    hold = holds[1]
    land = next(r for r in states if r["kind"] == "log" and r.get("what") == "state" and r["data"]["to"] == "LAND")
    assert land["t"] - hold["t"] == pytest.approx(1.0, abs=0.3)           # hovered, then landed
    assert world.runner.drone.calls[-1] == "land"


def test_runner_safety_during_avoidance_backs_off_and_still_reaches_the_goal(tmp_path, approach_images):
    world, runner = fake_runner(tmp_path, approach_images)
    world.inject_safety_in = "SIDESTEP"
    finished = runner.run(max_seconds=60)
    records = log_records(tmp_path / "flight")
    path = [r["data"]["to"] for r in records if r["kind"] == "log" and r.get("what") == "state"]
    assert path[:5] == ["TAKEOFF", "CRUISE", "BRAKE_FOR_DECISION", "DECIDE", "SIDESTEP"]
    assert path[5:7] == ["BACKOFF_SIDESTEP", "SIDESTEP"]
    assert world.safety_sent == 1
    backoff = [r for r in records if r["kind"] == "out" and r.get("command") == "move"
               and r["t"] > next(x["t"] for x in records if x["kind"] == "log" and x.get("what") == "safety")][:5]
    assert backoff and all(r["pitch"] > 0 for r in backoff)              # backwards first
    assert finished.success, finished
    assert world.min_y < -(0.4 + 0.26)                                     # went beside the obstacle
    assert world.y > world.min_y + 0.1                                     # then back toward the line
    assert world.x > 3.5
    decision = json.loads((tmp_path / "flight" / "decision.json").read_text())
    assert decision["side"] == "right"
    assert math.isfinite(decision["confidence"])


def _state_path(folder):
    return [r["data"]["to"] for r in log_records(folder) if r["kind"] == "log" and r.get("what") == "state"]


def test_runner_ctrl_c_lands(tmp_path, approach_images):
    import os
    import signal

    world, runner = fake_runner(tmp_path, approach_images)

    def interrupt():
        while runner.mission.state.value != "CRUISE":
            time.sleep(0.02)
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGINT)       # what Ctrl-C does, delivered to the main thread

    threading.Thread(target=interrupt, daemon=True).start()
    finished = runner.run(max_seconds=30)
    assert finished.outcome == "landed" and finished.reason.startswith("operator abort (Ctrl-C)")
    assert _state_path(tmp_path / "flight") == ["TAKEOFF", "CRUISE", "LAND", "DONE"]
    assert runner.drone.calls[-1] == "land" and world.control == ControlState.LANDED


def test_runner_max_seconds_lands(tmp_path, approach_images):
    world, runner = fake_runner(tmp_path, approach_images)
    finished = runner.run(max_seconds=2.5)
    assert finished.outcome == "landed" and finished.reason == "mission longer than 2.5 s"
    assert runner.drone.calls[-1] == "land"


def test_runner_stale_lidar_hovers_and_lands(tmp_path, approach_images):
    world, runner = fake_runner(tmp_path, approach_images)
    real = world.nano_messages

    def stale():
        out = real()
        if runner.mission.state.value in ("CRUISE", "HOLD_LIDAR_CRUISE") and world.x > 0.5:
            out = [Received(Distance(time_ms=m.message.time_ms, distance_cm=m.message.distance_cm,
                                     raw_cm=m.message.raw_cm, signal=0,
                                     flags=DistFlag.VALID | DistFlag.STALE), m.arrival, m.local_time)
                   if isinstance(m.message, Distance) else m for m in out]
        return out

    world.nano_messages = stale
    finished = runner.run(max_seconds=30)
    assert _state_path(tmp_path / "flight") == ["TAKEOFF", "CRUISE", "HOLD_LIDAR_CRUISE", "LAND", "DONE"]
    assert finished.reason.startswith("LIDAR not valid for")
    assert world.x < 1.0                      # stopped where the range went bad, not flown on


def test_runner_late_bunched_triggers_back_off_and_approach_again(tmp_path, approach_images):
    world, runner = fake_runner(tmp_path, approach_images)
    world.glance = (162.0, 125.0)        # blind (reading the far wall) past 150 and 135 cm
    finished = runner.run(max_seconds=60)
    records = log_records(tmp_path / "flight")
    triggers = [r["data"] for r in records if r["kind"] == "log" and r.get("what") == "trigger"]
    assert [(t["cycle"], t["index"]) for t in triggers][:2] == [(1, 1), (1, 2)]
    assert triggers[0]["measured_cm"] <= 125 and triggers[1]["measured_cm"] <= 125     # late: not 150, 135
    path = _state_path(tmp_path / "flight")
    assert path[:7] == ["TAKEOFF", "CRUISE", "BRAKE_FOR_RETRY", "BACKOFF_RETRY", "REARM", "CRUISE",
                        "BRAKE_FOR_DECISION"]
    frames = [(r["cycle"], r["index"]) for r in records if r["kind"] == "frame"]
    assert (1, 2) not in frames and (1, 3) not in frames                 # nothing analysed on bunched frames
    assert [f for f in frames if f[0] == 2] == [(2, 1), (2, 2), (2, 3)]
    assert [r["cycle"] for r in records if r["kind"] == "decision"] == [2]
    assert (tmp_path / "flight" / "cycle2_decision.png").is_file()
    assert finished.success and world.min_y < -(0.4 + 0.26)
