"""The runner without a drone or a Nano: navdata conversion, the clocks of a slowed simulation, submit and
subscribe on fakes."""

from __future__ import annotations

import pytest

from groundstation.drone.navdata import ControlState, DroneState, Navdata, NavdataDemo
from groundstation.errors import LinkError, VideoError
from groundstation.drone.client import match_frame
from groundstation.drone.framesync import FrameSelector
from groundstation.link import Session
from groundstation.mission.runner import frame_name, nav_sample
from groundstation.protocol import Encoder, Health, OpMode


class _Frame:
    def __init__(self, n, ts, arrival):
        self.frame_number, self.timestamp_ms, self.arrival = n, ts, arrival


class _Buffer:
    def __init__(self, frames):
        self.frames = frames

    def snapshot(self):
        return list(self.frames)

    def wait_for(self, predicate, timeout):
        return predicate(self.snapshot())


def test_nav_sample_from_navdata():
    demo = NavdataDemo(ctrl_state=int(ControlState.HOVERING) << 16, battery_percent=55, theta_deg=0.0,
                       phi_deg=0.0, psi_deg=12.0, altitude_m=1.01, vx=0.3, vy=-0.1, vz=0.0, num_frames=9)
    nav = Navdata(state=DroneState.FLYING | DroneState.BATTERY_LOW, sequence=7, vision_flag=0, demo=demo)
    s = nav_sample(nav, 2.5)
    assert (s.t, s.sequence, s.control, s.battery_pct, s.vx, s.vy, s.psi_deg) == (2.5, 7, "HOVERING", 55.0, 0.3, -0.1, 12.0)
    assert s.battery_low and not s.emergency
    assert nav_sample(Navdata(state=DroneState.EMERGENCY, sequence=1, vision_flag=0, demo=None), 0.0) is None


def test_a_half_speed_simulation_matches_frames_through_the_one_clock_estimator():
    # both simulators at half speed: their clocks advance 0.5 s per wall second; the session and the
    # frame selector take that rate from the clock the rig injects (nothing else is scaled)
    rate, latency_wall, wall0 = 0.5, 0.8, 1000.0
    session = Session(clock_rate=rate)
    selector = FrameSelector(latency_wall, rate=rate)
    with pytest.raises(LinkError):
        session.nano_to_local(0)
    # a Nano message stamped 2000 ms arrives 10 ms (wall) after the moment its time was wall0 + 4 s
    health = Health(time_ms=2000, i2c_errors=0, sensor_resets=0, invalid_readings=0, measure_rate_hz=100,
                    tx_dropped=0, rx_rejected=0, mode=OpMode.ACTIVE, flags=1)
    session.feed(Encoder().encode(health), wall0 + 4.0 + 0.010)
    local = session.nano_to_local(2500)
    assert local == pytest.approx(wall0 + 5.010)
    # frames every 50 ms of simulated time (100 ms wall), arriving latency_wall after their capture
    frames = [_Frame(n, n * 50, wall0 + n * 0.1 + latency_wall) for n in range(120)]
    for f in frames:
        selector.observe(f.timestamp_ms, f.arrival)
    match = match_frame(_Buffer(frames), selector, local, timeout=0.1, max_error=0.2)
    # the trigger at Nano 2500 ms is wall0 + 5.0 (+10 ms: the estimate is late by the smallest delay)
    assert match.frame.frame_number == 50        # captured at sim 2500 ms = wall0 + 5 s
    assert match.error_s == pytest.approx(-0.010, abs=1e-6)
    with pytest.raises(VideoError, match="video stalled"):
        match_frame(_Buffer(frames[:20]), selector, local, timeout=0.05, max_error=0.2)


def test_frame_names():
    assert frame_name(1, 2) == "trigger2.png" and frame_name(2, 3) == "cycle2_trigger3.png"


# --- the runner on fakes: submit, subscribe, the worker deciding after frame 3, Nano commands ---------
import queue  # noqa: E402
import json  # noqa: E402
import threading  # noqa: E402

import numpy as np  # noqa: E402

from groundstation.clock import FlightClock  # noqa: E402
from groundstation.link import CommandOutcome, Received  # noqa: E402
from groundstation.mission.events import (Abort, CommandResult, FrameResult, NanoCommand,  # noqa: E402
                                          RequestFrame)
