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
