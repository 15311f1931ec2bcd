"""The simulated drone in a process of its own (``hilrig.ardrone.process``): the true pose from shared
memory, the faults and read-outs over its pipe, a bad option as one line, and the rig wired with it."""

from __future__ import annotations

import socket
import time

import pytest

from groundstation.errors import GroundStationError
from hilrig.ardrone.process import SimDroneProcess
from hilrig.ardrone.testing import free_address
from hilrig.closedloop import ClosedLoop
from hilrig.world import load_scenario


def test_the_drone_in_its_own_process_answers_like_the_one_in_this_one():
    sc = load_scenario("side-1-left-d0")
    lidar = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lidar.bind(("127.0.0.1", 0))
    lidar.settimeout(10.0)
    drone = SimDroneProcess(address=free_address(first=200), scenario="side-1-left-d0", video=False,
                            lidar_udp=lidar.getsockname()[1])
    try:
        drone.start()
        assert drone.start_event["event"] == "start" and drone.start_event["scene"]
        cm = float(lidar.recv(64).decode())            # the LIDAR's true distance goes out as before
        deadline = time.monotonic() + 5.0
        while drone.last_lidar_m is None and time.monotonic() < deadline:
            time.sleep(0.01)
        x, y, z, lidar_m = drone.pose()
        assert (x, y) == pytest.approx((sc.start.x, sc.start.y), abs=1e-6) and z == pytest.approx(0.0, abs=1e-6)
        assert lidar_m == pytest.approx(cm / 100.0, abs=0.05)
        assert drone.state.x == pytest.approx(sc.start.x)
        drone.intrude_lidar(0.3)
        assert any(e.get("what") == "lidar_intruder" and e.get("distance_m") == 0.3 for e in drone.events)
        with pytest.raises(ValueError, match="battery level"):
            drone.set_battery(150.0)              # the simulator's own check, through the pipe
        assert drone.stats()["lidar_sent"] > 0 and drone.failure is None
    finally:
        drone.stop()
        lidar.close()
    drone.stop()                                   # twice is safe
    with pytest.raises(GroundStationError, match="not running"):
        drone.stats()


def test_a_drone_that_cannot_start_is_one_line():
    drone = SimDroneProcess(address=free_address(first=200), scenario="no-such-scene", video=False)
    with pytest.raises(GroundStationError) as info:
        drone.start()
    assert "\n" not in str(info.value) and "no-such-scene" in str(info.value)
    drone.stop()


def test_the_rig_with_the_drone_in_its_own_process_gives_the_truth(tmp_path):
    with ClosedLoop("frontal-1", workdir=tmp_path, drone_process=True, drone_options={"video": False}) as rig:
        sc = rig.scenario
        deadline = time.monotonic() + 5.0
        while rig.truth()["lidar_m"] is None and time.monotonic() < deadline:
            time.sleep(0.01)
        truth = rig.truth()
        assert (truth["x"], truth["y"]) == pytest.approx((sc.start.x, sc.start.y), abs=1e-3)
        # the LIDAR looks along the way at the frontal box's face, at the start height the floor's far end
        assert truth["lidar_m"] is not None and 0.3 < truth["lidar_m"] < 20.0
        assert rig.drone.state.x == pytest.approx(truth["x"], abs=1e-3)   # the same drone over the pipe
        assert rig.collisions() == []
    assert (tmp_path / "sim_drone.jsonl").exists()
