"""Replay of a flight folder, and the replay/sim commands' errors (no rig needed)."""

from __future__ import annotations

import json
import sys

import pytest

from groundstation.cli import main
from groundstation.errors import GroundStationError
from groundstation.mission.events import event_to_dict
from groundstation.mission.flightlog import FlightLog
from groundstation.mission.replay import replay

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from test_mission_machine import Script  # noqa: E402


def logged(folder, script: Script) -> FlightLog:
    """Log everything the scripted mission is given and says, as the runner does; returns the log."""
    log = FlightLog(folder)
    log.write("header", None, config=script.m.cfg.as_dict(), vision={})
    real_feed = script.feed

    def feed(event):
        d = event_to_dict(event)
        del d["t"]
        log.write("in", event.t, **d)
        out = real_feed(event)
        for a in out:
            if type(a).__name__ == "LogEvent":
                log.write("log", event.t, what=a.kind, text=a.text, data=a.data)
            if type(a).__name__ == "Finished":
                log.write("summary", event.t, outcome=a.outcome, success=a.success, reason=a.reason)
        return out

    script.feed = feed
    return log


def write_flight(folder, script: Script, seconds: float):
    log = logged(folder, script)
    script.run(seconds)
    log.close()


def test_replay_reproduces_a_logged_flight_exactly(tmp_path):
    s = Script()
    log = logged(tmp_path, s)
    s.boot_and_fly()
    s.run(1.0)
    s.link_up = False          # link lost in the cruise: hover, land
    s.until_state(s.m.state.DONE, 10)
    log.close()
    report = replay(tmp_path)
    assert report.same_flight, report.lines()
    # the LIDAR blind, then the link lost
    assert report.replayed_states == ["TAKEOFF", "CRUISE", "HOLD_LIDAR_CRUISE", "HOLD_LINK", "LAND", "DONE"]
    assert report.logged_outcome == report.replayed_outcome == "landed"
    assert report.ok and report.logged_decisions == {}


def test_replay_reports_a_different_flight(tmp_path):
    s = Script()
    write_flight(tmp_path, s, 6.0)
    path = tmp_path / "flight.jsonl"
    lines = path.read_text().splitlines()
    # drop every navdata sample after take-off: the replayed mission lands for lost navdata
    kept, seen_takeoff = [], False
    for line in lines:
        rec = json.loads(line)
        if rec.get("kind") == "log" and rec.get("data", {}).get("to") == "TAKEOFF":
            seen_takeoff = True
        if seen_takeoff and rec.get("kind") == "in" and rec.get("event") == "NavSample" and rec["t"] > 3.0:
            continue
        kept.append(line)
    path.write_text("\n".join(kept) + "\n")
    report = replay(tmp_path, partial=True)      # 6 s of a flight: no summary
    assert not report.same_flight
    assert "LAND" in report.replayed_states and "LAND" not in report.logged_states
    assert report.lines()[-1] == "RESULT          DIFFERENT"