from groundstation.mission.runner import FrameJob, Runner  # noqa: E402
from groundstation.protocol import Ack, GetConfig, Trigger  # noqa: E402


class _ImageFrame(_Frame):
    def __init__(self, n, ts, arrival):
        super().__init__(n, ts, arrival)
        self.image = np.full((8, 8, 3), n, np.uint8)


class _FakeVideo(_Buffer):
    total = 0

    def latest(self):
        return self.frames[-1] if self.frames else None


class _FakeCommander:
    def __init__(self):
        self.sent = []

    def send(self, message, timeout=0.5, retries=3):
        self.sent.append(message)
        ack = Ack(time_ms=0, cmd_msgid=message.ID, cmd_seq=len(self.sent) - 1)
        return CommandOutcome(message.NAME, True, ack, 1, f"ack seq {ack.cmd_seq}")


class _FakeLink:
    def __init__(self):
        self.inbox = []
        self.commander = _FakeCommander()
        self.stats = {}

    def drain(self):
        out, self.inbox = self.inbox, []
        return out


class _FakeDrone:
    navdata = None

    def __init__(self, frames=()):
        self.selector = FrameSelector(0.0)
        for f in frames:
            self.selector.observe(f.timestamp_ms, f.arrival)
        self.video = _FakeVideo(list(frames))
        self.calls = []

    def land(self, wait=False):
        self.calls.append("land")

    def hover(self):
        pass


class _Decision:
    side, bearing_deg, confidence, reason = "right", 12.0, 0.8, "free on the right"

    def as_dict(self, points=False):
        return {"side": self.side, "confidence": self.confidence}

    def to_json(self, indent=None):
        return '{"side": "right"}'


class _Analyzer:
    def __init__(self):
        self.added, self.decided, self.lidar_cm = [], 0, []

    def add(self, image, index, lidar_cm=None):
        self.added.append(index)
        self.lidar_cm.append(lidar_cm)

    def decide(self, offset_from_line_m=None):
        self.decided += 1
        return _Decision()


def test_subscribers_see_every_record_and_frame_and_a_failing_one_is_only_counted(tmp_path):
    import time

    now = time.monotonic()
    frames = [_ImageFrame(n, n * 50, now - 1.0 + n * 0.05) for n in range(5)]
    drone = _FakeDrone(frames)
    runner = Runner(_FakeLink(), drone, _Analyzer(), tmp_path / "f", clock=FlightClock())
    records, seen = [], []

    def broken(record):
        raise RuntimeError("a dashboard bug")

    runner.subscribe(records.append)
    runner.subscribe(broken)
    runner.subscribe(on_frame=lambda image, t: seen.append((int(image[0, 0, 0]), t)))
    later = [_ImageFrame(n, n * 50, now - 1.0 + n * 0.05) for n in (5, 6)]
    threading.Timer(0.1, drone.video.frames.extend, args=(later,)).start()
    threading.Timer(0.3, runner.submit, args=(Abort(123.0, "operator: land"),)).start()
    finished = runner.run(max_seconds=5)
    assert finished.outcome == "aborted" and "operator: land" in finished.reason
    kinds = [r["kind"] for r in records]
    assert kinds[0] == "header" and "summary" in kinds
    abort_in = next(r for r in records if r["kind"] == "in" and r.get("event") == "Abort")
    assert abort_in["t"] < 5.0                       # re-stamped with the mission time of its tick
    answer = records[records.index(abort_in) + 1]    # the mission's answer, what the dashboard shows
    assert answer["what"] == "operator" and answer["data"] == {"command": "land", "outcome": "accepted", "why": "",
                                                               "state": "PREFLIGHT"}
    assert runner.subscriber_errors == len(records)  # every call of the broken one, none of them fatal
    assert [n for n, _ in seen] == [4, 5, 6]             # from the newest when subscribing, not the backlog
    assert seen[0][1] == pytest.approx(-0.8, abs=0.05)   # captured 0.8 s before the mission began
    with pytest.raises(ValueError, match="on_record"):
        runner.subscribe()
    with pytest.raises(ValueError, match="event"):
        runner.submit("land")


