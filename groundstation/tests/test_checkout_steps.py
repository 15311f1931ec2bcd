"""The check-out's steps judged on scripted Nano messages (a fake link): what fails, and says why."""

from __future__ import annotations

import time

import pytest

from groundstation.checkout import Checkout, Step
from groundstation.errors import LinkError
from groundstation.link import Received
from groundstation.protocol import (Ack, Config, Distance, DistFlag, GetConfig, Mode, ModeReason, OpMode, Ping,
                                    SetMode, Trigger)
from groundstation.settings import defaults


class _Outcome:
    def __init__(self, answer=None, error=None):
        self.answer, self.error = answer, error

    def check(self):
        if self.error is not None:
            raise self.error
        return self.answer


class _Commander:
    def __init__(self, link):
        self.link = link

    def send(self, message, timeout=0.5, retries=3):
        try:
            return _Outcome(self.link.answer(message))
        except LinkError as exc:
            return _Outcome(error=exc)


class FakeLink:
    """Answers commands at once; ``script[command name]`` lists the messages the Nano sends after it."""

    def __init__(self, script=None, *, ping_fails=0):
        self.queue, self.script, self.ping_fails = [], script or {}, ping_fails
        self.commander = _Commander(self)
        self.stats = {"frames_ok": 0, "lost": 0, "crc_errors": 0, "bad_length": 0, "unknown_msgid": 0,
                      "version_mismatch": 0}
        self.t_ms = 0

    def push(self, message):
        self.stats["frames_ok"] += 1
        self.queue.append(Received(message, time.monotonic()))

    def answer(self, message):
        self.t_ms += 10
        if isinstance(message, Ping):   # meanwhile the Nano reports at 10 Hz on its clock
            self.distance_ms = getattr(self, "distance_ms", 1000) + 100
            self.push(Distance(time_ms=self.distance_ms, distance_cm=300, raw_cm=300, signal=120, flags=DistFlag.VALID))
        if isinstance(message, Ping) and self.ping_fails:
            self.ping_fails -= 1
            raise LinkError("no ACK for PING after 1 attempts of 0.5 s")
        for m in self.script.pop(type(message).NAME, []):    # the first such command's script
            self.push(m)
        if isinstance(message, SetMode):
            self.push(Mode(time_ms=self.t_ms + 1, mode=message.mode, reason=ModeReason.COMMAND))
        return Ack(time_ms=self.t_ms, cmd_msgid=message.ID, cmd_seq=0)

    def wait_for(self, kind, timeout=5.0, predicate=None):
        for i, item in enumerate(self.queue):
            if isinstance(item.message, kind) and (predicate is None or predicate(item.message)):
                return self.queue.pop(i)
        raise LinkError(f"no {kind.NAME} from the Nano within {timeout:g} s")

    def get(self, timeout=None):
        if self.queue:
            return self.queue.pop(0)
        time.sleep(min(timeout or 0, 0.01))
        return None

    def drain(self):
        out, self.queue = self.queue, []
        return out


CONFIG = Config(time_ms=20, threshold1_cm=150, threshold2_cm=135, threshold3_cm=120, hysteresis_cm=3, safety_cm=60,
                distance_rate_hz=10)


def checkout(link, answers=("",)):
    answers = list(answers)
    return Checkout(link, lambda: None, defaults(), seconds=1.0, ask=lambda prompt: answers.pop(0) if answers else "",
                    say=lambda text: None, trigger_timeout=0.3)


def test_triggers_out_of_order_or_missing_fail_and_say_which():
    link = FakeLink({"SET_MODE": [Trigger(time_ms=100, index=1, threshold_cm=150, measured_cm=150),
                                  Trigger(time_ms=900, index=3, threshold_cm=120, measured_cm=119),
                                  Mode(time_ms=901, mode=OpMode.PASSIVE, reason=ModeReason.THIRD_TRIGGER)]})
    c = checkout(link)
    c.config = CONFIG
    trig, rearm = c.triggers()
    assert not trig.passed and trig.measured == "TRIGGER 1 at 150 cm, TRIGGER 3 at 119 cm; no PASSIVE"
    assert rearm.passed and rearm.measured == "ACK, MODE ACTIVE (COMMAND)"


def test_a_trigger_far_under_its_threshold_fails():
    link = FakeLink({"SET_MODE": [Trigger(time_ms=100 + i, index=i, threshold_cm=t, measured_cm=m)
                                  for i, t, m in ((1, 150, 150), (2, 135, 110), (3, 120, 109))]
                     + [Mode(time_ms=200, mode=OpMode.PASSIVE, reason=ModeReason.THIRD_TRIGGER)]})
    c = checkout(link)
    c.config = CONFIG
    trig, _ = c.triggers()
    assert not trig.passed and "then PASSIVE" in trig.measured      # in order, but TRIGGER 2 came 25 cm late


def test_radio_counts_unanswered_pings_and_the_lidar_rate_on_the_nanos_clock():
    link = FakeLink({"GET_CONFIG": [CONFIG]}, ping_fails=1)
    radio, lidar = checkout(link).radio()
    assert not radio.passed and radio.values["answered"] == radio.values["pings"] - 1
    assert lidar.passed and lidar.values["rate_hz"] == pytest.approx(10.0)


def test_wall_reading_off_the_typed_distance_fails(monkeypatch):
    import groundstation.checkout as co

    link = FakeLink()
    monkeypatch.setattr(co, "WALL_SECONDS", 0.2)
    c = checkout(link, answers=["abc", "250"])     # a bad answer is asked again
    real_pump = c.msgs.pump

    def pump(wait=0.0):
        link.push(Distance(time_ms=1, distance_cm=262, raw_cm=262, signal=100, flags=DistFlag.VALID))
        return real_pump(wait)

    c.msgs.pump = pump
    step = c.lidar_wall()
    assert not step.passed and step.values["typed_cm"] == 250.0 and step.values["median_cm"] == 262
    assert "(+12.0 cm)" in step.measured


def test_a_step_that_cannot_run_is_a_fail_and_the_others_still_run(tmp_path):
    class Gone(FakeLink):
        def answer(self, message):
            raise LinkError("no ACK for GET_CONFIG after 4 attempts of 0.5 s (the port went away)")

    c = checkout(Gone(), answers=["nope", "nope", "nope"])
    c.open_drone = lambda: (_ for _ in ()).throw(LinkError("no navdata"))
    report = c.run(port="loop://", address="127.0.0.1")
    names = [s.name for s in report.steps]
    assert names == ["radio", "lidar wall", "triggers", "drone", "video", "camera file"]
    assert not report.ok and report.steps[0].measured.startswith("error: no ACK for GET_CONFIG")
    assert report.steps[1].measured == "no distance typed" and report.steps[-1].passed
    saved = report.save(tmp_path / "r.json")
    assert '"ok": false' in saved.read_text()
    assert Step("x", "a", "b", True).line() == "PASS  x            expected a; measured b"
