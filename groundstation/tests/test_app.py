"""The composition root: every check before a device or the disk is touched; the parts it wires."""

import dataclasses

import pytest

from groundstation.app import Devices, FlightConfig, build_flight, check_flight_config
from groundstation.clock import FlightClock
from groundstation.errors import GroundStationError
from groundstation.mission import MissionConfig


def test_build_flight_wires_the_parts_on_the_clock_it_is_given(tmp_path):
    class Half(FlightClock):
        rate = 0.5

    flight = build_flight(FlightConfig(out_dir=tmp_path / "f", vision={"detector": "orb"}),
                          Devices(port="loop://", drone_address="127.0.0.1", video_latency_s=0.8,
                                  drone_ports={"video_port": 6555}), Half())
    assert flight.link.session.clock.rate == 0.5 and flight.drone.selector.clock.estimator.rate == 0.5
    assert flight.drone.ports["video"] == 6555 and flight.drone.selector.latency == 0.8
    assert flight.link.transport.baudrate == 57600
    assert flight.analyzer.detector == "orb"
    assert not (tmp_path / "f").exists()               # nothing written before open()/run()
    with pytest.raises(GroundStationError, match="not open"):
        flight.run()


@pytest.mark.parametrize("config,devices,needle", [
    (FlightConfig(mission=dataclasses.replace(MissionConfig(), cruise_speed=-1.0)), Devices(port="loop://"), "cruise"),
    (FlightConfig(vision={"detector": "nope"}), Devices(port="loop://"), "detector"),
    (FlightConfig(control_hz=0), Devices(port="loop://"), "control_hz"),
    (FlightConfig(), Devices(port=""), "port"),
    (FlightConfig(), Devices(port=42), "port"),
    (FlightConfig(), Devices(port="loop://", baudrate=0), "baudrate"),
    (FlightConfig(), Devices(port="loop://", drone_address="not an address!"), "drone_address"),
    (FlightConfig(), Devices(port="loop://", video_latency_s=12), "video_latency_s"),
    (FlightConfig(), Devices(port="loop://", drone_ports={"telnet": 23}), "drone_ports"),
    (FlightConfig(), Devices(port="loop://", on_link_open=3), "on_link_open"),
    ("nope", Devices(port="loop://"), "config"),
])
def test_a_bad_value_is_named_before_anything_is_created(tmp_path, config, devices, needle):
    if isinstance(config, FlightConfig):
        config.out_dir = tmp_path / "f"
    with pytest.raises(ValueError, match=needle):
        build_flight(config, devices, FlightClock())
    assert not (tmp_path / "f").exists()


def test_a_folder_that_holds_a_flight_is_refused(tmp_path):
    (tmp_path / "flight.jsonl").write_text('{"kind": "header"}\n')
    with pytest.raises(GroundStationError, match="already holds a flight"):
        check_flight_config(FlightConfig(out_dir=tmp_path))


def test_a_clock_without_the_interface_is_refused(tmp_path):
    with pytest.raises(ValueError, match="clock"):
        build_flight(FlightConfig(out_dir=tmp_path / "f"), Devices(port="loop://"), object())
