"""``groundstation xbee setup|status`` against simulated XBee-PRO S1 radios on ptys (hilrig.xbee).

The radios get a 50 ms guard time (GT 0x32) instead of the factory 1 s, and the commands are told
so with ``--guard-time``: the exchange is the same, only shorter.
"""

import threading
import time

import pytest

from groundstation.cli import main
from hilrig.xbee import Air, SimXBee, XBeeModel

GT_MS = 50
FAST = ["--guard-time", str(GT_MS / 1000)]


def radio(**options):
    return XBeeModel(guard_time_ms=GT_MS, **options)


def run(capsys, *argv):
    code = main(["xbee", *argv, *FAST])
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("groundstation xbee: error:"), err
    return lines[0]


def assert_link_ready(model, name, key=None):
    stored = model.stored.numbers
    assert stored["CH"] == 0x0F and stored["BD"] == 6 and stored["AP"] == 0 and stored["EE"] == 1
    assert model.stored.node_name == name and model.stored.key != 0
    assert model.active.numbers == stored and not model.command_mode  # applied, back in data mode
    if key is not None:
        assert model.stored.key == key
    return model.stored.key


def test_setup_both_radios_on_two_ports_then_status(capsys):
    first, second = radio(baud=9600), radio(baud=57600, serial_number=0x0013A20040FFEE01)
    with SimXBee(first) as a, SimXBee(second) as b:
        Air(a, b)
        code, out, err = run(capsys, "setup", "--port", a.port, "--second-port", b.port, "--pan-id", "0x1A2B")
        assert code == 0, err
        assert "each radio received what the other sent" in out
        key = assert_link_ready(first, "groundstation")
        assert_link_ready(second, "drone-nano", key)
        assert first.stored.numbers["ID"] == second.stored.numbers["ID"] == 0x1A2B
        # Each sends to the other only: ground station MY 1 -> DL 2, Nano MY 2 -> DL 1.
        assert [first.stored.numbers[k] for k in ("MY", "DH", "DL")] == [1, 0, 2]
        assert [second.stored.numbers[k] for k in ("MY", "DH", "DL")] == [2, 0, 1]
        assert f"{key:X}" not in out + err and f"{key:x}" not in out + err  # the key is never shown
        assert "found at 9600 baud" in out and "found at 57600 baud" in out
        assert "written and read back" in out
        assert sum(line.startswith("ATWR") for line in first.log) == 1

        second.receive(b"\x01", rssi_dbm=-47)
        code, out, err = run(capsys, "status", "--port", b.port)
        assert code == 0 and err == ""
        for expected in ("firmware    10EF (802.15.4)", "hardware    1842 (XBP24-Axx-xx)", "channel     0x0F",
                         "PAN ID      0x1A2B", "encryption  on", "baud        57600 (BD=6)",
                         "mode        transparent (AP=0)", "node name   drone-nano", "last RSSI   -47 dBm",
                         "address     MY 0x2, sends to DH/DL 0x1",
                         "answered at 57600 baud"):
            assert expected in out, out


def test_setup_and_status_while_the_other_radio_keeps_sending(capsys):
    # The Nano's radio is on and sends its frames (binary, CRs included) ten times a second: they
    # come out of this radio's port until it is in command mode, right up to the OK.
    chatter = bytes([0xA5, 0x0D, 0x5A, 0x0D, 0x4F, 0x4B, 0x0D, 0x00])  # CRs, and an "OK\r" inside a frame
    first = radio(chatter=chatter, chatter_period=0.02)
    with SimXBee(first) as a, SimXBee(radio(serial_number=9)) as b:
        Air(a, b)
        code, _out, err = run(capsys, "setup", "--port", a.port, "--second-port", b.port)
        assert code == 0, err
        code, out, err = run(capsys, "status", "--port", a.port)
    assert code == 0, err
    assert "encryption  on" in out and "last RSSI   -61 dBm" in out
    assert_link_ready(first, "groundstation")


def test_setup_finds_radios_that_do_not_hear_each_other(capsys, monkeypatch):
    # The second radio silently keeps its old key (a radio that answers OK to ATKY but ignores it):
    # everything reads back right, only the over-the-air check can tell.
    second = radio(serial_number=0x0013A20040FFEE04)
    original = second._command

    def deaf_to_key(part):
        if part[:2].upper() == "KY":
            second.log.append("ATKY")
            return "OK", False
        return original(part)

    monkeypatch.setattr(second, "_command", deaf_to_key)
    with SimXBee(radio()) as a, SimXBee(second) as b:
        Air(a, b)
        code, out, err = run(capsys, "setup", "--port", a.port, "--second-port", b.port)
    assert code == 1 and "written and read back" in out
    assert "do not hear each other" in one_error_line(err)


def test_setup_on_one_port_with_the_prompt(capsys, monkeypatch):
    first, second = radio(), radio(serial_number=0x0013A20040FFEE02)
    with SimXBee(first) as sim:
        prompts = []

        def swap(prompt):
            prompts.append(prompt)
            sim.swap(second)  # the user unplugs one radio and plugs in the other
            return ""

        monkeypatch.setattr("builtins.input", swap)
        code, _out, err = run(capsys, "setup", "--port", sim.port, "--channel", "0x0F")
        assert code == 0, err and len(prompts) == 1
    assert_link_ready(second, "drone-nano", assert_link_ready(first, "groundstation"))


