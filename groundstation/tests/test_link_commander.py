"""The commander: send, ACK/NACK, retries, an outcome -- through a fake port and through a pty."""

import os
import threading
import time
import tty

import pytest

from groundstation.errors import CommandRefused, LinkError, ProtocolError
from groundstation.link import Commander, Link
from groundstation.protocol import Ack, Encoder, GetConfig, Nack, NackReason, OpMode, Ping, SetMode, StreamDecoder


class ScriptedNano:
    """The far end of ``write``: decodes each frame, answers per ``answers`` (ack, nack, None)."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.decoder = StreamDecoder()
        self.commander = None
        self.received = []

    def write(self, frame, what):
        for m in self.decoder.feed(frame):
            self.received.append(m)
            kind = self.answers.pop(0) if self.answers else None
            if kind == "ack":
                answer = Ack(time_ms=1, cmd_msgid=m.ID, cmd_seq=m.seq)
            elif kind == "nack":
                answer = Nack(time_ms=1, cmd_msgid=m.ID, cmd_seq=m.seq, reason=NackReason.BAD_VALUE)
            elif kind == "other":
                answer = Ack(time_ms=1, cmd_msgid=Ping.ID, cmd_seq=m.seq)
            else:
                continue
            threading.Timer(0.01, self.commander.deliver, args=(answer,)).start()


def commander_for(*answers):
    nano = ScriptedNano(answers)
    nano.commander = Commander(nano.write, status=lambda: "fake port")
    return nano.commander, nano


def test_an_ack_is_an_ok_outcome():
    c, nano = commander_for("ack")
    out = c.send(SetMode(mode=OpMode.ACTIVE))
    assert out.ok and out.attempts == 1 and out.detail.startswith("ack seq")
    assert out.check().cmd_msgid == SetMode.ID and nano.received == [SetMode(mode=OpMode.ACTIVE)]


def test_silence_is_retried_with_new_sequence_numbers_then_fails():
    c, nano = commander_for(None, None, "ack")
    out = c.send(Ping(), timeout=0.3, retries=3)   # room for the scripted answer on a loaded machine
    assert out.ok and out.attempts == 3 and [m.seq for m in nano.received] == [0, 1, 2]
    c, nano = commander_for()
    t0 = time.monotonic()
    out = c.send(Ping(), timeout=0.05, retries=1)
    assert not out.ok and out.answer is None and out.attempts == 2 and time.monotonic() - t0 >= 0.1
    assert "no ACK for PING after 2 attempts of 0.05 s (fake port)" == out.detail
    with pytest.raises(LinkError, match="no ACK"):
        out.check()


def test_a_nack_is_an_answer_not_retried():
    c, nano = commander_for("nack")
    out = c.send(GetConfig(), timeout=0.2)
    assert not out.ok and out.attempts == 1 and out.detail == "NACK BAD_VALUE"
    with pytest.raises(CommandRefused, match="BAD_VALUE") as refused:
        out.check()
    assert refused.value.nack.reason == NackReason.BAD_VALUE


def test_an_ack_naming_another_command_is_a_failure():
    c, _ = commander_for("other")
    out = c.send(GetConfig(), timeout=0.2)
    assert not out.ok and "another command" in out.detail


def test_a_peer_of_another_protocol_fails_at_once():
    c = Commander(lambda frame, what: None, problem=lambda: "flash the firmware")
    out = c.send(Ping())
    assert not out.ok and out.attempts == 0
    with pytest.raises(ProtocolError, match="flash"):
        out.check()


def test_a_missing_port_waits_the_attempt_out():
    def write(frame, what):
        raise LinkError("port away")

    out = Commander(write).send(Ping(), timeout=0.02, retries=1)
    assert not out.ok and out.attempts == 2


@pytest.mark.parametrize("kw,name", [(dict(timeout=0), "timeout"), (dict(timeout=True), "timeout"),
                                     (dict(retries=-1), "retries"), (dict(retries=1.5), "retries")])
def test_bad_arguments_name_the_parameter(kw, name):
    with pytest.raises(ValueError, match=name):
        Commander(lambda f, w: None).send(Ping(), **kw)


def test_through_a_pty_a_scripted_nano_answers_the_third_attempt():
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def nano():
        dec, enc, seen = StreamDecoder(), Encoder(), 0
        os.set_blocking(master, False)
        while not stop.is_set():
            try:
                data = os.read(master, 256)
            except BlockingIOError:
                time.sleep(0.005)
                continue
            except OSError:
                return
            for m in dec.feed(data):
                seen += 1
                if seen >= 3:
                    os.write(master, enc.encode(Ack(time_ms=7, cmd_msgid=m.ID, cmd_seq=m.seq)))

    thread = threading.Thread(target=nano, daemon=True)
    thread.start()
    try:
        with Link(os.ttyname(slave)) as link:
            out = link.commander.send(Ping(), timeout=0.1, retries=4)
            assert out.ok and out.attempts == 3 and out.answer.cmd_seq == 2
            assert link.stats["retries"] == 2 and link.stats["commands"] == 1
    finally:
        stop.set()
        thread.join(1.0)
        os.close(master)
        os.close(slave)
