"""The Nano's configuration is the truth, in the rig: the real firmware on simnano configured through
``groundstation config`` (saved in its EEPROM), then flown by the ground station's runner."""

from __future__ import annotations

import json
import sys

import pytest

from groundstation import cli
from groundstation.protocol import SetConfig
from hilrig.nano import Profile

SCENARIO = "side-1-left-d0"   # frontal obstacle, side obstacle on its left: only the right is free

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from test_mission_closedloop import approach_images, fake_runner  # noqa: E402,F401 (a fixture)


def _records(folder):
    with open(folder / "flight.jsonl", encoding="utf-8") as f:
        return [json.loads(line) for line in f]


def _states(records):
    return [r["data"]["to"] for r in records if r["kind"] == "log" and r.get("what") == "state"]


@pytest.fixture(scope="module")
def high_flight(tmp_path_factory):
    """200/185/170 cm set with ``groundstation config`` on the simulated Nano, then a flight whose first
    approach is broken (the LIDAR blind just before 200 cm: TRIGGER 1 comes late)."""
    from hilrig.closedloop import blind_lidar, fly
    from hilrig.nano import Flight, build

    build()
    work = tmp_path_factory.mktemp("high")
    eeprom = work / "eeprom.bin"
    nano = Flight(profile=Profile().distance(0, 400), eeprom=eeprom, workdir=work / "config")
    try:
        nano.link.close()          # the command opens the port itself (exclusively)
        nano.sim.resume()
        assert cli.main(["config", nano.sim.port, "--thresholds", "200", "185", "170"]) == 0
    finally:
        nano.close()
    # Half speed: the hook blinds the LIDAR from a thread polling in wall time, 8 cm (0.27 s at 0.3 m/s)
    # before T1; in real time a busy ground-station process can miss that window (seen once in a full run).
    return fly(SCENARIO, work / "flight", speed=0.5, max_seconds=200.0, nano_options={"eeprom": eeprom},
               on_runner=blind_lidar(208.0))


@pytest.mark.long_flights
def test_a_nano_at_200_185_170_backs_off_to_its_own_rearm_distance_and_approaches_again(high_flight):
    records = _records(high_flight.folder)
    configs = [r["data"] for r in records if r["kind"] == "log" and r.get("what") == "nano_config"]
    assert configs and (configs[-1]["threshold1_cm"], configs[-1]["threshold3_cm"]) == (200, 170)
    # (a HOLD_VIDEO or HOLD_LIDAR_* on a loaded machine hovers and resumes: not part of the story)
    states = []
    for state in _states(records):
        if not state.startswith("HOLD_") and state != (states[-1] if states else None):
            states.append(state)
    assert states[:6] == ["TAKEOFF", "CRUISE", "BRAKE_FOR_RETRY", "BACKOFF_RETRY", "REARM", "CRUISE"], states
    backoff = next(r["data"]["why"] for r in records if r["kind"] == "log" and r.get("what") == "state"
                   and r["data"]["to"] == "BACKOFF_RETRY")
    assert "back off to 215 cm" in backoff                       # 200 + 3 + 12, not the factory 165
    rearm = next(r["data"]["why"] for r in records if r["kind"] == "log" and r.get("what") == "state"
                 and r["data"]["to"] == "REARM")
    assert int(rearm.split("the LIDAR reads ")[1].split(" cm")[0]) >= 215
    triggers = [r["data"] for r in records if r["kind"] == "log" and r.get("what") == "trigger"]
    second = [t for t in triggers if t["cycle"] == 2]
    assert [t["threshold_cm"] for t in second] == [200, 185, 170]   # the re-armed Nano saw the whole approach
    assert "BRAKE_FOR_DECISION" in states[6:]
    assert high_flight.finished.success and not high_flight.checks["collisions"], high_flight.checks


def test_a_nano_at_150_148_120_is_refused_before_take_off(tmp_path):
    from hilrig.closedloop import fly
    from hilrig.nano import Flight, build

    build()
    eeprom = tmp_path / "eeprom.bin"
    # the firmware takes it with no hysteresis (an older ground station could have set it); ours refuses
    assert cli.main(["config", str(tmp_path / "ttyNONE"), "--thresholds", "150", "148", "120"]) == 1
    nano = Flight(profile=Profile().distance(0, 400), eeprom=eeprom, workdir=tmp_path / "config")
    try:
        nano.command(SetConfig(threshold1_cm=150, threshold2_cm=148, threshold3_cm=120, hysteresis_cm=0,
                               safety_cm=60, distance_rate_hz=10))
        nano.run(0.2)
    finally:
        nano.close()
    result = fly(SCENARIO, tmp_path / "flight", max_seconds=60.0, nano_options={"eeprom": eeprom})
    assert result.finished.outcome == "preflight failed" and not result.finished.success
    assert result.finished.reason.startswith("thresholds 150 148 120 cm: T1-T2 is 2 cm and T2-T3 is 28 cm apart")
    assert "\n" not in result.finished.reason
    assert _states(_records(tmp_path / "flight")) == ["DONE"]
    assert not [r for r in _records(tmp_path / "flight") if r["kind"] == "out" and r.get("command") == "takeoff"]


def test_the_runner_with_a_fake_nano_at_200_185_170_backs_off_to_215_cm_and_approaches_again(tmp_path,
                                                                                            approach_images):
    # the fake world (fake link and drone, real rendered frames, the real vision), less at the mercy of a
    # loaded machine than the rig: the first approach is blind between 212 and 178 cm, so TRIGGER 1 and
    # 2 come late and bunched
    world, runner = fake_runner(tmp_path, approach_images)
    world.obstacle_x = 3.5
    world.thresholds = (200, 185, 170)
    world.glance = (212.0, 178.0)
    finished = runner.run(max_seconds=60)
    records = _records(tmp_path / "flight")
    states = _states(records)
    assert states[:7] == ["TAKEOFF", "CRUISE", "BRAKE_FOR_RETRY", "BACKOFF_RETRY", "REARM", "CRUISE",
                          "BRAKE_FOR_DECISION"], states
    whys = [r["data"]["why"] for r in records if r["kind"] == "log" and r.get("what") == "state"]
    assert "back off to 215 cm" in whys[3] and int(whys[4].split("reads ")[1].split(" cm")[0]) >= 215
    triggers = [(t["cycle"], t["threshold_cm"]) for t in (r["data"] for r in records
                                                           if r["kind"] == "log" and r.get("what") == "trigger")]
    assert [th for cycle, th in triggers if cycle == 2] == [200, 185, 170]
    assert finished.success, finished
