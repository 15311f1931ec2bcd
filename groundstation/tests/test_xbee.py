"""groundstation.xbee without a radio: settings, names, status checks (the rig's radio: hil_tests)."""

import dataclasses

import pytest
from digi.xbee.profile import FirmwareBaudrate

from groundstation import xbee


def test_link_baud_index_matches_digi_table():
    assert FirmwareBaudrate.get(xbee.LINK_BD).baudrate == xbee.LINK_BAUD == 57600
    assert set(xbee.USUAL_BAUDS) == {FirmwareBaudrate.get(i).baudrate for i in range(8)}


def test_generated_settings_are_fresh_and_in_range():
    many = [xbee.LinkSettings.generate() for _ in range(200)]
    assert len({s.key for s in many}) == 200 and all(len(s.key) == 16 for s in many)
    assert all(0 <= s.pan_id <= 0xFFFE and s.pan_id != 0x3332 for s in many)
    assert len({s.pan_id for s in many}) > 150
    assert xbee.LinkSettings.generate(0x0C, 0x1234).pan_id == 0x1234
    with pytest.raises(ValueError, match="channel"):
        xbee.LinkSettings.generate(0x1A)
    with pytest.raises(ValueError, match="pan_id"):
        xbee.LinkSettings.generate(0x0C, 0xFFFF)


@pytest.mark.parametrize("name", ["", " lead", "a,b", "x" * 21, "tab\there", "é"])
def test_bad_node_names(name):
    with pytest.raises(ValueError, match="--names"):
        xbee.check_node_name(name, "--names")


def test_problems_name_each_reason():
    ok = xbee.RadioStatus(port="p", baud=57600, firmware=0x10EF, hardware=0x1842, channel=0x0F, pan_id=1,
                          encryption=True, baud_setting=6, api_mode=0, node_name="n", rssi_dbm=None,
                          serial_number=1)
    assert ok.problems() == [] and ok.hardware_name == "XBP24-Axx-xx" and ok.baud_setting_rate == 57600
    bad = dataclasses.replace(ok, baud=9600, api_mode=1, encryption=False, hardware=0xFF00)
    assert len(bad.problems()) == 3 and "9600" in bad.problems()[0]
    assert bad.hardware_name == "unknown hardware"


def test_missing_port_is_one_clear_error(tmp_path):
    with pytest.raises(xbee.XBeeError, match=r"cannot open it \(no such device\)"):
        xbee.open_radio(str(tmp_path / "ttyUSB7"))
