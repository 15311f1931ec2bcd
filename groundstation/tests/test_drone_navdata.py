"""Navdata: the real capture, corrupted packets, the config handshake, and the UDP client."""

import pathlib
import socket
import struct
import threading
import time

import pytest

from groundstation.drone.navdata import (
    ControlState, DroneState, NavdataError, build_navdata, demo_option, parse_navdata, state_names)
from groundstation.drone.navdata_client import BOOTSTRAP, ConfigHandshake, NavdataClient
from groundstation.errors import DroneError

DATA = pathlib.Path(__file__).parent / "data" / "ardrone"
REAL = (DATA / "navdata.bin").read_bytes()


def test_real_packet_header_and_options():
    nav = parse_navdata(REAL)
    assert len(REAL) == 2120
    assert nav.sequence == 300711
    assert nav.vision_flag == 1
    assert int(nav.state) == 0x4F8000D0
    assert nav.checksum_ok
    assert sorted(nav.options) == list(range(28))  # the full navdata: options 0..27


def test_real_packet_demo_values_are_plausible():
    demo = parse_navdata(REAL).demo
    assert demo.control_state is ControlState.LANDED
    assert demo.battery_percent == 50
    # millidegrees -> degrees: a drone resting on a floor tilts a few degrees at most.
    assert demo.theta_deg == pytest.approx(2.974)
    assert demo.phi_deg == pytest.approx(0.550)
    assert demo.psi_deg == pytest.approx(1.933)
    assert demo.altitude_m == 0.0
    assert abs(demo.vx) < 0.01 and abs(demo.vy) < 0.01 and demo.vz == 0.0


def test_real_packet_state_names():
    names = parse_navdata(REAL).state_names
    assert names == ["ALTITUDE_CONTROL", "COMMAND_ACK", "CAMERA_READY", "PIC_VERSION_OK", "ATCODEC_THREAD_ON",
                     "NAVDATA_THREAD_ON", "VIDEO_THREAD_ON", "ACQUISITION_THREAD_ON", "COM_WATCHDOG"]
    assert not parse_navdata(REAL).has(DroneState.FLYING)
    assert state_names(1 | 1 << 31) == ["FLYING", "EMERGENCY"]


@pytest.mark.parametrize("offset", [0, 5, 17, 100, 1500, 2111])
def test_any_flipped_byte_is_rejected(offset):
    bad = bytearray(REAL)
    bad[offset] ^= 0x40
    with pytest.raises(NavdataError):
        parse_navdata(bytes(bad))


@pytest.mark.parametrize("length", [0, 3, 15, 16, 20, 200, 2111, 2119])
def test_truncated_packets_are_rejected(length):
    with pytest.raises(NavdataError):
        parse_navdata(REAL[:length])


def test_option_with_impossible_size_is_rejected():
    bad = bytearray(REAL)
    struct.pack_into("<H", bad, 18, 2)  # option 0's size field
    with pytest.raises(NavdataError, match="impossible size"):
        parse_navdata(bytes(bad))


def test_errors_are_drone_errors():
    with pytest.raises(DroneError, match="header"):
        parse_navdata(b"\x00" * 24)


def test_bootstrap_packet_without_demo_is_tolerated():
    # The 24-byte packet a drone sends before navdata_demo is set (as seen on the wire).
    packet = bytes.fromhex("88776655d00c804f0100000000000000ffff0800") + struct.pack("<I", 0)
    packet = packet[:20] + struct.pack("<I", sum(packet[:16]))
    nav = parse_navdata(packet)
    assert nav.demo is None and nav.has(DroneState.NAVDATA_BOOTSTRAP) and nav.sequence == 1


def test_build_navdata_round_trip():
    packet = build_navdata(int(DroneState.FLYING | DroneState.NAVDATA_DEMO), 42,
                           [(0, demo_option(control_state=ControlState.HOVERING, battery_percent=77,
                                            theta_deg=-3.5, altitude_m=1.234, vx=0.5))], vision_flag=1)
    nav = parse_navdata(packet)
    assert nav.sequence == 42 and nav.has(DroneState.FLYING)
    assert nav.demo.control_state is ControlState.HOVERING
    assert nav.demo.battery_percent == 77
    assert nav.demo.theta_deg == pytest.approx(-3.5)
    assert nav.demo.altitude_m == pytest.approx(1.234)
    assert nav.demo.vx == pytest.approx(0.5)


