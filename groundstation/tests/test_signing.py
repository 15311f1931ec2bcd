"""groundstation.signing: the key file, timestamps, the signer, and the link signing every command."""

from __future__ import annotations

import os
import stat

import pytest
import serial

from groundstation import protocol as p
from groundstation import signing
from groundstation.cli import main
from groundstation.link import Link

KEY = bytes(range(32))


def test_save_then_load_with_mode_0600(tmp_path):
    path = signing.save_key(KEY, tmp_path / "sub" / "link.key")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    assert path.read_text() == KEY.hex() + "\n"
    assert signing.load_key(path) == KEY
    # overwriting an existing, too open file makes it 0600 again
    path.chmod(0o644)
    signing.save_key(bytes(32), path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and signing.load_key(path) == bytes(32)


def test_default_path_is_xdg_or_the_environment(tmp_path, monkeypatch):
    monkeypatch.delenv(signing.KEY_ENV, raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    assert signing.default_key_path() == tmp_path / "groundstation" / "link.key"
    monkeypatch.setenv(signing.KEY_ENV, str(tmp_path / "other.key"))
    assert signing.default_key_path() == tmp_path / "other.key"


@pytest.mark.parametrize("content, mode, words", [
    (None, 0o600, "run|pair"),
    ("abc\n", 0o600, "64 hexadecimal"),
    ("zz" * 32 + "\n", 0o600, "64 hexadecimal"),
    (KEY.hex() + "00\n", 0o600, "64 hexadecimal"),
    (KEY.hex() + "\n", 0o644, "chmod 600"),
])
def test_bad_key_files_give_one_clear_line(tmp_path, content, mode, words):
    path = tmp_path / "link.key"
    if content is not None:
        path.write_text(content)
        path.chmod(mode)
    with pytest.raises(signing.KeyFileError) as err:
        signing.load_key(path)
    message = str(err.value)
    assert str(path) in message and "\n" not in message
    assert any(w in message for w in words.split("|"))


def test_timestamps_follow_the_clock_strictly_increase_and_respect_the_nanos_floor():
    now = [signing.timestamp_now(1_700_000_000.0) / signing.TICKS_PER_S + p.SIGN_EPOCH_UNIX]
    s = signing.Signer(KEY, clock=lambda: now[0])
    a = s.next_timestamp()
    assert a == signing.timestamp_now(now[0])
    assert s.next_timestamp() == a + 1  # same clock reading: still increasing
    now[0] -= 5.0  # the clock steps back
    assert s.next_timestamp() == a + 2
    floor = a + 10 * signing.TICKS_PER_S
    s.note_health(p.Health(0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, p.KeyState.SET,
                           floor & 0xFFFFFFFF, floor >> 32))
    assert s.next_timestamp() == floor + 1
    s.note_boot()
    assert s.next_timestamp() >= floor + 1 + p.SIGN_RESERVE_S * signing.TICKS_PER_S


def test_a_forged_health_cannot_push_the_timestamps_far_ahead():
    # the uplink is not signed: a stranger's HEALTH must not move us to the end of the 48-bit range
    s = signing.Signer(KEY, clock=lambda: 1_700_000_000.0)
    now = s.next_timestamp()

    def health(floor):
        return p.Health(0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, p.KeyState.SET, floor & 0xFFFFFFFF, floor >> 32)

    assert not s.note_health(health((1 << 48) - 1)) and s.ignored_floors == 1
    assert s.next_timestamp() == now + 1
    near = now + 100 * signing.TICKS_PER_S  # a Nano's mark, 100 s ahead: taken
    assert s.note_health(health(near)) and s.next_timestamp() == near + 1


def test_signer_frames_verify_and_decode():
    s = signing.Signer(KEY, link_id=7)
    frame = s.encode(p.SetMode(mode=p.OpMode.PASSIVE), seq=3)
    assert s.verify(frame) and not signing.Signer(bytes(32)).verify(frame)
    m = p.decode_frame(frame)
    assert m.signature.link_id == 7 and m.seq == 3 and m.mode == p.OpMode.PASSIVE


def test_set_key_carries_the_key_bytes():
    frame = p.encode(signing.key_to_set_key(KEY))
    assert frame[5:5 + 32] == KEY


def test_the_link_signs_every_command(tmp_path):
    port = serial.serial_for_url("loop://", timeout=0.01)
    sent = []

    class Spy:
        def __init__(self):
            self.inner = port

        def write(self, data):
            sent.append(bytes(data))

        def __getattr__(self, name):
            return getattr(self.inner, name)

    signing.save_key(KEY, tmp_path / "k")
    with Link("spy", open_port=lambda *a: Spy(), key_file=tmp_path / "k") as link:
        link.commander.post(p.Ping())
        link.commander.post(p.SetMode(mode=p.OpMode.ACTIVE))
    assert len(sent) == 2
    for frame in sent:
        assert p.verify_signature(frame, KEY)
    assert p.decode_frame(sent[1]).signature.timestamp > p.decode_frame(sent[0]).signature.timestamp


def test_missing_key_file_one_line_saying_to_pair(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(signing.KEY_ENV, str(tmp_path / "none.key"))
    code = main(["ping", "loop://", "--timeout", "0.05"])
    err = capsys.readouterr().err
    assert code != 0 and "groundstation pair --port" in err and "Traceback" not in err
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and "no link key" in errors[0]


def test_pair_refuses_a_missing_port_and_bad_arguments(tmp_path, capsys):
    assert main(["pair", "--port", str(tmp_path / "nothing"), "--key-file", str(tmp_path / "k")]) != 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "k").exists()
    assert main(["pair", "--port", "loop://", "--timeout", "0", "--key-file", str(tmp_path / "k")]) != 0
    assert "--timeout" in capsys.readouterr().err


def test_pair_checks_the_key_file_can_be_written_before_talking_to_the_nano(tmp_path, capsys):
    (tmp_path / "dir").mkdir()
    for bad in (tmp_path / "dir", "/proc/no/such/link.key"):
        assert main(["pair", "--port", "loop://", "--key-file", str(bad), "--wait", "0.2"]) != 0
        err = capsys.readouterr().err
        assert "cannot write the link key" in err and "no HEALTH" not in err and "Traceback" not in err


def test_pair_without_a_nano_says_so(tmp_path, capsys):
    assert main(["pair", "--port", "loop://", "--key-file", str(tmp_path / "k"), "--wait", "0.3"]) != 0
    err = capsys.readouterr().err
    assert "no HEALTH" in err and not (tmp_path / "k").exists()


def test_unanswered_commands_say_why_from_the_last_health():
    from groundstation.link import Commander

    commander = Commander(lambda frame, what: None, signer=signing.Signer(KEY))
    no_key = p.Health(0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, p.KeyState.NONE, 0, 0)
    commander.deliver(no_key)
    outcome = commander.send(p.Ping(), timeout=0.01, retries=0)
    assert not outcome.ok and "no link key" in outcome.detail and "groundstation pair" in outcome.detail
    wrong = p.Health(0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 3, 0, 0, 0, p.KeyState.SET, 0, 0)
    commander.deliver(wrong)
    outcome = commander.send(p.Ping(), timeout=0.01, retries=0)
    assert "refused 3 badly signed" in outcome.detail
