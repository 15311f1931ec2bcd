"""Shared fixtures of the ground station's tests.

Every command the ground station sends is signed with the link key (groundstation.signing); the
tests get a key file of their own (``$GROUNDSTATION_LINK_KEY``), never the user's.
"""

from __future__ import annotations

import os

import pytest

TEST_KEY = bytes(range(100, 132))


@pytest.fixture(scope="session", autouse=True)
def test_link_key(tmp_path_factory):
    from groundstation.signing import KEY_ENV, save_key

    path = save_key(TEST_KEY, tmp_path_factory.mktemp("linkkey") / "link.key")
    old = os.environ.get(KEY_ENV)
    os.environ[KEY_ENV] = str(path)
    yield path
    if old is None:
        os.environ.pop(KEY_ENV, None)
    else:
        os.environ[KEY_ENV] = old
