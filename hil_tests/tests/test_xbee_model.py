"""The simulated XBee-PRO S1 against the product manual's AT command mode (pure model, virtual time)."""

import pytest

from hilrig.xbee import XBeeModel

GT = 1.0  # the factory guard time, seconds


def enter(radio, t=10.0):
    """'+++' after a guard time of silence; returns the time after the OK."""
    assert radio.feed(b"+++", t) == b""
    assert radio.tick(t + GT - 0.01) == b""  # the OK waits for the guard time after
    assert radio.tick(t + GT) == b"OK\r"
    assert radio.command_mode
    return t + GT


def at(radio, line, t):
    return radio.feed(line.encode() + b"\r", t)


def test_plus_plus_plus_needs_silence_before_and_after():
    radio = XBeeModel()
    radio.feed(b"abc", 0.0)
    radio.feed(b"+++", 0.5)  # only 0.5 s after data: data, not a command
    assert radio.tick(5.0) == b"" and not radio.command_mode
    radio.feed(b"+++", 7.0)
    radio.feed(b"x", 7.5)  # a byte within the guard time after: data again
    assert radio.tick(9.0) == b"" and not radio.command_mode
    assert bytes(radio.air) == b"abc+++" + b"+++x"
    enter(radio, 20.0)


def test_slow_plus_characters_are_data():
    radio = XBeeModel()
    radio.feed(b"+", 10.0)
    radio.feed(b"+", 11.5)  # more than GT apart
    radio.feed(b"+", 11.6)
    assert radio.tick(20.0) == b"" and not radio.command_mode


def test_queries_answer_hex_without_leading_zeros_and_errors():
    radio = XBeeModel()
    t = enter(radio)
    assert at(radio, "ATVR", t) == b"10EF\r"
    assert at(radio, "ATHV", t) == b"1842\r"
    assert at(radio, "ATCH", t) == b"C\r"
    assert at(radio, "ATID", t) == b"3332\r"
    assert at(radio, "ATBD", t) == b"3\r"
    assert at(radio, "ATDB", t) == b"0\r"  # no packet yet
    assert at(radio, "ATXX", t) == b"ERROR\r"
    assert at(radio, "ATCH 30", t) == b"ERROR\r"  # outside the PRO's 0x0C-0x17
    assert at(radio, "ATCHzz", t) == b"ERROR\r"
    assert at(radio, "ATVR 1", t) == b"ERROR\r"  # read-only
    assert at(radio, "hello", t) == b"ERROR\r"
    assert at(radio, "AT", t) == b"OK\r"
    assert at(radio, "ATCH 11,ID 1234,CH", t) == b"OK\rOK\r11\r"  # comma-separated commands


def test_settings_pending_until_cn_and_bd_changes_on_exit():
    radio = XBeeModel(baud=9600)
    t = enter(radio)
    assert at(radio, "ATBD6", t) == b"OK\r"
    assert at(radio, "ATBD", t) == b"6\r" and radio.baud == 9600  # pending: the UART is still at 9600
    assert at(radio, "ATCN", t) == b"OK\r"
    assert not radio.command_mode and radio.baud == 57600
    assert radio.feed(b"+++", t + 5, host_baud=9600) == b"" and radio.tick(t + 7) == b""  # deaf at 9600
    enter(radio, t + 20)


def test_key_is_write_only_and_wr_survives_a_power_cycle():
    radio = XBeeModel()
    t = enter(radio)
    assert at(radio, "ATKY 000102030405060708090A0B0C0D0E0F", t) == b"OK\r"
    assert at(radio, "ATKY", t) == b"OK\r"  # never the key
    assert at(radio, "ATKY " + "F" * 33, t) == b"ERROR\r"  # longer than 128 bits
    assert at(radio, "ATEE1", t) == b"OK\r"
    assert at(radio, "ATNI drone-nano", t) == b"OK\r" and at(radio, "ATNI", t) == b"drone-nano\r"
    assert at(radio, "ATNI " + "x" * 21, t) == b"ERROR\r"
    radio.power_cycle()  # not written: lost
    t = enter(radio, 30.0)
    assert at(radio, "ATEE", t) == b"0\r"
    at(radio, "ATEE1", t)
    at(radio, "ATKY 1F", t)
    assert at(radio, "ATWR", t) == b"OK\r"
    radio.power_cycle()
    t = enter(radio, 50.0)
    assert at(radio, "ATEE", t) == b"1\r" and radio.active.key == 0x1F
    assert "ATKY" in radio.log and not any("1F" in line for line in radio.log if line.startswith("ATKY"))


def test_command_mode_times_out_and_db_reports_the_last_packet():
    radio = XBeeModel()
    t = enter(radio)
    assert radio.receive(b"data", rssi_dbm=-52) == b""  # nothing on the serial side in command mode
    assert at(radio, "ATDB", t) == b"34\r"  # 0x34 = 52: -52 dBm
    radio.tick(t + 10.5)  # CT 0x64 = 10 s without a command
    assert not radio.command_mode
    assert radio.receive(b"data", rssi_dbm=-40) == b"data"


def test_silent_radio_and_wrong_baud_hear_nothing():
    deaf = XBeeModel(answers=False)
    deaf.feed(b"+++", 10.0)
    assert deaf.tick(12.0) == b""
    radio = XBeeModel(baud=9600)
    radio.feed(b"+++", 10.0, host_baud=57600)
    assert radio.tick(12.0) == b"" and not radio.command_mode


@pytest.mark.parametrize("line", ["ATRE", "ATAC"])
def test_re_restores_defaults_and_ac_applies(line):
    radio = XBeeModel()
    t = enter(radio)
    at(radio, "ATCH 15", t)
    assert at(radio, line, t) == b"OK\r"
    assert at(radio, "ATCH", t) == (b"C\r" if line == "ATRE" else b"15\r")
    assert radio.active.numbers["CH"] == (0x0C if line == "ATRE" else 0x15)


def test_standalone_simulator_refuses_a_bad_guard_time(capsys):
    from hilrig.xbee.__main__ import main

    assert main(["--guard-time-ms", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--guard-time-ms" in err[0]
