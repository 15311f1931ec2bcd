"""groundstation.link's parts joined by Link, without the simulator: a scripted fake port and pyserial's
loop:// URL."""

from __future__ import annotations

import threading
import time

import pytest
import serial

from groundstation.errors import CommandRefused, LinkError, ProtocolError
from groundstation.link import Link, LinkStatus
from groundstation.protocol import (
    LAYOUT_HASH,
    PROTOCOL_VERSION,
    Ack,
    Boot,
    Distance,
    DistFlag,
    Encoder,
    Nack,
    NackReason,
    OpMode,
    Ping,
    ResetCause,
    SetMode,
    StreamDecoder,
    Trigger,
    encode,
)


class FakePort:
    """A serial port whose far end is a scripted Nano: it answers downlink commands."""

    def __init__(self, answer="ack", drop_first=0):
        self.answer = answer          # "ack", "nack", or None (silent)
        self.drop_first = drop_first  # commands ignored before answering
        self.incoming = bytearray()
        self.cond = threading.Condition()
        self.encoder = Encoder()
        self.decoder = StreamDecoder()
        self.commands = []
        self.closed = False
        self.fail_reads = False

    # the Nano side
    def push(self, data: bytes):
        with self.cond:
            self.incoming += data
            self.cond.notify_all()

    def send(self, message):
        self.push(self.encoder.encode(message))

    # the pyserial side
    @property
    def in_waiting(self):
        return len(self.incoming)

    def read(self, n):
        with self.cond:
            if self.fail_reads:
                raise serial.SerialException("device reports readiness to read but returned no data")
            if not self.incoming:
                self.cond.wait(0.02)
            data = bytes(self.incoming[:n])
            del self.incoming[:n]
            return data

    def write(self, data):
        for m in self.decoder.feed(data):
            self.commands.append(m)
            if len(self.commands) <= self.drop_first or self.answer is None:
                continue
            if self.answer == "ack":
                self.send(Ack(time_ms=1000 + len(self.commands), cmd_msgid=m.ID, cmd_seq=m.seq))
            else:
                self.send(Nack(time_ms=1000, cmd_msgid=m.ID, cmd_seq=m.seq, reason=NackReason.BAD_STATE))
        return len(data)

    def flush(self):
        pass

    def close(self):
        self.closed = True


def opener(port):
    return lambda name, baud, timeout: port


def boot(**kw):
    fields = dict(time_ms=0, fw_major=1, fw_minor=0, fw_patch=0, protocol_version=PROTOCOL_VERSION,
                  layout_hash=LAYOUT_HASH, reset_cause=ResetCause.POWER_ON)
    fields.update(kw)
    return Boot(**fields)


def trigger(index, time_ms):
    return Trigger(time_ms=time_ms, index=index, threshold_cm=(150, 135, 120)[index - 1],
                   measured_cm=(150, 135, 120)[index - 1])


def test_messages_arrive_with_monotonic_arrival_times():
    port = FakePort()
    with Link("fake", open_port=opener(port)) as link:
        before = time.monotonic()
        port.send(boot())
        port.send(Distance(time_ms=10, distance_cm=200, raw_cm=201, signal=90, flags=DistFlag.VALID))
        a = link.get(timeout=2)
        b = link.get(timeout=2)
        assert isinstance(a.message, Boot) and isinstance(b.message, Distance)
        assert before <= a.arrival <= b.arrival <= time.monotonic()
        assert b.message.distance_cm == 200


def test_trigger_copies_are_handed_out_once():
    port = FakePort()
    with Link("fake", open_port=opener(port)) as link:
        port.send(boot())
        for _ in range(3):
            port.send(trigger(1, 3000))
        port.send(trigger(1, 9000))  # the same index at another time: a new trigger (after a re-arm)
        port.send(boot(time_ms=0, reset_cause=ResetCause.WATCHDOG))
        port.send(trigger(1, 3000))  # the same (index, time) after a reboot: a new trigger
        seen = []
        deadline = time.monotonic() + 3
        while len(seen) < 5 and time.monotonic() < deadline:
            item = link.get(timeout=0.2)
            if item is not None:
                seen.append(item.message)
        assert link.get(timeout=0.1) is None
        assert [type(m).__name__ for m in seen] == ["Boot", "Trigger", "Trigger", "Boot", "Trigger"]
        assert [m.time_ms for m in seen if isinstance(m, Trigger)] == [3000, 9000, 3000]
        assert link.stats["trigger_copies"] == 2


