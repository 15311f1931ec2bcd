"""Faults of the simulated drone that a campaign injects (docs/hil.md, "The simulated drone's faults"):
the video stalled or reconnecting, navdata lost, the battery falling low, something in the LIDAR's
beam; and the room's light and the image noise drawn per flight. Lockstep: exact simulated times.
"""

import socket

import numpy as np
import pytest

from hilrig.ardrone import SimDrone
from hilrig.ardrone import navdata as nd
from hilrig.ardrone.scene import Scene
from hilrig.ardrone.dynamics import DroneState
from hilrig.ardrone.testing import RawClient, free_address


@pytest.fixture
def sims():
    made = []

    def make(**kw):
        sim = SimDrone(address=free_address(), lockstep=True, **kw).start()
        made.append(sim)
        return sim
    yield make
    for s in made:
        s.stop()


def test_navdata_lost_sends_nothing_then_resumes_with_the_sequence_gap(sims):
    sim = sims(video=False)
    client = RawClient(sim.config.address)
    client.hello()
    sim.advance(0.5)
    before = client.navdata()
    assert before
    sim.lose_navdata()
    sim.advance(1.0)
    assert client.navdata() == []
    assert sim.stats()["navdata_withheld"] >= 14   # 15 Hz for 1 s
    sim.lose_navdata(False)
    sim.advance(0.3)
    after = client.navdata()
    assert after
    seq = lambda p: int.from_bytes(p[8:12], "little")  # noqa: E731
    assert seq(after[0]) - seq(before[-1]) > 14   # the packets lost were counted: a gap a client can see
    client.close()


def test_a_low_battery_shows_in_navdata_with_the_vbat_low_bit(sims):
    sim = sims(video=False)
    client = RawClient(sim.config.address)
    client.hello()
    sim.set_battery(12.0)
    sim.advance(0.3)
    packets = client.navdata()
    assert packets and all(int.from_bytes(p[4:8], "little") & nd.State.VBAT_LOW for p in packets)
    assert sim.state.battery_pct == pytest.approx(12.0, abs=0.1)
    with pytest.raises(ValueError, match="pct"):
        sim.set_battery(120)
    client.close()


def test_an_intruder_in_the_beam_is_read_by_the_lidar_only(sims):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(1.0)
    sim = sims(video=False, lidar_udp=rx.getsockname()[1], scenario="frontal-1", start_flying=True)

    def readings():
        sim.advance(0.05)
        out = []
        rx.setblocking(False)
        try:
            while True:
                out.append(float(rx.recv(64)))
        except BlockingIOError:
            pass
        return out
    far = readings()
    assert far and min(far) > 100.0
    sim.intrude_lidar(0.40)
    near = readings()
    assert near and all(r == pytest.approx(40.0, abs=0.1) for r in near)
    assert sim.last_lidar_m * 100 > 100.0   # the world's distance, for the pose log's truth
    assert not any(e["event"] == "collision" for e in sim.events)
    sim.intrude_lidar(None)
    assert min(readings()) > 100.0
    with pytest.raises(ValueError, match="distance_m"):
        sim.intrude_lidar(-1.0)
    rx.close()


def test_a_stalled_video_sends_no_frame_and_a_dropped_client_must_reconnect(sims):
    sim = sims(latency_ms=0, scenario="frontal-1")
    client = RawClient(sim.config.address)
    client.connect_video()
    assert sim.wait_video_clients(1)
    sim.advance(0.3)
    assert client.read_video(idle_s=0.3)
    sim.stall_video()
    sim.advance(0.5)
    assert client.read_video(idle_s=0.3) == b""
    assert sim.stats()["frames_stalled"] >= 14
    sim.stall_video(False)
    sim.advance(0.3)
    assert client.read_video(idle_s=0.3)
    assert sim.drop_video_clients() == 1
    sim.advance(0.2)
    assert client.read_video(idle_s=0.3) == b""   # closed: the end of the stream
    assert sim.stats()["video_clients"] == 0
    client.close()


def test_the_light_and_the_noise_change_the_image():
    state = DroneState(x=1.0, y=0.0, z=1.0)
    images = {}
    for light, noise in ((1.0, 0.0), (0.6, 0.0), (1.0, 6.0)):
        scene = Scene.load("frontal-1", light=light, noise_sigma=noise, seed=4)
        images[light, noise] = scene.image(state).astype(float)
    nominal = images[1.0, 0.0]
    assert images[0.6, 0.0].mean() == pytest.approx(0.6 * nominal.mean(), rel=0.08)
    residual = images[1.0, 6.0] - nominal
    assert abs(residual.mean()) < 1.0 and 4.5 < residual.std() < 7.0
    with pytest.raises(ValueError, match="light"):
        Scene.load("frontal-1", light=0.0)
    with pytest.raises(ValueError, match="image_noise"):
        SimDrone(address=free_address(), lockstep=True, video=False, image_noise=-1.0)
    assert np.array_equal(images[1.0, 0.0], Scene.load("frontal-1").image(state).astype(float))
