"""``groundstation ports`` and the port chosen when none is given, with a faked list_ports.comports()."""

from __future__ import annotations

import json
import types

import pytest

from groundstation import ports
from groundstation.cli import main
from groundstation.errors import LinkError


def info(device, vid=None, pid=None, manufacturer=None, product=None, serial_number=None, description="n/a"):
    return types.SimpleNamespace(device=device, vid=vid, pid=pid, manufacturer=manufacturer, product=product,
                                 serial_number=serial_number, description=description)


BUILTIN = info("/dev/ttyS0")
FTDI = info("/dev/ttyUSB0", 0x0403, 0x6015, "FTDI", "FT231X USB UART", "DN01ABCD")
CH340 = info("/dev/ttyUSB1", 0x1A86, 0x7523, None, "USB Serial", None)
DIGI = info("/dev/ttyUSB2", 0x1234, 0x0001, "Digi International", "XBIB-U-DEV", "X1")
MOUSE_SERIAL = info("/dev/ttyACM0", 0x2341, 0x0043, "Arduino (www.arduino.cc)", "Uno", "7")


@pytest.fixture
def fake(monkeypatch):
    state = {"ports": [], "denied": set()}
    monkeypatch.setattr(ports, "_default_comports", lambda: state["ports"])
    monkeypatch.setattr(ports.os, "access", lambda path, mode: path not in state["denied"])
    return state


def test_the_usual_chips_and_digi_are_marked_and_come_first(fake):
    fake["ports"] = [BUILTIN, MOUSE_SERIAL, CH340, FTDI, DIGI]
    listed = ports.list_serial_ports()
    assert [p.device for p in listed] == ["/dev/ttyUSB0", "/dev/ttyUSB1", "/dev/ttyUSB2", "/dev/ttyACM0", "/dev/ttyS0"]
    assert [p.chip for p in listed] == ["FTDI FT231X", "WCH CH340", "Digi", "", ""]
    assert listed[0].usb_id == "0403:6015" and listed[0].serial_number == "DN01ABCD"
    assert listed[-1].description == "" and listed[-1].usb_id == ""           # pyserial's "n/a" is no text
    for vid_pid in ((0x0403, 0x6001), (0x10C4, 0xEA60), (0x067B, 0x2303)):
        assert ports.list_serial_ports(comports=lambda: [info("/dev/x", *vid_pid)])[0].likely_xbee


def test_ports_command_lists_usb_ids_and_the_dialout_hint(fake, capsys):
    fake["ports"] = [BUILTIN, FTDI]
    fake["denied"] = {"/dev/ttyUSB0"}
    assert main(["ports"]) == 0
    out = capsys.readouterr().out
    assert "/dev/ttyUSB0  0403:6015  FTDI, FT231X USB UART, serial DN01ABCD  <- likely the XBee (FTDI FT231X)" in out
    assert "dialout" in out and "/dev/ttyS0" in out
    assert main(["ports", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert rows[0]["usb_id"] == "0403:6015" and rows[0]["likely_xbee"] and not rows[0]["accessible"]
    fake["ports"] = []
    assert main(["ports"]) == 0
    assert "no serial port found" in capsys.readouterr().out


def test_choose_port_takes_the_one_candidate_or_lists_them(fake):
    assert ports.choose_port("/dev/ttyUSB9") == "/dev/ttyUSB9"                # given: no listing at all
    fake["ports"] = [BUILTIN, FTDI]
    assert ports.choose_port(None) == "/dev/ttyUSB0"
    fake["ports"] = [BUILTIN, FTDI, CH340]
    with pytest.raises(LinkError, match=r"2 likely XBee adapters among the serial ports, give --port: "
                                        r"/dev/ttyUSB0 .*; /dev/ttyUSB1"):
        ports.choose_port(None)
    fake["ports"] = [BUILTIN]
    with pytest.raises(LinkError, match="no likely XBee adapter among the serial ports, give --port: /dev/ttyS0"):
        ports.choose_port(None)
    fake["ports"] = []
    with pytest.raises(LinkError, match="no serial port found: plug the XBee adapter in"):
        ports.choose_port(None)
    fake["ports"] = [FTDI]
    fake["denied"] = {"/dev/ttyUSB0"}
    with pytest.raises(LinkError, match=r"you may not open /dev/ttyUSB0: .*usermod -aG dialout"):
        ports.choose_port(None)


def test_listen_and_fly_use_the_one_candidate_or_ask_for_port(fake, capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    fake["ports"] = [FTDI, CH340]
    for argv in (["listen"], ["ping"], ["mode", "active"], ["fly", "--yes"]):
        assert main(argv) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "2 likely XBee adapters" in err[0] and "give --port" in err[0], (argv, err)
    fake["ports"] = [FTDI]
    opened = []

    class FakeLink:
        def __init__(self, port, **kw):
            opened.append(port)
            raise LinkError(f"cannot open {port}: faked")

    monkeypatch.setattr("groundstation.link.Link", FakeLink)
    monkeypatch.setattr("groundstation.commands.link.check_port_exists", lambda port: None)
    assert main(["listen"]) == 1
    assert opened == ["/dev/ttyUSB0"] and "cannot open /dev/ttyUSB0: faked" in capsys.readouterr().err


def test_pick_prints_only_the_device(fake, capsys):
    fake["ports"] = [BUILTIN, CH340]
    assert main(["ports", "--pick"]) == 0
    assert capsys.readouterr().out == "/dev/ttyUSB1\n"
    fake["ports"] = [BUILTIN]
    assert main(["ports", "--pick"]) == 1
    assert "give PORT=... (or --port)" in capsys.readouterr().err


def test_a_missing_device_lists_the_ports_there_are(fake, capsys):
    fake["ports"] = [BUILTIN, FTDI]
    assert main(["listen", "--port", "/dev/does-not-exist"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["groundstation listen: error: /dev/does-not-exist: no such serial port (present: /dev/ttyUSB0 "
                   "(likely the XBee), /dev/ttyS0; see groundstation ports)"]