def test_a_tick_writes_the_log_once_with_the_switch_interval_short_and_real_time_and_gives_both_back(tmp_path):
    import os
    import sys

    from groundstation.sched import SWITCH_INTERVAL_S, ask_realtime, drop_realtime

    runner = Runner(_FakeLink(), _FakeDrone(), _Analyzer(), tmp_path / "f", clock=FlightClock())
    log_file = tmp_path / "f" / "flight.jsonl"
    seen = {}
    tick = runner._tick

    def watched_tick():
        size = log_file.stat().st_size
        tick()
        seen.setdefault("inside", log_file.stat().st_size == size)   # nothing reached the file yet
        seen.setdefault("interval", sys.getswitchinterval())
        seen.setdefault("policy", os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK)

    runner._tick = watched_tick
    saved = sys.getswitchinterval()
    sys.setswitchinterval(0.005)
    try:
        threading.Timer(0.2, runner.abort).start()
        runner.run(max_seconds=5)
        assert sys.getswitchinterval() == 0.005
        assert os.sched_getscheduler(0) == os.SCHED_OTHER        # the policy is given back too
    finally:
        sys.setswitchinterval(saved)
    granted = ask_realtime()       # what the system gives this test (root in CI: real-time)
    drop_realtime()
    assert seen == {"inside": True, "interval": pytest.approx(SWITCH_INTERVAL_S),
                    "policy": os.SCHED_FIFO if granted else os.SCHED_OTHER}
    ticks = [json.loads(line) for line in log_file.read_text().splitlines() if '"Tick"' in line]
    assert len(ticks) >= 3        # written all the same, a tick's lines at its end


def test_a_control_loop_late_tick_after_tick_gives_its_real_time_policy_back(tmp_path, caplog):
    import os
    import time

    from groundstation.mission.runner import REALTIME_LATE_TICKS

    runner = Runner(_FakeLink(), _FakeDrone(), _Analyzer(), tmp_path / "f", clock=FlightClock())
    policies = []
    tick = runner._tick

    def slow_tick():
        tick()
        policies.append(os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK)
        time.sleep(runner.period * 1.3)         # longer than the period: every tick late
        if len(policies) == REALTIME_LATE_TICKS + 2:
            runner.abort()

    runner._tick = slow_tick
    with caplog.at_level("INFO", logger="groundstation.mission.runner"):
        runner.run(max_seconds=5)
    assert all(p == os.SCHED_OTHER for p in policies[REALTIME_LATE_TICKS:])
    if "real-time (SCHED_FIFO)" in caplog.text:       # root in CI
        assert policies[0] == os.SCHED_FIFO
        assert "ticks late in a row: the control loop leaves the real-time policy" in caplog.text
    else:                                             # refused: it never had it, nothing to give back
        assert policies[0] == os.SCHED_OTHER and "leaves the real-time" not in caplog.text


def test_the_worker_decides_at_once_after_frame_3_with_the_local_time_it_was_given(tmp_path):
    t0 = 100.0
    frames = [_ImageFrame(n, n * 50, t0 + n * 0.05) for n in range(40)]
    analyzer = _Analyzer()
    runner = Runner(_FakeLink(), _FakeDrone(frames), analyzer, tmp_path / "f")
    runner.clock.start()
    for index, n in ((1, 10), (2, 20), (3, 30)):
        runner._vision_jobs.put(FrameJob(RequestFrame(index, 0, 150 - 15 * index, 1), t0 + n * 0.05))
    runner._vision_jobs.put(None)
    runner._vision_worker()
    results = []
    while not runner._results.empty():
        results.append(runner._results.get_nowait())
    assert [type(r).__name__ for r in results] == ["FrameResult"] * 3 + ["DecisionResult"]
    assert [r.frame_number for r in results[:3]] == [10, 20, 30] and all(r.ok for r in results[:3])
    assert results[3].side == "right" and analyzer.added == [1, 2, 3] and analyzer.decided == 1
    assert analyzer.lidar_cm == [135, 120, 105]       # each trigger's measured distance anchors the depth scale
    assert (tmp_path / "f" / "trigger3.png").is_file()
    runner.log.close()
    log = (tmp_path / "f" / "flight.jsonl").read_text()
    assert '"kind": "decision", "cycle": 1' in log


