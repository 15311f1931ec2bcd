"""The product's modules log through ``logging``: a few representative records at their levels."""

from __future__ import annotations

import io
import logging
import threading
import time

import serial

from groundstation import logsetup
from groundstation.errors import LinkError
from groundstation.link import Session
from groundstation.link.transport import SerialTransport
from groundstation.protocol import Encoder, Ping

from test_drone_video_client import PAVE64, StreamServer
from test_link_commander import commander_for
from test_link_session import boot, dist


class FlakyPort:
    """A serial port that fails on its first read, like an XBee adapter pulled out."""

    in_waiting = 0

    def read(self, n):
        raise serial.SerialException("device disconnected")

    def write(self, data):
        return len(data)

    def flush(self):
        pass

    def close(self):
        pass


def records(caplog, logger, level=None):
    return [r for r in caplog.records if r.name == logger and (level is None or r.levelno == level)]


def test_a_lost_port_and_its_reopen_are_logged(caplog):
    opened = []

    def open_port(name, baudrate, timeout):
        opened.append(name)
        if len(opened) == 2:
            raise LinkError(f"cannot open {name}: not there yet")
        return FlakyPort()

    caplog.set_level(logging.DEBUG, logger="groundstation")
    t = SerialTransport("/dev/ttyFAKE", open_port=open_port, backoff=(0.001, 0.002)).open()
    try:
        t.read()
    except LinkError:
        pass
    assert t.reopen(threading.Event())
    name = "groundstation.link.transport"
    assert [r.getMessage() for r in records(caplog, name, logging.INFO)] == [
        "link: /dev/ttyFAKE open at 57600 baud", "link: /dev/ttyFAKE open again"]
    lost = records(caplog, name, logging.WARNING)
    assert len(lost) == 1 and "lost (device disconnected); reopening" in lost[0].getMessage()
    assert "not there yet" in records(caplog, name, logging.DEBUG)[0].getMessage()


def test_a_commander_retry_and_a_nack_are_info(caplog):
    caplog.set_level(logging.INFO, logger="groundstation")
    c, _ = commander_for(None, "ack")
    assert c.send(Ping(), timeout=0.5, retries=3).ok
    name = "groundstation.link.commander"
    retries = records(caplog, name)      # a late scripted ACK on a loaded machine costs one more retry
    assert retries[0].getMessage() == "commander: no answer to PING within 0.5 s; retry 1 of 3"
    assert {r.levelno for r in retries} == {logging.INFO}
    caplog.clear()
    c, _ = commander_for("nack")
    assert not c.send(Ping(), timeout=0.5).ok
    nacks = [r for r in records(caplog, name) if "NACK" in r.getMessage()]
    assert [(r.levelno, r.getMessage()) for r in nacks] == [
        (logging.INFO, "commander: the Nano refused PING: BAD_VALUE (NACK)")]


def test_a_restarted_nano_and_lost_frames_are_warnings(caplog):
    caplog.set_level(logging.INFO, logger="groundstation")
    session = Session()
    enc = Encoder()
    frames = [enc.encode(boot()), enc.encode(dist(10))]
    enc.next_seq += 5                      # five frames lost on the radio
    frames += [enc.encode(dist(20)), enc.encode(boot())]
    session.feed(frames[0], 0.0)
    session.feed(b"".join(frames[1:3]), 20.0)
    session.feed(frames[3], 21.0)
    messages = [(r.levelno, r.getMessage()) for r in records(caplog, "groundstation.link.session")]
    assert (logging.INFO, "session: BOOT from the Nano (it started)") in messages
    assert any(level == logging.WARNING and "5 frames from the Nano lost" in m for level, m in messages)
    assert any(level == logging.WARNING and "it restarted" in m for level, m in messages)


def test_a_video_reconnect_is_a_warning(caplog):
    from groundstation.drone.video import FrameBuffer, VideoClient, VideoPipeline

    caplog.set_level(logging.INFO, logger="groundstation")
    server = StreamServer([(PAVE64[:3000], "close"), (PAVE64[:3000], "close")])
    client = VideoClient("127.0.0.1", server.port, VideoPipeline(FrameBuffer(capacity=8)), silence=0.2)
    client.start()
    try:
        deadline = time.monotonic() + 10.0
        while client.stats["connects"] < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        client.stop()
        server.close()
    messages = [(r.levelno, r.getMessage()) for r in records(caplog, "groundstation.drone.video")]
    assert (logging.INFO, f"video: connected to 127.0.0.1:{server.port}") in messages
    assert (logging.WARNING, f"video: reconnected to 127.0.0.1:{server.port} (connection 2)") in messages


def test_q_hides_info_and_warnings_and_v_shows_info():
    log = logging.getLogger("groundstation.link.transport")
    for verbose, quiet, shown in ((1, 0, ["info", "warning"]), (0, 0, ["warning"]), (0, 1, [])):
        stream = io.StringIO()
        logsetup.configure(verbose, quiet, stream=stream)
        try:
            log.info("info")
            log.warning("warning")
        finally:
            logsetup.configure()
        lines = stream.getvalue().splitlines()
        assert [line.rsplit(" ", 1)[-1] for line in lines] == shown, (verbose, quiet, lines)


def test_the_newest_checkout_is_named_in_the_header_and_copied(tmp_path, caplog):
    import json
    import os

    from groundstation.checkout import checkout_header, copy_checkout, newest_checkout

    flights = tmp_path / "flights"
    flights.mkdir()
    assert newest_checkout(flights) is None and checkout_header(None) == {"checkout": None}
    assert copy_checkout(None, flights / "f1") is None
    old, new, broken = (flights / f"checkout-{n}.json" for n in ("1", "2", "3"))
    old.write_text(json.dumps({"ok": False, "steps": []}))
    new.write_text(json.dumps({"ok": True, "steps": [], "finished": {"wall": "2026-12-17T10:00:00.000Z"}}))
    broken.write_text("{not json")
    for age, path in ((300, old), (200, new), (100, broken)):   # the broken one is the newest
        os.utime(path, (path.stat().st_mtime - age,) * 2)
    os.utime(broken, None)
    caplog.set_level(logging.INFO, logger="groundstation")
    found = newest_checkout(flights)
    assert found[0] == new
    assert any("checkout-3.json skipped" in r.getMessage() and r.levelno == logging.WARNING for r in caplog.records)
    assert checkout_header(found) == {"checkout": {"file": "checkout.json", "source": str(new), "ok": True,
                                                   "finished": "2026-12-17T10:00:00.000Z"}}
    folder = flights / "flight-1"
    folder.mkdir()
    copied = copy_checkout(found, folder)
    assert copied == folder / "checkout.json" and json.loads(copied.read_text())["ok"] is True
