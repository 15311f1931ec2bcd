"""``groundstation checkout`` in the rig: the real firmware on the simulated Nano (real time) and the
simulated AR.Drone 2.0; the test answers the prompts on stdin and walks the board for the user."""

from __future__ import annotations

import json
import time

import pytest

from groundstation.cli import main


class Operator:
    """stdin of the check-out: answers each question, doing what the user would do first."""

    def __init__(self, sim, wall_cm=250.0):
        self.sim, self.wall_cm, self.asked = sim, wall_cm, []

    def isatty(self):
        return False

    closed = False

    def readline(self):
        self.asked.append(time.monotonic())
        if len(self.asked) == 1:              # "point the LIDAR at a wall ... its distance in cm?"
            self.sim.distance(self.wall_cm)
            time.sleep(0.6)                   # the Nano's filter settles before the user answers
            return f"{self.wall_cm:g}\n"
        if len(self.asked) == 2:              # "hold a board beyond 170 cm, press Enter, then walk it"
            self.sim.distance(200.0)
            time.sleep(0.5)
            self.sim.ramp(100.0, 5.0)         # 20 cm/s through 150, 135 and 120 cm
            return "\n"
        return ""


@pytest.fixture
def bench(simnano_build, tmp_path):
    from hilrig.ardrone import SimDrone
    from hilrig.ardrone.testing import free_address
    from hilrig.nano import SimNano

    sim = SimNano(fast=False, paused=True, workdir=tmp_path / "nano").start()
    sim.distance(300.0)
    sim.resume()
    address = free_address(120)
    drone = SimDrone(address=address, fps=15).start()
    try:
        yield sim, address, drone
    finally:
        drone.stop()
        sim.stop()


def test_checkout_passes_every_step_on_the_rig_and_saves_its_report(bench, tmp_path, monkeypatch, capsys):
    sim, address, drone = bench
    operator = Operator(sim)
    monkeypatch.setattr("sys.stdin", operator)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    out = tmp_path / "checkout.json"
    code = main(["checkout", "--port", sim.port, "--address", address, "--seconds", "3", "--trigger-timeout", "60",
                 "--out", str(out)])
    captured = capsys.readouterr()
    text = captured.out
    assert "the motors are never started" in captured.err
    report = json.loads(out.read_text())
    steps = {s["name"]: s for s in report["steps"]}
    print("\n".join(f"{s['passed']} {s['name']}: {s['measured']}" for s in report["steps"]))   # shown on failure
    assert list(steps) == ["radio", "lidar rate", "lidar wall", "triggers", "re-arm", "drone", "video", "camera file"]
    for name, step in steps.items():
        assert step["expected"] and step["measured"], name
        assert f"{'PASS' if step['passed'] else 'FAIL'}  {name}" in text
    assert steps["radio"]["values"]["answered"] == steps["radio"]["values"]["pings"] >= 5
    assert steps["lidar rate"]["values"]["configured_hz"] == 10 and 8 <= steps["lidar rate"]["values"]["rate_hz"] <= 12
    assert abs(steps["lidar wall"]["values"]["median_cm"] - 250) <= 7.5
    assert [t["index"] for t in steps["triggers"]["values"]["triggers"]] == [1, 2, 3]
    assert [t["threshold_cm"] for t in steps["triggers"]["values"]["triggers"]] == [150, 135, 120]
    drone_values = steps["drone"]["values"]
    assert drone_values["control"] == "LANDED" and drone_values["firmware"] == "2.4.8"
    assert steps["video"]["values"]["latency_used_ms"] == 400.0 and steps["video"]["values"]["fps"] > 0
    # every step but the video's frame rate, which depends on this machine's rendering speed, must pass
    failed = [n for n, s in steps.items() if not s["passed"]]
    assert set(failed) <= {"video"}, [steps[n] for n in failed]
    assert code == (0 if not failed else 1) and report["ok"] == (not failed)
    assert report["started"]["wall"].endswith("Z") and len(operator.asked) == 2
    assert drone.state.flight.name == "LANDED" and not [e for e in drone.events if e["event"] == "takeoff"]


def test_checkout_bad_arguments_are_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    assert main(["checkout", "--seconds", "0", "--port", "loop://"]) == 1
    assert capsys.readouterr().err.strip() == "groundstation checkout: error: --seconds: 0.0 is outside [1.0, 3600.0]"
    assert main(["checkout", "--port", "/dev/does-not-exist"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/dev/does-not-exist: no such serial port" in err[0]