def test_replay_errors_are_one_clear_line(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope")]) == 1
    assert "is not a flight folder (no such directory)" in capsys.readouterr().err
    assert main(["replay", str(tmp_path)]) == 1
    assert "flight.jsonl is missing" in capsys.readouterr().err
    (tmp_path / "flight.jsonl").write_text('{"kind": "in"}\n')
    assert main(["replay", str(tmp_path)]) == 1
    assert "no header record" in capsys.readouterr().err
    (tmp_path / "flight.jsonl").write_text('{"kind": "header", "config": {}}\nnot json\n{"kind": "in"}\n')
    with pytest.raises(GroundStationError, match="flight.jsonl:2: not JSON"):
        replay(tmp_path)


def test_replay_of_a_truncated_log_is_partial_with_a_warning(tmp_path, capsys):
    s = Script()
    write_flight(tmp_path, s, 6.0)
    path = tmp_path / "flight.jsonl"
    text = path.read_text()
    path.write_text(text[:len(text) // 2 + 7])        # cut in the middle of a line, as a crash would
    # without --partial: refused, one line naming the file, the line and the field
    assert main(["replay", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "flight.jsonl:" in err and "field summary: the log is cut short" in err
    report = replay(tmp_path, partial=True)
    assert report.partial and report.ok
    assert report.replayed_states == report.logged_states and report.logged_states[:1] == ["TAKEOFF"]
    assert main(["replay", "--partial", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "WARNING: the log has no summary: the flight was cut short; partial replay" in out
    assert "same flight as far as the log goes (it was cut short)" in out


HEADER = b'{"kind": "header", "config": {}}\n'
SUMMARY = b'{"kind": "summary", "t": 9, "outcome": "landed"}\n'
TICK = b'{"kind": "in", "event": "Tick", "t": 1.0}\n'


@pytest.mark.parametrize("content, message", [
    (HEADER + b'{"kind": "frame", "index": 1}\n' + SUMMARY, "flight.jsonl:2: field cycle: missing from the frame"),
    (HEADER + b'{"kind": "decision", "cycle": 1}\n' + SUMMARY, "flight.jsonl:2: field side: missing from the decision"),
    (HEADER + b'{"kind": "in", "event": "Tick", "t": "soon"}\n' + SUMMARY, "flight.jsonl:2: field t: 'soon' is not a"),
    (HEADER + b'{"kind": "in", "event": "Warp", "t": 1}\n' + SUMMARY,
     "flight.jsonl:2: field event: unknown event 'Warp' (a 'Warp' event)"),
    (HEADER + b'{"kind": "in", "event": "DecisionResult", "t": 1, "side": "left"}\n' + SUMMARY,
     "flight.jsonl:2: field bearing_deg: missing from DecisionResult"),
    (HEADER + b'{"kind": "in", "event": "NanoMessage", "t": 1, "message": {"name": "SAFETY", "time_ms": 1}}\n'
     + SUMMARY, "flight.jsonl:2: field message.distance_cm: missing from SAFETY"),
    (HEADER + b'{"kind": "in", "event": "NanoMessage", "t": 1, "message": "SAFETY"}\n' + SUMMARY,
     "flight.jsonl:2: field message: expected an object"),
    (b'\xff\xfe\x00 binary\n', "flight.jsonl: not a text file"),
    # the header: a newer version's vision option, vision or config not an object, a bad setting
    (b'{"kind": "header", "config": {}, "vision": {"warp_drive": 3}}\n' + TICK + SUMMARY,
     "flight.jsonl:1: field vision.warp_drive: not an option of this ground station's vision"),
    (b'{"kind": "header", "config": {}, "vision": [1, 2]}\n' + TICK + SUMMARY,
     "flight.jsonl:1: field vision: expected an object of vision options, got list"),
    (b'{"kind": "header", "config": {}, "vision": {"detector": "nope"}}\n' + TICK + SUMMARY,
     "flight.jsonl:1: field vision.detector:"),
    (b'{"kind": "header", "config": "fast"}\n' + TICK + SUMMARY,
     "flight.jsonl:1: field config: expected an object of mission settings, got str"),
    (b'{"kind": "header", "config": {"goal_m": "far"}}\n' + TICK + SUMMARY,
     "flight.jsonl:1: field config.goal_m: 'far' is not a float"),
    (b'{"kind": "header", "config": {"cruise_speed": 9.0}}\n' + TICK + SUMMARY,
     "flight.jsonl:1: field config.cruise_speed:"),
    # a record: data not an object, a state record without its target, bad JSON before the end
    (HEADER + TICK + b'{"kind": "log", "t": 1, "what": "state", "data": [1]}\n' + SUMMARY,
     "flight.jsonl:3: field data: expected an object, got list"),
    (HEADER + TICK + b'{"kind": "log", "t": 1, "what": "state", "data": {}}\n' + SUMMARY,
     "flight.jsonl:3: field data.to: missing from the state record"),
    (HEADER + TICK + b'{"kind": "in", "event": \n' + SUMMARY, "flight.jsonl:3: not JSON"),
    (HEADER + TICK + b'{"kind": "in"\n', "flight.jsonl:3: not JSON"),
    (HEADER + TICK + b'[1, 2]\n' + SUMMARY, "flight.jsonl:3: field kind: missing"),
    # cut short: no summary, or a half-written last line
    (HEADER + TICK, "flight.jsonl:2: field summary: the log is cut short"),
    (HEADER + TICK + b'{"kind": "in", "ev', "flight.jsonl:3: field summary: the log is cut short (line 3 is half"),
    # nothing to compare
    (HEADER, "nothing to compare: the log holds no event and no state change (1 record, the header only)"),
])
def test_replay_of_a_corrupt_log_is_one_clear_line(tmp_path, capsys, content, message):
    (tmp_path / "flight.jsonl").write_bytes(content)
    assert main(["replay", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


def test_replay_of_a_folder_with_frames_but_a_missing_picture(tmp_path, capsys):
    log = FlightLog(tmp_path)
    log.write("header", None, config={}, vision={})
    for i in (1, 2, 3):
        log.write("frame", 1.0, cycle=1, index=i, file=f"trigger{i}.png")
    log.write("decision", 2.0, cycle=1, side="left", confidence=0.9)
    log.write("summary", 3.0, outcome="landed", success=False, reason="")
    log.close()
    assert main(["replay", str(tmp_path)]) == 1
    assert "the frame of trigger 1 (trigger1.png) is missing" in capsys.readouterr().err


def test_fly_refuses_a_bad_port_and_a_bad_detector(capsys):
    assert main(["fly", "--port", "/dev/does-not-exist", "--yes"]) == 1
    assert "/dev/does-not-exist: no such serial port" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:       # a choice, as in analyze: argparse's usage error
        main(["fly", "--port", "loop://", "--detector", "nope", "--yes"])
    assert exc.value.code == 2 and "--detector" in capsys.readouterr().err


def test_trajectory_picture_is_written(tmp_path):
    from groundstation.mission.pictures import trajectory

    path = [(t * 0.1, t * 0.1, 0.0, "CRUISE") for t in range(40)]
    world = {"start": (1.0, 0.0), "goal_x": 6.0,
             "boxes": [{"lo": (4.0, -0.4), "hi": (4.5, 0.4), "role": "frontal"}]}
    out = trajectory(tmp_path / "t.png", path, world=world)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"   # the figure's content: test_mission_export.py


def test_fly_without_a_drone_is_one_line_and_never_takes_off(capsys):
    # loop:// opens (a port where nothing answers); nothing listens on this address
    assert main(["fly", "--port", "loop://", "--address", "127.0.9.251", "--yes"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no navdata from 127.0.9.251" in err and "Wi-Fi" in err


def test_fly_refuses_a_folder_that_holds_a_flight(tmp_path, capsys):
    # (the rig's hilrig-sim the same: hil_tests/tests/test_mission_cli.py)
    (tmp_path / "flight.jsonl").write_text('{"kind": "header"}\n')
    for argv in (["fly", "--port", "loop://", "--yes", "--out", str(tmp_path)],):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "already holds a flight (flight.jsonl): choose another --out folder" in err
    with pytest.raises(GroundStationError, match="already holds a flight"):
        FlightLog(tmp_path)


def test_an_echoed_signed_command_is_written_to_the_log_as_json():
    # a port that echoes (loop://) hands our own signed SET_MODE back: the log must still be JSON
    import json

    from groundstation.mission.events import NanoMessage, event_from_dict, event_to_dict
    from groundstation.protocol import OpMode, SetMode
    from groundstation.protocol._generated import Signature

    msg = SetMode(mode=OpMode.ACTIVE, signature=Signature(link_id=1, timestamp=123456, mac=b"\x01\x02\x03\x04\x05\x06"))
    d = json.loads(json.dumps(event_to_dict(NanoMessage(1.5, msg))))
    assert d["message"]["signature"] == {"link_id": 1, "timestamp": 123456, "mac": "010203040506"}
    back = event_from_dict(d)
    assert back.message.NAME == "SET_MODE" and back.message.mode == OpMode.ACTIVE
