"""Issue 12, "the flight it tries to disturb goes on": a whole closed-loop rig flight (simnano, the
simulated AR.Drone 2.0, the ground station through ``closedloop.fly``) while a stranger's radio
writes to the same pty, at random moments, an unsigned SET_MODE PASSIVE, a SET_CONFIG signed with
the wrong key, a replay of the newest command the Nano answered (it hears both directions), and a
frame with an old timestamp (a SET_MODE PASSIVE recorded from an earlier flight: the test signs it
with the rig's key one day back, as the ground station did then).

The counts are exact. After the flight the test walks the bytes the Nano's UART received (simnano's
UART log) through the Nano's rules -- a command of the ground station is accepted when the Nano
answered it, else it was throttled; a replay of the newest accepted timestamp of its link is
replayed, an older one old -- and HEALTH must show exactly those numbers, nothing in rx_rejected or
rx_garbage.

History (docs/security.md, "Counting what a stranger sends"): the first runs counted 10 of 14 replays.
The four missing ones came right after the same replay, and the Nano's frame decoder dropped them as
radio duplicates (same SEQ and CRC) before the signature check, counted nowhere in HEALTH. The
firmware now hands such copies to the check (``keep_duplicates``)."""

from __future__ import annotations

import json
import os
import random
import secrets
import threading
import time

from groundstation import protocol as p
from groundstation.signing import TICKS_PER_S, timestamp_now

SCENARIO = "side-1-left-d0"   # frontal obstacle, side obstacle on its left: only the right is free
MIN_GAP_S = 0.25              # of Nano time between stranger frames: the 0.1 s gate after a refusal, with
                              # room for the lag of the time reports the stranger reads (0.05 s apart)
MAX_GAP_S = 0.6
LISTEN_EVERY_S = 1.0          # wall seconds between reads of the UART log (it also holds the I2C log)
GATE_S = p.SIGN_CHECK_GAP_MS / 1000.0


def frames_in(data: list[tuple[float, int]]) -> list[tuple[float, bytes]]:
    """(time of the last byte, frame) of the whole frames in timed bytes (garbage skipped)."""
    frames, i = [], 0
    while i + 2 <= len(data):
        if data[i][1] != p.STX:
            i += 1
            continue
        n = data[i + 1][1] + 7
        if i + n > len(data):
            break
        frames.append((data[i + n - 1][0], bytes(b for _, b in data[i:i + n])))
        i += n
    return frames


def read_uart_log(lines: list[str]) -> dict[str, list[tuple[float, int]]]:
    """simnano's UART log lines ("d|u time byte") as timed bytes per direction."""
    out = {"d": [], "u": []}
    for line in lines:
        if line[:2] in ("d ", "u "):   # the log also holds the I2C transfers
            kind, t, b = line.split()
            out[kind].append((float(t), int(b, 16)))
    return out


def signature(frame: bytes) -> tuple[int, int]:
    """(link id, timestamp) of a signed downlink frame."""
    sig = frame[5 + frame[1] - p.SIGNATURE_LEN:5 + frame[1]]
    return sig[0], int.from_bytes(sig[1:7], "little")


def answered(uplink: list[tuple[float, int]]) -> list[tuple[float, int, int]]:
    """(time, msgid, seq) of the commands the Nano answered (ACK or NACK) in its uplink bytes."""
    out = []
    for t, f in frames_in(uplink):
        m = p.decode_frame(f)
        if isinstance(m, (p.Ack, p.Nack)):
            out.append((t, int(m.cmd_msgid), m.cmd_seq))
    return out


class Stranger:
    """A second radio: listens to both directions (simnano's UART log), writes write-only to the pty."""

    def __init__(self, rig, uart_log, seed=12):
        self.rig, self.uart_log, self.rng = rig, uart_log, random.Random(seed)
        self.key = secrets.token_bytes(32)
        self.stamp = timestamp_now() + 10**7   # its clock may run ahead: no help without the key
        self.sent = {"unsigned": 0, "bad_signature": 0, "replay": 0, "old": 0}
        self.writes: list[bytes] = []     # every frame written, in order
        self.originated: set[bytes] = set()   # those not copied from the ground station
        self.error = None
        self._offset, self._log = 0, {"d": [], "u": []}
        self._answered_frames, self._listened = [], -LISTEN_EVERY_S

    def listen(self) -> list[bytes]:
        """The ground station's commands the Nano answered, oldest first (re-read every LISTEN_EVERY_S)."""
        if time.monotonic() - self._listened < LISTEN_EVERY_S:
            return self._answered_frames
        self._listened = time.monotonic()
        self.rig.nano.stats()   # a control command flushes simnano's UART log
        with open(self.uart_log, "rb") as f:
            f.seek(self._offset)
            chunk = f.read()
        cut = chunk.rfind(b"\n") + 1
        self._offset += cut
        for kind, timed in read_uart_log(chunk[:cut].decode().splitlines()).items():
            self._log[kind] += timed
        acks = {(msgid, seq) for _, msgid, seq in answered(self._log["u"])}
        self._answered_frames = list(dict.fromkeys(
            f for _, f in frames_in(self._log["d"])
            if f not in self.originated and len(f) > 7 + p.SIGNATURE_LEN and (f[4], f[3]) in acks))
        return self._answered_frames

    def frame(self, kind, k, heard):
        if kind == "unsigned":
            return p.encode(p.SetMode(mode=p.OpMode.PASSIVE), seq=200 + k % 50)
        if kind == "bad_signature":
            return p.encode(p.SetConfig(200, 180, 160, 3, 60, 10), seq=100 + k % 50, key=self.key, link_id=1,
                            timestamp=self.stamp + k)
        if kind == "replay":
            return heard[-1]
        link, stamp = signature(heard[0])   # recorded a day earlier, when the Nano accepted it
        return p.encode(p.SetMode(mode=p.OpMode.PASSIVE), seq=k % 256, key=self.rig.nano.link_key,
                        link_id=link, timestamp=stamp - 86400 * TICKS_PER_S - k)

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
                kinds = ["unsigned", "bad_signature"] + (["replay", "old"] if heard else [])
                kind = self.rng.choice(kinds)
                frame = self.frame(kind, k, heard)
                if kind != "replay":
                    self.originated.add(frame)
                os.write(radio, frame)
                self.writes.append(frame)
                self.sent[kind] += 1
                k += 1
                next_t = self.rig.nano.time + self.rng.uniform(MIN_GAP_S, MAX_GAP_S)
        except Exception as exc:   # reported by the test, never lost in a thread
            self.error = exc
        finally:
            os.close(radio)


