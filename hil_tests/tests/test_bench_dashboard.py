"""The dashboard benchmark's own parts, without flying: its arguments and its decision meter."""

from __future__ import annotations

import time

import pytest

from hilrig.bench import dashboard


@pytest.mark.parametrize("args, expected", [
    (["--pairs", "0"], "--pairs must be at least 1"),
    (["--speed", "9"], "--speed must be within"),
    (["--stop-after", "-1"], "--stop-after must be within"),
])
def test_bad_arguments_are_one_line(args, expected, capsys):
    assert dashboard.main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0]


class _Analyzer:
    def __init__(self):
        self.added = []

    def add(self, frame, index, lidar_cm=None):
        self.added.append(index)
        if index == 3:
            _spin(0.05)

    def decide(self):
        _spin(0.05)
        time.sleep(0.05)   # off the CPU: wall time, not CPU time
        return "decision"


def _spin(seconds):
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


def test_the_meter_measures_frame_3_and_the_decision_in_wall_and_cpu_time():
    analyzer = _Analyzer()
    meter = dashboard.VisionMeter(analyzer)
    for index in (1, 2, 3):
        analyzer.add(None, index, 150.0)
    assert analyzer.decide() == "decision" and analyzer.added == [1, 2, 3]
    [d] = meter.decisions
    assert 90 <= d["cpu_ms"] < 150            # the two 50 ms of work, not the 50 ms asleep
    assert d["wall_ms"] >= d["cpu_ms"] + 45
    assert d["queue_ms"] >= 0


def test_the_reference_decision_analyses_the_flights_three_frames_again(tmp_path):
    import json
    import pathlib
    import shutil

    data = pathlib.Path(__file__).resolve().parents[2] / "groundstation" / "tests" / "data" / "vision"
    lines = [{"t": None, "kind": "header", "vision": {"method": "paper"}}]
    for i, cm in ((1, 150), (2, 135), (3, 120)):
        shutil.copy(data / f"side1_left_d0_{i}.png", tmp_path / f"trigger{i}.png")
        lines.append({"t": float(i), "kind": "frame", "cycle": 1, "index": i, "measured_cm": cm,
                      "file": f"trigger{i}.png"})
    (tmp_path / "flight.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    ref = dashboard.reference_decision(tmp_path, repeats=1)
    assert ref["cpu_ms"] > 0 and ref["wall_ms"] > 0
    (tmp_path / "flight.jsonl").write_text(json.dumps(lines[0]) + "\n")
    assert dashboard.reference_decision(tmp_path) is None      # no three frames: nothing to compare with


def test_the_report_compares_medians_of_alternating_pairs(monkeypatch, capsys):
    import hilrig.bench

    order, recorded = [], {}

    def fake_flight(scenario, folder, *, speed, browser=None, shots=None, stop_after=None, in_thread=False,
                    drone_process=False):
        cond = "thread" if in_thread else "open" if browser is not None else "closed"
        order.append(cond)
        n = len(order)
        cpu = 150.0 if cond == "closed" else 153.0
        return {"ok": True, "outcome": "landed", "wall_s": 40.0, "cpu_s": 12.0, "after_frame3_ms": [300.0],
                "vision": [{"wall_ms": 300.0 + n, "cpu_ms": cpu, "thread_ms": 120.0, "queue_ms": 10.0,
                            "probe": (True, True)}],
                "reference": {"wall_ms": 200.0, "cpu_ms": 150.0, "queue_ms": 0.0}, "periods_ms": [40.0, 41.0, 39.0],
                "frames_drawn": 10 if cond == "open" else 0, "busy_seen": 1,
                "server": {"frames_sent": 10 if cond == "open" else 0, "frames_encoded": 10, "encode_s": 0.02,
                           "states_sent": 5, "quiet_s": 1.0},
                "server_cpu_s": 0.4, "side_cpu_s": 0.01, "published": 10, "video": (600, 40.0),
                "runner_wait_ms": 0.2, "browser_cpu_s": 4.0 if cond == "open" else 0.0,
                "runner_wait_per_tick_ms": 0.3, "wake_late_ms": [0.5, 3.0] if n % 2 else [0.5, 0.5]}

    monkeypatch.setattr(dashboard, "fly_once", fake_flight)
    monkeypatch.setattr(hilrig.bench, "record", lambda name, command, text: recorded.update(text=text))
    assert dashboard.main(["--pairs", "2"]) == 0
    assert order == ["closed", "open", "open", "closed"]      # the order alternates from pair to pair
    text = recorded["text"]
    assert "decision CPU yes" in text and "+2.0 % CPU time" in text
    assert "| closed (served, no browser) | 2 (2) |" in text and "2 of 2" in text
    assert "| 15.0 (15.0-15.0) / 0.2 (0.2-0.2) |" in text and "| 15.0 (15.0-15.0) / 0.0 (0.0-0.0) |" in text    # frames a second: the drone's / sent
    # lateness after the sleep: flights 1 and 3 (closed, open) late once by 3 ms, flights 2 and 4 never
    assert "| closed (served, no browser) | 1.12 (0.50-1.75) | 1.8 (0.5-3.0) | 25.0 (0.0-50.0) | 0.30 (0.30-0.30) |" in text
    assert "Relative to the tick period (40.00 ms), open vs closed: tick jitter (sd) +0.00 %" in text
    # A/A: closed flight 1 (pair 0) against closed flight 4 (pair 1)
    assert "A/A" in text and "the loop's lateness after its sleep -71.4 %" in text
    order.clear()
    assert dashboard.main(["--pairs", "2", "--with-thread"]) == 0
    assert order == ["closed", "open", "thread", "open", "thread", "closed"]   # rotated from group to group
    assert "server on a thread of the flight's process vs closed" in recorded["text"]


def test_a_flight_that_never_got_going_is_reported_not_a_traceback(monkeypatch, capsys):
    import hilrig.bench

    def fake_flight(scenario, folder, *, speed, browser=None, shots=None, stop_after=None, in_thread=False,
                    drone_process=False):
        return {"ok": False, "outcome": "preflight failed", "wall_s": 5.0, "cpu_s": 1.0, "after_frame3_ms": [],
                "vision": [], "reference": None, "periods_ms": [], "frames_drawn": 0, "busy_seen": 0, "server": {},
                "server_cpu_s": None, "side_cpu_s": None, "published": 0, "video": None, "runner_wait_ms": None,
                "browser_cpu_s": 0.0, "runner_wait_per_tick_ms": None, "wake_late_ms": []}

    monkeypatch.setattr(dashboard, "fly_once", fake_flight)
    monkeypatch.setattr(hilrig.bench, "record", lambda name, command, text: None)
    assert dashboard.main(["--pairs", "1"]) == 1           # not decided: the run says so in its status
    out = capsys.readouterr().out
    assert "preflight failed" in out and "| closed (served, no browser) | 1 (0) |" in out
