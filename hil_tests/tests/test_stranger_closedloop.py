"""Issue 12, "the flight it tries to disturb goes on": a whole closed-loop rig flight (simnano, the
simulated AR.Drone 2.0, the ground station through ``closedloop.fly``) while a stranger's radio
writes to the same pty, at random moments, an unsigned SET_MODE PASSIVE, a SET_CONFIG signed with
the wrong key, a replay of the newest signed frame it heard from the ground station and a replay of
an older one (an old timestamp: a stranger without the key cannot sign a timestamp of its own).

Seen on 2026-12-17 (loaded machine, speed 0.5): the flight reaches the goal on the right with the
re-arm acknowledged; unsigned and wrongly signed frames are counted exactly; of 12 replays (7 of the
newest frame heard, 5 of an older one) HEALTH counted 5 as replayed and 0 as old, none answered or
obeyed: 7 replayed frames were refused without being counted -- the test fails on that."""

from __future__ import annotations

import json
import os
import random
import secrets
import threading
import time

from groundstation import protocol as p
from groundstation.signing import timestamp_now

SCENARIO = "side-1-left-d0"   # frontal obstacle, side obstacle on its left: only the right is free
MIN_GAP_S = 0.15              # of Nano time between stranger frames: above the 0.1 s gate after a refusal
MAX_GAP_S = 0.6
LISTEN_EVERY_S = 1.0          # wall seconds between reads of the UART log (it also holds the I2C log)


def heard_frames(data: bytes) -> list[bytes]:
    """Whole downlink frames in the bytes a radio on the channel heard (garbage skipped)."""
    frames, i = [], 0
    while i + 2 <= len(data):
        if data[i] != p.STX:
            i += 1
            continue
        n = data[i + 1] + 7
        if i + n > len(data):
            break
        frames.append(data[i:i + n])
        i += n
    return frames


class Stranger:
    """A second radio: listens to the downlink (simnano's UART log), writes write-only to the pty."""

    def __init__(self, rig, uart_log, seed=12):
        self.rig, self.uart_log, self.rng = rig, uart_log, random.Random(seed)
        self.key = secrets.token_bytes(32)
        self.stamp = timestamp_now() + 10**7   # its clock may run ahead: no help without the key
        self.sent = {"rx_unsigned": 0, "rx_bad_signature": 0, "replay": 0, "rx_old": 0}
        self.mine: set[bytes] = set()
        self.last_sent_nano_s = None
        self.error = None
        self._offset, self._heard = 0, b""
        self._heard_signed, self._listened = [], -LISTEN_EVERY_S

    def listen(self) -> list[bytes]:
        """The ground station's signed frames heard so far (re-read at most every LISTEN_EVERY_S)."""
        if time.monotonic() - self._listened < LISTEN_EVERY_S:
            return self._heard_signed
        self._listened = time.monotonic()
        self.rig.nano.stats()   # a control command flushes simnano's UART log
        with open(self.uart_log, "rb") as f:
            f.seek(self._offset)
            chunk = f.read()
        cut = chunk.rfind(b"\n") + 1
        self._offset += cut
        self._heard += bytes(int(line.split()[2], 16) for line in chunk[:cut].decode().splitlines()
                             if line.startswith("d "))
        # the test tells the ground station's frames by their mac; the stranger would by its own bytes
        self._heard_signed = [f for f in heard_frames(self._heard)
                              if f not in self.mine and p.verify_signature(f, self.rig.nano.link_key)]
        return self._heard_signed

    def frame(self, kind, k, heard):
        if kind == "rx_unsigned":
            return p.encode(p.SetMode(mode=p.OpMode.PASSIVE), seq=200 + k % 50)
        if kind == "rx_bad_signature":
            return p.encode(p.SetConfig(200, 180, 160, 3, 60, 10), seq=100 + k % 50, key=self.key, link_id=1,
                            timestamp=self.stamp + k)
        return heard[-1] if kind == "replay" else heard[0]

    def run(self, runner):
        radio = os.open(self.rig.port, os.O_WRONLY | os.O_NOCTTY)
        try:
            k = 0
            next_t = self.rig.nano.time + 1.0
            while runner.finished is None and runner.mission.state.value not in ("BRAKE_FOR_GOAL", "LAND", "DONE"):
                if self.rig.nano.time < next_t:
                    time.sleep(0.01)
                    continue
                heard = self.listen()
                kinds = ["rx_unsigned", "rx_bad_signature"] + (["replay"] if heard else []) + (["rx_old"] if len(heard) >= 2 else [])
                kind = self.rng.choice(kinds)
                frame = self.frame(kind, k, heard)
                if kind in ("rx_unsigned", "rx_bad_signature"):
                    self.mine.add(frame)
                os.write(radio, frame)
                self.last_sent_nano_s = self.rig.nano.time
                self.sent[kind] += 1
                k += 1
                next_t = self.rig.nano.time + self.rng.uniform(MIN_GAP_S, MAX_GAP_S)
        except Exception as exc:   # reported by the test, never lost in a thread
            self.error = exc
        finally:
            os.close(radio)