def test_send_command_returns_the_ack():
    port = FakePort("ack")
    with Link("fake", open_port=opener(port)) as link:
        ack = link.commander.send(SetMode(mode=OpMode.ACTIVE)).check()
        assert isinstance(ack, Ack) and ack.cmd_msgid == SetMode.ID
        assert port.commands == [SetMode(mode=OpMode.ACTIVE)]


def test_send_command_retries_with_new_sequence_numbers():
    port = FakePort("ack", drop_first=2)
    with Link("fake", open_port=opener(port)) as link:
        ack = link.commander.send(Ping(), timeout=0.1, retries=3).check()
        assert ack.cmd_seq == port.commands[2].seq
        assert [c.seq for c in port.commands] == [0, 1, 2]
        assert link.stats["retries"] == 2


def test_nack_raises_command_refused_with_the_reason():
    port = FakePort("nack")
    with Link("fake", open_port=opener(port)) as link:
        with pytest.raises(CommandRefused, match="BAD_STATE") as refused:
            link.commander.send(SetMode(mode=OpMode.PASSIVE), timeout=0.2).check()
        assert refused.value.nack.reason == NackReason.BAD_STATE
        assert len(port.commands) == 1  # a NACK is an answer: no retry


def test_no_answer_raises_link_error_after_the_retries():
    port = FakePort(None)
    with Link("fake", open_port=opener(port)) as link:
        t0 = time.monotonic()
        with pytest.raises(LinkError, match="no ACK for PING after 3 attempts"):
            link.commander.send(Ping(), timeout=0.05, retries=2).check()
        assert len(port.commands) == 3
        assert time.monotonic() - t0 >= 0.15


def test_an_ack_for_another_sequence_number_is_not_an_answer():
    port = FakePort(None)
    with Link("fake", open_port=opener(port)) as link:
        port.send(Ack(time_ms=5, cmd_msgid=Ping.ID, cmd_seq=77))
        with pytest.raises(LinkError):
            link.commander.send(Ping(), timeout=0.05, retries=0).check()


@pytest.mark.parametrize("bad", [dict(protocol_version=PROTOCOL_VERSION + 1), dict(layout_hash=LAYOUT_HASH ^ 0x5A5A)])
def test_a_firmware_of_another_protocol_is_a_clear_protocol_error(bad):
    port = FakePort()
    with Link("fake", open_port=opener(port)) as link:
        port.send(boot(**bad))
        deadline = time.monotonic() + 2
        with pytest.raises(ProtocolError, match="flash the firmware built from the same revision"):
            while time.monotonic() < deadline:
                link.get(timeout=0.1)
        with pytest.raises(ProtocolError):
            link.commander.send(Ping(), timeout=0.05).check()


def test_frames_of_another_version_are_a_protocol_error():
    port = FakePort()
    with Link("fake", open_port=opener(port)) as link:
        frame = bytearray(encode(Ping(), seq=1))
        frame[2] = PROTOCOL_VERSION + 1  # the CRC no longer matches either; still not version 1
        # a proper frame of version 2: recompute the CRC as a version 2 sender would
        from groundstation.protocol.codec import frame_crc

        crc = frame_crc(bytes(frame[:-2]), Ping.CRC_EXTRA)
        frame[-2:] = crc.to_bytes(2, "little")
        port.push(bytes(frame))
        deadline = time.monotonic() + 2
        with pytest.raises(ProtocolError, match="version"):
            while time.monotonic() < deadline:
                link.get(timeout=0.1)


def test_nano_clock_estimate_uses_the_smallest_delay():
    port = FakePort()
    with Link("fake", open_port=opener(port)) as link:
        with pytest.raises(LinkError):
            link.session.nano_to_local(0)
        port.send(boot(time_ms=0))
        first = link.get(timeout=2)
        time.sleep(0.05)
        port.send(Distance(time_ms=10, distance_cm=200, raw_cm=201, signal=90, flags=DistFlag.VALID))
        late = link.get(timeout=2)
        # the BOOT (time 0) arrived with the smaller delay: it anchors the estimate
        est = link.session.nano_to_local(10)
        assert est == pytest.approx(first.arrival + 0.010, abs=1e-6)
        assert est <= late.arrival