def expected_counts(log: dict, stranger, key: bytes) -> dict:
    """HEALTH's refusal counters the Nano's rules give for what its UART received."""
    acks = answered(log["u"])
    counts = {"rx_unsigned": 0, "rx_bad_signature": 0, "rx_replayed": 0, "rx_old": 0, "rx_throttled": 0}
    newest: dict[int, int] = {}   # link id -> newest accepted timestamp
    seen, refused_at = set(), -1.0
    stranger_frames = 0
    for t, f in frames_in(log["d"]):
        signed = len(f) > 7 + p.SIGNATURE_LEN
        from_ground_station = signed and f not in seen and f not in stranger.originated and p.verify_signature(f, key)
        seen.add(f)
        if from_ground_station:
            # accepted when answered (a retry is a new frame, so an answer names this one), else throttled
            if any(t <= ta <= t + 1.0 and (msgid, seq) == (f[4], f[3]) for ta, msgid, seq in acks):
                link, stamp = signature(f)
                newest[link] = max(newest.get(link, 0), stamp)
            else:
                counts["rx_throttled"] += 1
            continue
        stranger_frames += 1
        if not signed:
            counts["rx_unsigned"] += 1
            continue
        assert t - refused_at >= GATE_S + 0.02, f"a stranger frame {t - refused_at:.3f} s after a refusal: raise MIN_GAP_S"
        refused_at = t
        if not p.verify_signature(f, key):
            counts["rx_bad_signature"] += 1
            continue
        link, stamp = signature(f)
        assert link in newest and stamp <= newest[link], "a stranger's frame the Nano would accept"
        counts["rx_replayed" if stamp == newest[link] else "rx_old"] += 1
    assert stranger_frames == len(stranger.writes), "the Nano's UART did not receive every stranger frame"
    return counts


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

    result = fly(SCENARIO, tmp_path / "flight", max_seconds=150.0,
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
    # every kind of stranger frame was sent (the ground station signs few commands -- the re-arm --
    # so the replays and old frames come late and fewer)
    assert s.sent["unsigned"] >= 3 and s.sent["bad_signature"] >= 3, s.sent
    assert s.sent["replay"] >= 1 and s.sent["old"] >= 1, s.sent

    log = read_uart_log(uart_log.read_text().splitlines())
    expected = expected_counts(log, s, s.rig.nano.link_key)
    with open(result.folder / "flight.jsonl", encoding="utf-8") as f:
        records = [json.loads(line) for line in f]
    health = [r["message"] for r in records if r.get("event") == "NanoMessage" and r["message"]["name"] == "HEALTH"]
    last_fed = log["d"][-1][0]
    assert health and health[-1]["time_ms"] / 1000.0 > last_fed + 0.1, "no HEALTH after the last downlink byte"
    h = health[-1]
    assert {k: h[k] for k in expected} == expected, (h, s.sent)
    # a replay of the newest answered command is old when a newer one came between listening and writing
    assert expected["rx_replayed"] + expected["rx_old"] == s.sent["replay"] + s.sent["old"], (expected, s.sent)
    assert expected["rx_replayed"] >= 1 and expected["rx_old"] >= 1, expected
    # nothing broken on the way: no byte lost or outside a frame, no frame rejected
    assert h["rx_rejected"] == 0 and h["rx_garbage"] == 0, h
    assert h["key_state"] == p.KeyState.SET
    # no stranger frame was answered or obeyed
    modes = [r["message"] for r in records if r.get("event") == "NanoMessage" and r["message"]["name"] == "MODE"]
    assert (p.OpMode.PASSIVE, p.ModeReason.COMMAND) not in [(m["mode"], m["reason"]) for m in modes]