def test_a_vision_bug_in_the_decision_is_a_decision_none_and_the_vision_thread_lives_on(tmp_path):
    t0 = 100.0
    frames = [_ImageFrame(n, n * 50, t0 + n * 0.05) for n in range(40)]

    class _Broken(_Analyzer):
        def decide(self, offset_from_line_m=None):
            raise TypeError("decide() got an unexpected keyword argument")   # a wrapper with the old signature

    runner = Runner(_FakeLink(), _FakeDrone(frames), _Broken(), tmp_path / "f")
    runner.clock.start()
    for index, n in ((1, 10), (2, 20), (3, 30)):
        runner._vision_jobs.put(FrameJob(RequestFrame(index, 0, 150 - 15 * index, 1), t0 + n * 0.05))
    runner._vision_jobs.put(FrameJob(RequestFrame(1, 0, 150, 2), t0 + 35 * 0.05))   # the next cycle's frame
    runner._vision_jobs.put(None)
    runner._vision_worker()
    results = []
    while not runner._results.empty():
        results.append(runner._results.get_nowait())
    decision = [r for r in results if type(r).__name__ == "DecisionResult"]
    assert len(decision) == 1 and decision[0].side == "none" and "TypeError" in decision[0].reason
    assert type(results[-1]).__name__ == "FrameResult" and results[-1].ok   # the thread went on
    runner.log.close()


def test_a_frame_without_the_nano_clock_fails_cleanly(tmp_path):
    runner = Runner(_FakeLink(), _FakeDrone(), _Analyzer(), tmp_path / "f")
    runner.clock.start()
    runner._vision_jobs.put(FrameJob(RequestFrame(1, 0, 150, 1), None))
    runner._vision_jobs.put(None)
    runner._vision_worker()
    result = runner._results.get_nowait()
    assert isinstance(result, FrameResult) and not result.ok and "clock is unknown" in result.reason
    runner.log.close()


def test_get_config_goes_through_the_commander_and_comes_back_as_a_result(tmp_path):
    link = _FakeLink()
    runner = Runner(link, _FakeDrone(), _Analyzer(), tmp_path / "f")
    runner.clock.start()
    runner._nano_command(NanoCommand("GET_CONFIG"))
    runner._nano_command(NanoCommand("SELF_DESTRUCT"))
    ok, bad = runner._results.get_nowait(), runner._results.get_nowait()
    assert link.commander.sent == [GetConfig()]
    assert isinstance(ok, CommandResult) and ok.ok and ok.command == "GET_CONFIG"
    assert not bad.ok and "SELF_DESTRUCT" in bad.detail
    runner.log.close()


def test_a_trigger_carries_its_local_time_into_the_frame_request(tmp_path):
    link = _FakeLink()
    runner = Runner(link, _FakeDrone(), _Analyzer(), tmp_path / "f")
    runner.clock.start()
    trig = Trigger(time_ms=4242, index=1, threshold_cm=150, measured_cm=150)
    link.inbox.append(Received(trig, 50.0, 49.99))
    runner._tick()
    runner._act(1.0, RequestFrame(1, 4242, 150, 1))
    jobs = []
    while not runner._vision_jobs.empty():
        jobs.append(runner._vision_jobs.get_nowait())
    assert jobs == [FrameJob(RequestFrame(1, 4242, 150, 1), 49.99, 50.0)]
    runner.log.close()


class _DecodedFrame(_ImageFrame):
    def __init__(self, n, ts, arrival):
        super().__init__(n, ts, arrival)
        self.decoded_at = arrival + 0.005


def _frames_job(runner, job):
    runner._vision_jobs.put(job)
    runner._vision_jobs.put(None)
    runner._vision_worker()
    return runner._results.get_nowait()