def test_lost_port_is_reopened_with_a_status():
    ports = [FakePort(), FakePort()]
    attempts = []
    statuses = []

    def open_port(name, baud, timeout):
        # the first open works; then the adapter is away for two attempts, then back
        attempts.append(name)
        if len(attempts) == 1:
            return ports[0]
        if len(attempts) <= 3:
            raise LinkError("cannot open fake: No such file or directory")
        return ports[1]

    link = Link("fake", open_port=open_port, backoff=(0.01, 0.05), on_status=lambda s, text: statuses.append(s))
    with link:
        ports[0].send(boot())
        assert link.get(timeout=2) is not None
        ports[0].fail_reads = True
        deadline = time.monotonic() + 3
        while link.stats["reopens"] == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert link.stats["reopens"] == 1 and len(attempts) == 4
        assert link.status == LinkStatus.CONNECTED
        assert ports[0].closed
        ports[1].send(boot(reset_cause=ResetCause.EXTERNAL))
        item = link.wait_for(Boot, timeout=2)
        assert item.message.reset_cause == ResetCause.EXTERNAL
        assert link.commander.send(Ping(), timeout=0.5).check().cmd_msgid == Ping.ID
    assert statuses[0] == LinkStatus.CONNECTED and LinkStatus.LOST in statuses
    assert statuses[-1] == LinkStatus.CLOSED


def test_missing_port_is_a_clear_link_error(tmp_path):
    with pytest.raises(LinkError, match="cannot open .*nothing-here.*plugged in"):
        Link(str(tmp_path / "nothing-here")).open()


def test_bad_arguments_name_the_parameter():
    with pytest.raises(ValueError, match="port"):
        Link("")
    with pytest.raises(ValueError, match="baudrate"):
        Link("loop://", baudrate=0)
    port = FakePort()
    with Link("fake", open_port=opener(port)) as link:
        with pytest.raises(ValueError, match="timeout"):
            link.commander.send(Ping(), timeout=0).check()
        with pytest.raises(ValueError, match="retries"):
            link.commander.send(Ping(), retries=-1).check()


def test_loop_url_decodes_what_is_written():
    with Link("loop://") as link:
        link.commander.post(Ping())
        link.commander.post(SetMode(mode=OpMode.PASSIVE))
        got = [link.get(timeout=2).message for _ in range(2)]
    assert got == [Ping(), SetMode(mode=OpMode.PASSIVE)]
    assert [m.seq for m in got] == [0, 1]


def test_garbage_and_corruption_are_counted_never_delivered():
    port = FakePort()
    with Link("fake", open_port=opener(port)) as link:
        good = encode(Distance(time_ms=1, distance_cm=200, raw_cm=200, signal=9, flags=DistFlag.VALID), seq=0)
        bad = bytearray(encode(Distance(time_ms=2, distance_cm=201, raw_cm=201, signal=9, flags=DistFlag.VALID), seq=1))
        bad[7] ^= 0x10
        port.push(b"\x00\xa5\x13garbage" + bytes(bad) + good + encode(
            Distance(time_ms=3, distance_cm=202, raw_cm=202, signal=9, flags=DistFlag.VALID), seq=2))
        a = link.get(timeout=2).message
        b = link.get(timeout=2).message
        assert (a.time_ms, b.time_ms) == (1, 3)
        assert link.get(timeout=0.1) is None
        stats = link.stats
        assert stats["crc_errors"] >= 1 and stats["frames_ok"] == 2 and stats["lost"] == 1


def test_an_open_port_object_can_be_given_instead_of_a_name():
    port = FakePort("ack")
    with Link(port) as link:
        port.send(trigger(1, 3000))
        item = link.get(timeout=2)
        assert isinstance(item.message, Trigger) and item.local_time is not None
        assert link.commander.send(Ping(), timeout=0.5).check().cmd_msgid == Ping.ID
        port.fail_reads = True                     # an object cannot be reopened: the link closes
        t0 = time.monotonic()
        rest = [r.message for r in link.messages(timeout=5)]
        assert time.monotonic() - t0 < 4 and all(isinstance(m, Ack) for m in rest)
        assert link.status == LinkStatus.CLOSED
    with pytest.raises(ValueError, match="port"):
        Link(3.5)