def test_short_demo_option_is_rejected():
    with pytest.raises(NavdataError, match="navdata_demo"):
        parse_navdata(build_navdata(0, 1, [(0, bytes(20))]))


def _run(groups):
    return [[b(100) for b in group] for group in groups]


ACK = int(DroneState.COMMAND_ACK)


def test_handshake_config_ack_then_ctrl_then_clear():
    hs = ConfigHandshake()
    ticket = hs.request("general:navdata_demo", "TRUE")
    assert _run(hs.update(0, 0.0)) == [['AT*CONFIG=100,"general:navdata_demo","TRUE"\r']]
    assert hs.update(0, 0.1) == []                    # waiting for the acknowledgement
    assert _run(hs.update(ACK, 0.2)) == [["AT*CTRL=100,5,0\r"]]
    assert not hs.is_done(ticket)
    assert hs.update(ACK, 0.25) == []
    assert hs.update(0, 0.3) == [] and hs.is_done(ticket)


def test_handshake_resends_unacknowledged_config_and_chains_requests():
    hs = ConfigHandshake(ack_timeout=0.5)
    first = hs.request("general:navdata_demo", "TRUE")
    second = hs.request("video:video_channel", 0)
    hs.update(0, 0.0)
    assert _run(hs.update(0, 0.6)) == [['AT*CONFIG=100,"general:navdata_demo","TRUE"\r']]
    assert hs.retries == 1
    hs.update(ACK, 0.7)
    # Clearing the first acknowledgement starts the second config at once.
    assert _run(hs.update(0, 0.8)) == [['AT*CONFIG=100,"video:video_channel","0"\r']]
    assert hs.is_done(first) and not hs.is_done(second)


def test_handshake_clears_a_stale_ack_first_and_uses_config_ids():
    hs = ConfigHandshake(ids=("s1", "u1", "a1"))
    ticket = hs.request("general:navdata_demo", "TRUE")
    assert _run(hs.update(ACK, 0.0)) == [["AT*CTRL=100,5,0\r"]]
    # The session is selected first: its three ids, each acknowledged, then the caller's config.
    sent = []
    state, now = 0, 0.1
    while not hs.is_done(ticket) and now < 5.0:
        for group in _run(hs.update(state, now)):
            sent.append(group)
            state = ACK if group[-1].startswith("AT*CONFIG=") else 0  # the drone acknowledges, CTRL clears
        now += 0.05
    configs = [g for g in sent if g[-1].startswith("AT*CONFIG=")]
    ids = 'AT*CONFIG_IDS=100,"s1","u1","a1"\r'
    assert configs == [[ids, 'AT*CONFIG=100,"custom:session_id","s1"\r'],
                       [ids, 'AT*CONFIG=100,"custom:profile_id","u1"\r'],
                       [ids, 'AT*CONFIG=100,"custom:application_id","a1"\r'],
                       [ids, 'AT*CONFIG=100,"general:navdata_demo","TRUE"\r']]
    assert hs.is_done(ticket)


class FakeNavdataDrone:
    """A drone's navdata side: bootstrap packets until navdata_demo is configured and acknowledged."""

    def __init__(self, address="127.0.0.1", nav_port=0, at_port=0):
        self.nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav.bind((address, nav_port))
        self.nav.settimeout(0.05)
        self.at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.at.bind((address, at_port))
        self.at.settimeout(0.05)
        self.client = None
        self.bootstraps = 0
        self.demo = False
        self.ack = False
        self.lines = []
        self.silent = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        seq, last = 0, 0.0
        while not self.stop.is_set():
            try:
                data, peer = self.nav.recvfrom(64)
                if data == BOOTSTRAP:
                    self.client = peer
                    self.bootstraps += 1
            except socket.timeout:
                pass
            try:
                data, _ = self.at.recvfrom(2048)
                for line in data.decode().split("\r"):
                    if line:
                        self.lines.append(line)
                    if line.startswith('AT*CONFIG=') and '"general:navdata_demo","TRUE"' in line:
                        self.demo, self.ack = True, True
                    if line.startswith("AT*CTRL=") and line.endswith(",5,0"):
                        self.ack = False
            except socket.timeout:
                pass
            if self.client and not self.silent.is_set() and time.monotonic() - last > 0.03:
                last = time.monotonic()
                seq += 1
                state = DroneState.ACQUISITION_THREAD_ON | (DroneState.COMMAND_ACK if self.ack else 0)
                if self.demo:
                    packet = build_navdata(int(state | DroneState.NAVDATA_DEMO), seq, [(0, demo_option(battery_percent=88))])
                else:
                    packet = build_navdata(int(state | DroneState.NAVDATA_BOOTSTRAP), seq)
                self.nav.sendto(packet, self.client)
                self.nav.sendto(b"\x88\x77\x66\x55garbage", self.client)  # must be counted, not crash

    def close(self):
        self.stop.set()
        self.thread.join(2)
        self.nav.close()
        self.at.close()