def test_a_stranger_radio_cannot_disturb_a_closed_loop_flight(tmp_path):
    from hilrig.closedloop import fly
    from hilrig.nano import build

    build()
    uart_log = tmp_path / "uart.log"
    strangers = []

    def attack(runner, rig):
        s = Stranger(rig, uart_log)
        s.thread = threading.Thread(target=s.run, args=(runner,), name="stranger", daemon=True)
        strangers.append(s)
        s.thread.start()

    result = fly(SCENARIO, tmp_path / "flight", speed=0.5, max_seconds=150.0,
                 nano_options={"uart_log": str(uart_log)}, on_runner=attack)
    s, = strangers
    s.thread.join(5.0)
    assert s.error is None, s.error
    c = result.checks
    # the flight went on: the goal on the free side, no collision, the re-arm acknowledged
    assert c["side"] == "right" and c["side_free"], c
    assert c["collisions"] == []
    assert c["rearm_ack"]
    assert c["landed"] and c["past_obstacle"] and result.finished.success and result.ok, c
    assert c["final_true_position"]["x"] >= c["goal_x"] - 0.2
    # every kind of stranger frame was sent through the approach and the re-arm (the ground station
    # signs few commands -- its configuration, the re-arms -- so the replays come late and fewer)
    assert s.sent["rx_unsigned"] >= 3 and s.sent["rx_bad_signature"] >= 3, s.sent
    assert s.sent["replay"] >= 1 and s.sent["replay"] + s.sent["rx_old"] >= 2, s.sent
    with open(result.folder / "flight.jsonl", encoding="utf-8") as f:
        records = [json.loads(line) for line in f]
    health = [r["message"] for r in records if r.get("event") == "NanoMessage" and r["message"]["name"] == "HEALTH"]
    assert health and health[-1]["time_ms"] / 1000.0 > s.last_sent_nano_s, "no HEALTH after the last attack"
    h = health[-1]
    # each refusal counted: the replay of the newest frame heard is a replay, or an old one when the
    # ground station sent a newer command between the stranger's listening and its writing
    assert h["rx_unsigned"] == s.sent["rx_unsigned"], (h, s.sent)
    assert h["rx_bad_signature"] == s.sent["rx_bad_signature"], (h, s.sent)
    assert h["rx_replayed"] + h["rx_old"] == s.sent["replay"] + s.sent["rx_old"], (h, s.sent)
    assert h["rx_old"] >= s.sent["rx_old"], (h, s.sent)
    assert h["key_state"] == p.KeyState.SET
    # no stranger frame was answered: the ground station's commands are all its link saw answered
    modes = [r["message"] for r in records if r.get("event") == "NanoMessage" and r["message"]["name"] == "MODE"]
    assert (p.OpMode.PASSIVE, p.ModeReason.COMMAND) not in [(m["mode"], m["reason"]) for m in modes]