@pytest.mark.parametrize("selection, frame_number, error_ms", [("matched", 10, 0.0), ("newest", 18, 400.0)])
def test_the_frame_selection_of_the_config_chooses_the_trigger_frame(tmp_path, selection, frame_number, error_ms):
    """matched: the frame captured at the trigger; newest (the paper's): the frame decoded last when the
    TRIGGER arrived, a whole latency (0.4 s here) older than the trigger."""
    from groundstation.mission.config import MissionConfig

    t0 = 100.0
    frames = [_DecodedFrame(n, n * 50, t0 + n * 0.05) for n in range(40)]   # 20 fps, latency 0 for the selector
    drone = _FakeDrone(frames)
    drone.selector.latency = 0.0
    runner = Runner(_FakeLink(), drone, _Analyzer(), tmp_path / "f",
                    config=MissionConfig(frame_selection=selection))
    runner.clock.start()
    # the trigger at frame 10's capture; its message arrived 0.4 s later: frame 18 is the newest decoded
    result = _frames_job(runner, FrameJob(RequestFrame(1, 0, 150, 1), t0 + 10 * 0.05, t0 + 18 * 0.05 + 0.006))
    assert result.ok and result.frame_number == frame_number
    assert result.error_ms == pytest.approx(error_ms, abs=1.0)
    runner.log.close()


def test_the_newest_frame_needs_no_nano_clock_but_a_fresh_video(tmp_path):
    from groundstation.mission.config import MissionConfig

    t0 = 100.0
    frames = [_DecodedFrame(n, n * 50, t0 + n * 0.05) for n in range(10)]
    cfg = MissionConfig(frame_selection="newest")
    results = []
    for name, arrival in (("fresh", t0 + 0.3), ("stalled", t0 + 3.0), ("early", t0 - 1.0)):
        runner = Runner(_FakeLink(), _FakeDrone(frames), _Analyzer(), tmp_path / name, config=cfg)
        runner.clock.start()
        results.append(_frames_job(runner, FrameJob(RequestFrame(1, 0, 150, 1), None, arrival)))
        runner.log.close()
    fresh, stalled, early = results
    assert fresh.ok and fresh.frame_number == 5
    assert not stalled.ok and "video stalled" in stalled.reason
    assert not early.ok and "no video frame had been decoded" in early.reason


def test_the_link_counters_and_the_attitude_are_logged_about_once_a_second(tmp_path):
    import json
    import types

    link = _FakeLink()
    link.stats = {"frames_ok": 12, "lost": 2, "crc_errors": 1, "port": "/dev/ttyUSB0", "open": True}
    runner = Runner(link, _FakeDrone(), _Analyzer(), tmp_path / "f", clock=FlightClock())
    runner.clock.start()
    for _ in range(5):   # five ticks within a second: one record of each
        runner._tick()
    runner._last_status_t -= 1.0
    runner._tick()
    demo = types.SimpleNamespace(theta_deg=-4.5, phi_deg=1.25, psi_deg=90.0, vz=0.1)
    runner._log_status(3.0, types.SimpleNamespace(demo=demo))
    runner.log.close()
    records = [json.loads(line) for line in (tmp_path / "f" / "flight.jsonl").read_text().splitlines()]
    links = [r for r in records if r["kind"] == "link"]
    attitudes = [r for r in records if r["kind"] == "attitude"]
    assert len(links) == 3 and len(attitudes) == 1      # not 25 a second
    assert links[0]["lost"] == 2 and links[0]["crc_errors"] == 1 and "port" not in links[0] and "open" not in links[0]
    assert attitudes[0] == {"t": 3.0, "kind": "attitude", "pitch_deg": -4.5, "roll_deg": 1.25, "yaw_deg": 90.0,
                            "vz": 0.1}


# --- the cruise watch -------------------------------------------------------------------------------------
def _watch_scene():
    import pathlib
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    from test_vision_watch import frame

    return frame