def test_navdata_client_bootstraps_configures_demo_and_recovers_from_silence():
    from groundstation.drone.sender import AtSender, CommandState, UdpCommandTransport

    drone = FakeNavdataDrone()
    state = CommandState()
    sender = AtSender(UdpCommandTransport("127.0.0.1", drone.at.getsockname()[1]), state).start()
    client = NavdataClient("127.0.0.1", drone.nav.getsockname()[1], on_state=state.on_state,
                           send_commands=state.send_once, silence=0.4)
    ticket = client.handshake.request("general:navdata_demo", "TRUE")
    client.start()
    try:
        nav = client.wait(lambda n: n.demo is not None and not n.has(DroneState.COMMAND_ACK), timeout=5.0)
        assert nav is not None, f"no demo navdata; drone saw {drone.lines[-5:]}"
        assert nav.demo.battery_percent == 88
        assert client.handshake.is_done(ticket)
        assert any(line.startswith("AT*CTRL=") and line.endswith(",5,0") for line in drone.lines)
        assert client.stats["bad_packets"] > 0 and client.stats["demo_packets"] > 0
        # The drone goes quiet: the client must bootstrap again.
        before = drone.bootstraps
        drone.silent.set()
        time.sleep(1.0)
        drone.silent.clear()
        assert drone.bootstraps > before
        assert client.wait(lambda n: n.sequence > nav.sequence, timeout=2.0) is not None
    finally:
        client.stop()
        sender.stop()
        sender.transport.close()
        drone.close()


def _drone_on_standard_ports():
    """A fake drone on 5554/5556 of a free loopback address (other suites use 127.0.6.x, 127.0.7.x)."""
    for host in range(1, 255):
        try:
            return FakeNavdataDrone(f"127.0.42.{host}", 5554, 5556)
        except OSError:
            continue
    raise RuntimeError("no free 127.0.42.x address")


def test_cli_status_configures_demo_without_flight_commands(capsys):
    from groundstation.cli import main as cli_main

    drone = _drone_on_standard_ports()
    address = drone.nav.getsockname()[0]
    try:
        assert cli_main(["drone", "status", "--address", address, "--timeout", "3"]) == 0
    finally:
        drone.close()
    out = capsys.readouterr().out
    assert "battery      88 %" in out and "control      LANDED" in out
    assert not any(line.startswith(("AT*REF", "AT*PCMD")) for line in drone.lines), "status must stay passive"
    assert any(line.startswith("AT*CTRL=") and line.endswith(",5,0") for line in drone.lines)


def test_cli_status_without_drone_is_one_line(capsys):
    from groundstation.cli import main as cli_main

    assert cli_main(["drone", "status", "--address", "127.0.42.254", "--timeout", "0.3"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["groundstation drone: error: no navdata from 127.0.42.254:5554 within 0.3 s"]


def test_cli_status_json(capsys):
    import json

    from groundstation.cli import main as cli_main

    drone = _drone_on_standard_ports()
    address = drone.nav.getsockname()[0]
    try:
        assert cli_main(["drone", "status", "--address", address, "--timeout", "3", "--json"]) == 0
    finally:
        drone.close()
    d = json.loads(capsys.readouterr().out)
    assert d["address"] == address and d["demo"]["battery_percent"] == 88 and d["demo"]["control"] == "LANDED"
    assert d["wall"].endswith("Z") and d["mission_t"] is None and isinstance(d["state_names"], list)