def test_setup_refuses_the_same_radio_twice_and_a_closed_prompt(capsys, monkeypatch):
    with SimXBee(radio()) as sim:
        monkeypatch.setattr("builtins.input", lambda prompt: "")  # Enter pressed, radio not swapped
        code, _out, err = run(capsys, "setup", "--port", sim.port)
        assert code == 1 and "is the first one again" in one_error_line(err)

        def closed(prompt):
            raise EOFError

        monkeypatch.setattr("builtins.input", closed)
        code, _out, err = run(capsys, "setup", "--port", sim.port)
        assert code == 1 and "--second-port" in one_error_line(err)


def test_setup_yes_waits_for_the_other_radio(capsys):
    first, second = radio(), radio(serial_number=0x0013A20040FFEE03, baud=9600)
    with SimXBee(first) as sim:
        def user():
            deadline = time.monotonic() + 20
            # Swap once the first radio is set up and verified: ATWR, ATCN, then the read-back's ATCN.
            while time.monotonic() < deadline and not ("ATWR" in first.log and
                                                       first.log[first.log.index("ATWR"):].count("ATCN") >= 2):
                time.sleep(0.02)
            time.sleep(0.3)  # the command now polls the port, as it would while the user swaps
            sim.swap(second)

        swapper = threading.Thread(target=user, daemon=True)
        swapper.start()
        code, out, err = run(capsys, "setup", "--port", sim.port, "--yes", "--swap-timeout", "30")
        swapper.join(5)
    assert code == 0, err
    assert "plug in the second" in out and "found at 9600 baud" in out
    assert_link_ready(second, "drone-nano", assert_link_ready(first, "groundstation"))


def test_status_of_a_factory_radio_names_the_baud_rate_it_answered_at(capsys):
    with SimXBee(radio(baud=9600)) as sim:
        code, out, err = run(capsys, "status", "--port", sim.port)
    assert code == 1
    assert "answered at 9600 baud" in out and "encryption  off" in out and "PAN ID      0x3332" in out
    line = one_error_line(err)
    assert "answers at 9600 baud, the link runs at 57600" in line and "encryption is off" in line


def test_radio_that_does_not_answer(capsys):
    with SimXBee(radio(answers=False)) as sim:
        started = time.monotonic()
        code, _out, err = run(capsys, "status", "--port", sim.port)
        took = time.monotonic() - started
    line = one_error_line(err)
    assert code == 1 and "no answer to +++ at 57600, 9600, 115200, 38400, 19200, 4800, 2400, 1200 baud" in line
    assert took < 30  # eight rates tried, each for a couple of guard times (not a timing check)


def test_missing_port_and_bad_arguments(capsys, tmp_path):
    code, _out, err = run(capsys, "status", "--port", str(tmp_path / "ttyUSB9"))
    assert code == 1 and "cannot open it (no such device)" in one_error_line(err)
    code, _out, err = run(capsys, "setup", "--port", str(tmp_path / "ttyUSB9"))
    assert code == 1 and "ttyUSB9" in one_error_line(err)
    code, _out, err = run(capsys, "status", "--port", str(tmp_path))
    assert code == 1 and "not a serial port" in one_error_line(err)
    with SimXBee(radio()) as sim:  # the second radio missing: the first is left untouched
        code, _out, err = run(capsys, "setup", "--port", sim.port, "--second-port", str(tmp_path / "ttyUSB9"))
        assert code == 1 and "ttyUSB9" in one_error_line(err) and sim.model.stored.numbers["EE"] == 0
    for bad in (["--channel", "0x30"], ["--pan-id", "0xFFFF"], ["--names", "a,b", "c"], ["--names", "x" * 21, "y"]):
        code, _out, err = run(capsys, "setup", "--port", str(tmp_path / "ttyUSB9"), *bad)
        assert code == 1, bad
        one_error_line(err)


@pytest.mark.parametrize("refused", ["CH", "KY"])
def test_a_refused_setting_is_one_line_and_the_key_stays_hidden(capsys, refused, monkeypatch):
    model = radio()
    original = model._command

    def refuse(part):
        if part[:2].upper() == refused:
            model.log.append("refused")
            return "ERROR", False
        return original(part)

    monkeypatch.setattr(model, "_command", refuse)
    with SimXBee(model) as a, SimXBee(radio(serial_number=7)) as b:
        Air(a, b)
        code, _out, err = run(capsys, "setup", "--port", a.port, "--second-port", b.port)
    line = one_error_line(err)
    assert code == 1 and "refused AT" + refused in line
    if refused == "KY":
        assert "key not shown" in line and len(line) < 120
    assert model.stored.numbers["EE"] == 0  # nothing written before the failure


def test_adapter_unplugged_in_the_middle_is_one_line(capsys, monkeypatch):
    model = radio()
    original = model._command
    with SimXBee(model) as sim:
        def pulled(part):
            if part[:2].upper() == "ID":
                sim.unplug()
            return original(part)

        monkeypatch.setattr(model, "_command", pulled)
        code, _out, err = run(capsys, "status", "--port", sim.port)
    assert code == 1 and "lost in the middle" in one_error_line(err)


def test_radio_left_in_api_mode_is_found_and_set_back_to_transparent(capsys):
    # Command mode is open whatever AP says (802.15.4 firmware): status names the mode, setup fixes it.
    api = radio(baud=57600)
    api.stored.numbers["AP"] = 1
    api.power_cycle()
    with SimXBee(api) as a, SimXBee(radio(serial_number=11)) as b:
        Air(a, b)
        code, out, err = run(capsys, "status", "--port", a.port)
        assert code == 1 and "mode        API (AP=1)" in out and "API mode (AP=1)" in one_error_line(err)
        code, _out, err = run(capsys, "setup", "--port", a.port, "--second-port", b.port)
    assert code == 0, err
    assert_link_ready(api, "groundstation")