def test_the_watch_worker_follows_the_cruise_frames_and_posts_what_lies_in_the_hulls_way(tmp_path):
    from groundstation.mission.events import CameraSighting
    from groundstation.mission.runner import WatchJob

    frame = _watch_scene()
    t0 = 100.0
    # 20 fps at 0.3 m/s: frame n taken at x = 0.015 n; a box's face 1.6 m from x = 0, 0.2 to 0.8 m right of the beam
    frames = []
    for n in range(25):
        f = _ImageFrame(n, n * 50, t0 + n * 0.05)
        f.image = frame(0.015 * n, box=(1.6, -0.8, -0.2))
        frames.append(f)
    runner = Runner(_FakeLink(), _FakeDrone(frames), _Analyzer(), tmp_path / "f")
    runner.clock.start()
    runner._watch_cruise, runner._watch_series = 5.0, 2

    def job(n, series=2):
        return WatchJob(t0 + n * 0.05, 0.015 * n, 0.3, 5.0, 1.5, 0.36, series=series)

    runner._watch_jobs.put(job(0, series=1))       # a stretch of the cruise that is over: skipped
    runner._watch_jobs.put(job(200))               # no frame near that time: an error logged, the watch goes on
    for n in (0, 10, 20):
        runner._watch_jobs.put(job(n))
    runner._watch_jobs.put(None)
    runner._watch_worker()
    results = []
    while not runner._results.empty():
        results.append(runner._results.get_nowait())
    assert len(results) == 1 and isinstance(results[0], CameraSighting)
    s = results[0]
    assert s.blocked and s.cruise_t == 5.0 and s.frame_number == 20 and s.within_m == 1.5
    assert -0.36 <= s.right_m <= s.left_m < 0.0 and 0.9 < s.nearest_m < 1.5
    runner.log.close()
    log = [json.loads(line) for line in (tmp_path / "f" / "flight.jsonl").read_text().splitlines()]
    errors = [r for r in log if r["kind"] == "error" and r["what"] == "watch"]
    assert len(errors) == 1 and "video frame" in errors[0]["text"]


def test_a_bug_in_the_watch_lands_the_flight_with_its_reason_and_the_thread_ends(tmp_path):
    from groundstation.mission.runner import WatchJob

    frames = [_ImageFrame(n, n * 50, 100.0 + n * 0.05) for n in range(5)]
    runner = Runner(_FakeLink(), _FakeDrone(frames), _Analyzer(), tmp_path / "f")
    runner.clock.start()
    runner._watch_cruise, runner._watch_series = 5.0, 1

    def broken(watch, job):
        raise ZeroDivisionError("a bug")

    runner._watch_frame = broken
    runner._watch_jobs.put(WatchJob(100.0, 0.0, 0.3, 5.0, 1.5, 0.36, series=1))
    runner._watch_worker()                 # returns by itself: no None was queued
    abort = runner._submitted.get_nowait()
    assert isinstance(abort, Abort) and abort.reason == "the cruise watch failed (ZeroDivisionError: a bug): landing"
    runner.log.close()
    log = [json.loads(line) for line in (tmp_path / "f" / "flight.jsonl").read_text().splitlines()]
    assert [r["text"] for r in log if r["kind"] == "error"] == ["ZeroDivisionError: a bug"]


def test_the_runner_asks_for_a_watch_frame_every_step_flown_while_cruising_only(tmp_path):
    import pathlib
    import sys

    from groundstation.mission.table import State

    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    from test_mission_machine import Script

    s = Script()
    s.boot_and_fly()
    s.run(0.3)
    assert s.m.state == State.CRUISE
    runner = Runner(_FakeLink(), _FakeDrone(), _Analyzer(), tmp_path / "f")
    runner.mission = s.m

    def jobs():
        out = []
        while not runner._watch_jobs.empty():
            out.append(runner._watch_jobs.get_nowait())
        return out

    runner._plan_watch()
    first = jobs()
    assert len(first) == 1 and first[0].cruise_t == s.m.since and first[0].x == s.m.odo.x
    assert first[0].within_m == 1.5 and first[0].half_width_m == pytest.approx(0.36)   # T1; hull + margin
    s.m.odo.x += 0.10
    runner._plan_watch()
    assert jobs() == []                                   # not yet 15 cm farther
    s.m.odo.x += 0.06
    s.distance_cm = 180
    s.run(0.12)
    runner._plan_watch()
    (second,) = jobs()
    assert second.within_m == pytest.approx(1.8 / 1.4)   # nearer than the LIDAR's reading over watch_lidar_factor
    series = runner._watch_series
    s.m.odo.vx = 0.2                                      # not steady (accelerating, braking): no frame ...
    s.m.odo.x += 0.5
    runner._plan_watch()
    assert jobs() == [] and runner._watch_cruise is None
    s.m.odo.vx = 0.3                                      # ... and steady again: a new series of frames
    runner._plan_watch()
    (third,) = jobs()
    assert third.series == series + 1
    s.trigger(1)
    s.m.odo.x += 0.5
    runner._plan_watch()
    assert jobs() == [] and runner._watch_cruise is None  # an approach under way: the triggers' obstacle
    runner.log.close()
