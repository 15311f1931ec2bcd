"""The dashboard's model and replay player without a browser: records in, what the page draws out."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from groundstation.errors import GroundStationError
from groundstation.mission.flightlog import FlightLog
from groundstation.view import FlightView, ReplayPlayer
from groundstation.view.server import ViewServer

CONFIG = {"name": "CONFIG", "time_ms": 0, "threshold1_cm": 150, "threshold2_cm": 135, "threshold3_cm": 120,
          "hysteresis_cm": 3, "safety_cm": 60, "distance_rate_hz": 10, "seq": 2}


def nano(t, **message):
    return {"t": t, "kind": "in", "event": "NanoMessage", "message": message}


def state(t, old, new, why):
    return {"t": t, "kind": "log", "what": "state", "text": f"{old} -> {new}: {why}",
            "data": {"from": old, "to": new, "why": why, "x": 0.0, "y": 0.0}}


def test_records_become_the_page_state():
    view = FlightView(window_s=20.0)
    view.record({"t": None, "kind": "header", "where": "simulation", "scenario": "s1", "time_scale": 0.5,
                 "config": {"goal_m": 5.0, "lidar_offset_m": 0.15},
                 "world": {"start": [1.0, 0.0], "goal_x": 6.0, "boxes": [{"lo": [3, -0.5], "hi": [3.5, 0.5],
                                                                           "role": "frontal"}]}})
    view.record(nano(0.0, **CONFIG))
    view.record(state(0.0, "PREFLIGHT", "TAKEOFF", "preflight passed"))
    view.record(state(1.0, "TAKEOFF", "CRUISE", "airborne"))
    for i in range(50):   # 10 Hz for 5 s; the first 2 s are invalid (flags 2: stale)
        t = 1.0 + i * 0.1
        view.record(nano(t, name="DISTANCE", time_ms=int(t * 1000), distance_cm=300 - 4 * i, raw_cm=0, signal=90,
                         flags=1 if i >= 20 else 2, seq=10 + i))
        view.record({"t": t, "kind": "in", "event": "NavSample", "sequence": i, "control": "FLYING",
                     "battery_pct": 80.0, "altitude_m": 1.0, "vx": 0.3, "vy": 0.0, "psi_deg": 0.0})
        view.record({"t": t, "kind": "in", "event": "Tick", "video_frames": i, "video_age": 0.05})
    view.record(nano(5.9, name="TRIGGER", time_ms=5900, index=1, threshold_cm=150, measured_cm=150, seq=70))
    view.record({"t": 5.9, "kind": "log", "what": "trigger", "text": "TRIGGER 1", "data": {
        "index": 1, "measured_cm": 150, "x": 1.5, "y": 0.0, "cycle": 1}})
    view.record({"t": 6.0, "kind": "link", "lost": 3, "crc_errors": 2, "bad_length": 1, "rssi_dbm": -52})
    view.record({"t": 6.1, "kind": "decision", "cycle": 1, "side": "right", "bearing_deg": -20.0, "confidence": 0.9,
                 "reason": "r", "timings_ms": {"after_frame3": 140.0}})
    s = view.snapshot()
    json.dumps(s, allow_nan=False)
    assert s["state"]["name"] == "CRUISE" and [h["to"] for h in s["state"]["history"]] == ["TAKEOFF", "CRUISE"]
    assert s["lidar"]["thresholds_cm"] == [150, 135, 120] and s["lidar"]["safety_cm"] == 60
    valid = [cm for _, cm in s["lidar"]["distance"] if cm is not None]
    assert len(valid) == 30 and valid[-1] == 300 - 4 * 49
    assert sum(cm is None for _, cm in s["lidar"]["distance"]) == 20
    assert s["lidar"]["triggers"] == [[5.9, 1, 150]]
    assert s["nav"]["battery_pct"] == 80.0 and s["nav"]["altitude_m"] == 1.0
    # 0.3 m/s integrated from the take-off point, shown in the world frame (start x = 1.0)
    assert s["top"]["position"][0] == pytest.approx(1.0 + 0.3 * 4.9, abs=0.05)
    assert s["top"]["seen"][0][0] == pytest.approx(1.0 + 1.5 + 0.15 + 1.5)
    assert s["top"]["decision"]["side"] == "right" and s["top"]["decision"]["bearing_deg"] == -20.0
    assert s["link"]["lost"] == 3 and s["link"]["rejected"] == 3 and s["link"]["rssi_dbm"] == -52
    assert s["decision"]["after_frame3_ms"] == 140.0
    assert s["video"]["fps"] == pytest.approx(10.0)      # the Ticks' decoded-frame count: 1 per 0.1 s
    assert s["pictures"]["decision"]["version"] == 1
    assert view.counters["bad_records"] == 0


def test_lidar_window_keeps_the_last_20_s_only():
    view = FlightView(window_s=20.0)
    for i in range(400):   # 40 s at 10 Hz
        view.record(nano(i * 0.1, name="DISTANCE", time_ms=i * 100, distance_cm=200, raw_cm=0, signal=1, flags=1, seq=i % 256))
    ts = [t for t, _ in view.snapshot()["lidar"]["distance"]]
    assert ts[0] >= 39.9 - 20.0 and ts[-1] == pytest.approx(39.9)


@pytest.mark.parametrize("bad", [None, 3, "x", {}, {"kind": "in", "event": "NavSample", "t": 1.0},
                                 {"kind": "in", "event": "NanoMessage", "t": "soon", "message": {}},
                                 {"kind": "truth", "t": 1.0, "pose": {"x": "a"}}])
def test_bad_records_are_counted_never_raised(bad):
    view = FlightView()
    view.record(bad)
    assert view.counters["bad_records"] == 1
    json.dumps(view.snapshot(), allow_nan=False)


def test_frame_keeps_a_reference_and_measures_rate_and_latency():
    now = [100.0]
    view = FlightView(clock=lambda: now[0])
    img = np.zeros((36, 64, 3), np.uint8)
    for i in range(16):
        now[0] = 100.0 + i / 15
        view.frame(img, now[0] - 0.4)
    seq, image, _, _ = view.latest_frame()
    assert seq == 16 and image is img
    v = view.snapshot()["video"]
    assert v["shown_fps"] == pytest.approx(15.0, rel=0.01) and v["latency_s"] == pytest.approx(0.4)


def test_a_polled_frame_source_gives_each_new_frame_once():
    img = np.zeros((4, 4, 3), np.uint8)
    newest = [None]
    view = FlightView(frame_source=lambda: newest[0])
    assert not view.poll_frame()
    newest[0] = ((1, 0.5), img, 0.2)
    assert view.poll_frame() and not view.poll_frame()
    newest[0] = ((2, 0.6), img, 0.3)
    assert view.poll_frame() and view.latest_frame()[0] == 2


def test_commands_go_to_the_flight_and_unknown_ones_are_refused():
    got = []
    view = FlightView(on_command=got.append)
    assert view.command("land") == "land submitted" and got == ["land"]
    for bad in ("takeoff", "", None, 5, "LAND"):
        with pytest.raises(ValueError, match="command"):
            view.command(bad)
    assert got == ["land"] and view.counters["commands_refused"] == 5
    with pytest.raises(RuntimeError, match="replay"):
        FlightView().command("hover")


def operator(t, command, outcome=None, why=""):
    """The runner's records of an operator command: its ``in`` record, then the mission's answer
    (a log from before the answers has only the first)."""
    given = {"t": t, "kind": "in", "event": "Operator", "command": command}
    if outcome is None:
        return [given]
    text = f"operator: {command}: {outcome}" + (f": {why}" if why else "")
    return [given, {"t": t, "kind": "log", "what": "operator", "text": text,
                    "data": {"command": command, "outcome": outcome, "why": why, "state": "LAND"}}]


def test_the_page_state_carries_the_missions_answer_to_each_command():
    view = FlightView(on_command=lambda name: None)
    why = "landing: HOVER is not obeyed once the drone lands"
    for rec in (operator(1.0, "land") + operator(2.0, "hover", "accepted") + operator(3.0, "land", "accepted")
                + [{"t": 3.5, "kind": "in", "event": "Operator", "command": "hover"}]):   # not answered yet
        view.record(rec)
    assert view.snapshot()["operator"][-1] == [3.5, "hover", None, ""]
    for rec in operator(3.5, "hover", "refused", why)[1:]:
        view.record(rec)
    s = view.snapshot()
    json.dumps(s, allow_nan=False)
    assert s["operator"] == [[1.0, "land", None, ""], [2.0, "hover", "accepted", ""], [3.0, "land", "accepted", ""],
                             [3.5, "hover", "refused", why]]
    assert s["events"][-1]["text"] == f"operator: hover: refused: {why}"   # the console's line
    assert view.counters["bad_records"] == 0
    view.record({"t": 9.0, "kind": "summary", "outcome": "landed", "success": False, "reason": "operator: land"})
    with pytest.raises(RuntimeError, match=r"the flight is over \(landed\)"):
        view.command("hover")


def test_server_arguments_are_checked():
    view = FlightView()
    with pytest.raises(ValueError, match="token"):
        ViewServer(view, host="0.0.0.0")
    with pytest.raises(ValueError, match="port"):
        ViewServer(view, port=70000)
    with pytest.raises(ValueError, match="token"):
        ViewServer(view, token="short")


def test_port_in_use_is_one_clear_error():
    with ViewServer(FlightView(), port=0) as first:
        with pytest.raises(GroundStationError, match=f"cannot listen on 127.0.0.1:{first.port}"):
            ViewServer(FlightView(), port=first.port).start()


# --- replay -------------------------------------------------------------------------------------
@pytest.fixture
def flight_folder(tmp_path):
    folder = tmp_path / "flight"
    log = FlightLog(folder)
    log.write("header", None, program="groundstation", config={"goal_m": 5.0}, where="simulation")
    log.write("in", 0.0, event="NanoMessage", message=CONFIG)
    names = ["TAKEOFF", "CRUISE", "BRAKE", "DECIDE", "SIDESTEP"]
    prev = "PREFLIGHT"
    for i, name in enumerate(names):
        log.write("log", float(2 * i), what="state", text="", data={"from": prev, "to": name, "why": f"why {i}"})
        prev = name
        log.write("in", float(2 * i) + 0.5, event="Tick", video_frames=i, video_age=0.1)
    img = np.full((36, 64, 3), 90, np.uint8)
    cv2.imwrite(str(folder / "trigger1.png"), img)
    log.write("frame", 5.0, cycle=1, index=1, file="trigger1.png", frame_number=7, measured_cm=150, error_ms=1.0)
    log.write("summary", 9.0, outcome="goal reached", success=True, reason="ok")
    log.close()
    return folder


def test_replay_steps_seeks_and_plays(flight_folder):
    now = [0.0]
    view = FlightView(folder=flight_folder, mode="replay")
    player = ReplayPlayer(flight_folder, view, clock=lambda: now[0])
    assert (player.start, player.end) == (0.0, 9.0)
    assert view.snapshot()["state"]["name"] == "TAKEOFF"
    player.control("next_state")
    assert player.t == 2.0 and view.snapshot()["state"]["name"] == "CRUISE"
    player.control("seek", 7.0)
    assert view.snapshot()["state"]["name"] == "DECIDE" and view.latest_frame() is not None
    assert view.snapshot()["pictures"]["trigger1"]["version"] == 1
    player.control("previous_state")    # to where the current state began
    assert player.t == 6.0 and view.snapshot()["state"]["name"] == "DECIDE"
    player.control("previous_state")    # and from there to the one before
    assert player.t == 4.0 and view.snapshot()["state"]["name"] == "BRAKE"
    player.control("seek", 1.0)   # back: rebuilt from the start
    snap = view.snapshot()
    assert snap["state"]["name"] == "TAKEOFF" and [h["to"] for h in snap["state"]["history"]] == ["TAKEOFF"]
    assert "trigger1" not in snap["pictures"]
    player.control("rate", 2.0)
    player.control("play")
    now[0] += 2.0
    player.advance()
    assert player.t == pytest.approx(5.0) and view.snapshot()["state"]["name"] == "BRAKE"
    now[0] += 100.0
    player.advance()
    assert player.t == 9.0 and not player.playing and view.snapshot()["outcome"]["outcome"] == "goal reached"
    for action, value in (("jump", None), ("seek", "x"), ("seek", None), ("rate", 3.0), (None, None)):
        with pytest.raises(ValueError):
            player.control(action, value)


def test_replay_of_a_folder_that_is_not_a_flight_is_one_clear_error(tmp_path):
    with pytest.raises(GroundStationError, match="not a flight folder"):
        ReplayPlayer(tmp_path, FlightView(folder=tmp_path))
    (tmp_path / "flight.jsonl").write_text("garbage\n{}\n")
    with pytest.raises(GroundStationError, match="not JSON"):
        ReplayPlayer(tmp_path, FlightView(folder=tmp_path))


# --- command-line options ---------------------------------------------------------------------------
def _args(*argv):
    import argparse

    from groundstation.view import add_view_arguments

    p = argparse.ArgumentParser()
    add_view_arguments(p)
    return p.parse_args(list(argv))


def test_view_options():
    from groundstation.view import view_wanted

    assert view_wanted(_args()) and view_wanted(_args("--view", "9000"))
    assert not view_wanted(_args("--no-view")) and not view_wanted(_args(), default=False)
    with pytest.raises(ValueError, match="--no-view"):
        view_wanted(_args("--view", "9000", "--no-view"))
    with pytest.raises(SystemExit):
        _args("--view", "http")


def test_busy_default_port_moves_on_and_a_busy_given_port_is_one_clear_error(capsys):
    import io

    from groundstation.view import DEFAULT_PORT, start_server

    out = io.StringIO()
    try:
        blocker = ViewServer(FlightView(), port=DEFAULT_PORT).start()
    except GroundStationError:
        blocker = None   # someone else holds it already: the same case
    try:
        server = start_server(_args(), FlightView(), out=out)
        try:
            assert server.port != DEFAULT_PORT and f"http://127.0.0.1:{server.port}/" in out.getvalue()
        finally:
            server.stop()
        with pytest.raises(GroundStationError, match=f"{DEFAULT_PORT}.*--view PORT, or --no-view"):
            start_server(_args("--view", str(DEFAULT_PORT)), FlightView(), out=out)
    finally:
        if blocker is not None:
            blocker.stop()


def test_a_tablet_address_gets_a_token_in_the_printed_url():
    import io

    from groundstation.view import start_server

    out = io.StringIO()
    server = start_server(_args("--view", "0", "--view-address", "0.0.0.0"), FlightView(), out=out)
    try:
        assert server.token and f"?token={server.token}" in out.getvalue() and "required" in out.getvalue()
    finally:
        server.stop()


def test_replay_is_served_until_told_to_stop(flight_folder):
    import io
    import urllib.request

    from groundstation.view import serve_replay

    out = io.StringIO()
    seen = {}

    def wait():
        import re

        port = int(re.search(r"127\.0\.0\.1:(\d+)/", out.getvalue()).group(1))
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state") as r:
            seen.update(json.loads(r.read()))

    serve_replay(_args("--view", "0"), flight_folder, out=out, wait=wait)
    assert seen["mode"] == "replay" and seen["replay"]["end"] == 9.0


def test_a_long_path_is_thinned_for_the_page_keeping_its_ends():
    from groundstation.view.model import SENT_PATH_POINTS, _thin

    path = [(i * 0.03, 0.0) for i in range(5000)]
    out = _thin(path)
    assert len(out) == SENT_PATH_POINTS and out[0] == path[0] and out[-1] == path[-1]
    assert _thin(path[:10]) == path[:10]


def test_replay_command_line_refuses_bad_view_arguments_in_one_line(tmp_path, capsys):
    from groundstation.cli import main

    assert main(["replay", str(tmp_path), "--view", "0", "--no-view"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--no-view" in err
    assert main(["replay", str(tmp_path), "--view", "0"]) == 1          # not a flight folder: nothing served
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a flight folder" in err


def test_a_replay_shows_the_logged_attitude_and_link_counters():
    view = FlightView(mode="replay")
    view.record({"t": 2.0, "kind": "attitude", "pitch_deg": -4.5, "roll_deg": 1.25, "yaw_deg": 90.0, "vz": 0.1})
    view.record({"t": 2.0, "kind": "link", "frames_ok": 40, "lost": 2, "crc_errors": 1, "bad_length": 0})
    s = view.snapshot()
    assert (s["nav"]["pitch_deg"], s["nav"]["roll_deg"], s["nav"]["yaw_deg"], s["nav"]["vz"]) == (-4.5, 1.25, 90.0, 0.1)
    assert s["link"]["lost"] == 2 and s["link"]["rejected"] == 1 and s["link"]["rssi_dbm"] is None


def test_the_vision_at_work_from_a_trigger_until_its_frame_or_the_decision(monkeypatch):
    import groundstation.view.model as model

    view = FlightView()
    trigger = {"name": "TRIGGER", "time_ms": 5900, "threshold_cm": 150, "measured_cm": 150, "seq": 70}
    assert not view.vision_working()
    view.record(nano(5.9, index=1, **trigger))
    assert view.vision_working()
    view.record(nano(5.9, index=1, **trigger))          # a copy the link passes on: nothing new
    view.record({"t": 6.3, "kind": "frame", "cycle": 1, "index": 1, "file": "trigger1.png"})
    assert not view.vision_working()                     # frame 1's features are done
    view.record(nano(7.0, index=3, **{**trigger, "time_ms": 7000}))
    view.record({"t": 7.4, "kind": "frame", "cycle": 1, "index": 3, "file": "trigger3.png"})
    assert view.vision_working()                         # frame 3: the decision follows at once
    view.record({"t": 7.6, "kind": "decision", "cycle": 1, "side": "left", "timings_ms": {}})
    assert not view.vision_working()
    view.record(nano(9.0, index=1, **{**trigger, "time_ms": 9000}))
    view.record({"t": 9.0, "kind": "log", "what": "trigger_ignored", "text": "not approaching", "data": {"index": 1}})
    assert not view.vision_working()                     # no frame will be analysed for it
    # the three TRIGGERs before frame 1 is analysed: frame 1 done is not the vision done
    for i, t in ((1, 10.0), (2, 10.5), (3, 11.0)):
        view.record(nano(t, index=i, **{**trigger, "time_ms": int(t * 1000)}))
    view.record({"t": 11.2, "kind": "frame", "cycle": 2, "index": 1, "file": "cycle2_trigger1.png"})
    view.record({"t": 11.4, "kind": "frame", "cycle": 2, "index": 2, "file": "cycle2_trigger2.png"})
    assert view.vision_working()
    view.record({"t": 11.6, "kind": "error", "what": "vision", "text": "no decision"})
    assert not view.vision_working()
    # a record that never comes holds the page for the video's latency and VISION_QUIET_MAX_S at most
    view.set_video_latency(0.4)
    clock = [100.0]
    monkeypatch.setattr(model.time, "monotonic", lambda: clock[0])
    view.record(nano(12.0, index=1, **{**trigger, "time_ms": 12000}))
    assert view.vision_working()
    view.record(nano(12.5, index=2, **{**trigger, "time_ms": 12500}))
    clock[0] += 2.0
    view.record({"t": 14.0, "kind": "frame", "cycle": 3, "index": 1, "file": "cycle3_trigger1.png"})
    clock[0] += 0.4 + model.VISION_QUIET_MAX_S - 0.01   # frame 2's wait counts from frame 1's analysis
    assert view.vision_working()
    clock[0] += 0.02
    assert not view.vision_working()
    replay = FlightView(mode="replay")
    replay.record(nano(5.9, index=1, **trigger))
    assert not replay.vision_working()                   # a replay has no vision at work


def test_late_ticks_are_counted_live_only_and_back_the_video_off_until_they_stop(monkeypatch):
    from groundstation.view import server as server_mod

    def ticks(view, periods):
        t = 0.0
        for p in periods:
            t += p
            view.record({"t": t, "kind": "in", "event": "Tick", "video_frames": 1, "video_age": 0.0})

    live, replay = FlightView(), FlightView(mode="replay")
    for v in (live, replay):
        ticks(v, [0.04] * 20 + [0.07, 0.04, 0.041, 0.059])
    assert live.late_ticks == 1 and replay.late_ticks == 0     # 0.07 s is late, 0.059 s is not (1.5 x 0.04)

    clock = [100.0]
    monkeypatch.setattr(server_mod.time, "monotonic", lambda: clock[0])
    server = ViewServer(live, port=0)
    server._pace_video()
    assert server._video_interval == pytest.approx(server_mod.VIDEO_DRONE_INTERVAL_S * server_mod.VIDEO_BACKOFF)
    for _ in range(20):                                          # more late ticks: down to the slowest
        live.late_ticks += 1
        server._pace_video()
    assert server._video_interval == server_mod.VIDEO_SLOWEST_S and server.counters["video_backoffs"] == 21
    clock[0] += 0.5
    server._pace_video()
    assert server._video_interval == server_mod.VIDEO_SLOWEST_S  # calm for less than VIDEO_CALM_S: unchanged
    for _ in range(200):                                         # calm: back to the drone's rate
        clock[0] += 0.1
        server._pace_video()
    assert server._video_interval == 0.0 and server.counters["video_interval_s"] == 0.0
