"""Fixtures of the HIL tests (hil_tests/tests). Each part of the rig adds its own, grouped below.

Simulated Nano (RIG): ``simnano_build`` makes simnano and the firmware once per session;
``nano_flight`` starts a simulated Nano with the ground station's link on its pty, and stops it.
"""

from __future__ import annotations

import pytest

# --- simulated Nano (hilrig.nano) -------------------------------------------------------------


@pytest.fixture(scope="session", autouse=True)
def rig_link_key(tmp_path_factory):
    """The ground station in the rig (its CLI in subprocesses too) signs with the simulated Nanos'
    key: a key file holding ``hilrig.nano.RIG_KEY``, named by ``$GROUNDSTATION_LINK_KEY``."""
    import os

    from groundstation.signing import KEY_ENV, save_key
    from hilrig.nano import RIG_KEY

    path = save_key(RIG_KEY, tmp_path_factory.mktemp("linkkey") / "link.key")
    old = os.environ.get(KEY_ENV)
    os.environ[KEY_ENV] = str(path)
    yield path
    if old is None:
        os.environ.pop(KEY_ENV, None)
    else:
        os.environ[KEY_ENV] = old


@pytest.fixture(scope="session")
def simnano_build():
    """``make -C hil_tests build`` once: simnano, and firmware.elf when it is missing or stale."""
    from hilrig.nano import build

    build()


@pytest.fixture
def nano_flight(simnano_build, tmp_path):
    """A factory: ``nano_flight(profile=..., **simnano_options) -> hilrig.nano.Flight``.

    Each flight gets its own folder under ``tmp_path`` (pty symlink, profile, EEPROM file, UART
    log) and is stopped at the end of the test.
    """
    from hilrig.nano import Flight

    flights = []

    def start(**options):
        options.setdefault("workdir", tmp_path / f"nano{len(flights)}")
        flight = Flight(**options)
        flights.append(flight)
        return flight

    yield start
    for flight in flights:
        flight.close()
