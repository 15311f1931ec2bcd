"""Frame selection for a trigger on synthetic timelines: 0 and 400 ms latency, jitter, clock wrap."""

from dataclasses import dataclass

import numpy as np
import pytest

from groundstation.drone.framesync import FrameSelector, PaveClock
from groundstation.drone.video import FrameBuffer

PERIOD = 1 / 30


@dataclass
class Frame:
    timestamp_ms: int
    capture: float   # true capture time on the laptop clock (the test's ground truth)
    arrival: float


def timeline(latency, *, seconds=20.0, seed=0, drone_offset_ms=(1 << 32) - 7000, spikes=True):
    """Frames captured at ~30 fps; arrival = capture + latency + jitter (Wi-Fi, TCP bursts)."""
    rng = np.random.default_rng(seed)
    frames, t = [], 5.0  # laptop monotonic time of the first capture
    while t < 5.0 + seconds:
        jitter = rng.exponential(0.012)
        if spikes and rng.random() < 0.05:
            jitter += rng.uniform(0.05, 0.25)  # a stalled Wi-Fi burst
        ts = (drone_offset_ms + round((t - 5.0) * 1000)) % (1 << 32)  # wraps after 7 s
        frames.append(Frame(ts, t, t + latency + jitter))
        t += PERIOD + rng.normal(0, 0.002)
    # TCP delivers in order: a late frame holds back the ones behind it.
    for a, b in zip(frames, frames[1:]):
        b.arrival = max(b.arrival, a.arrival)
    return frames


def run_triggers(frames, latency, triggers, *, assumed_latency=None):
    selector = FrameSelector(latency if assumed_latency is None else assumed_latency)
    errors, latest_errors = [], []
    buffer, i = [], 0
    for trigger in triggers:
        now = trigger + latency + 0.3  # when frame_for gives up waiting at the latest
        while i < len(frames) and frames[i].arrival <= now:
            selector.observe(frames[i].timestamp_ms, frames[i].arrival)
            buffer.append(frames[i])
            i += 1
        window = buffer[-90:]
        match = selector.select(window, trigger)
        errors.append(match.frame.capture - trigger)
        # What the paper did: take the newest frame when the trigger arrives.
        newest = [f for f in window if f.arrival <= trigger + 0.005]
        latest_errors.append(newest[-1].capture - trigger)
    return np.array(errors), np.array(latest_errors)


@pytest.mark.parametrize("latency", [0.0, 0.4])
def test_selection_error_within_one_frame_period(latency):
    frames = timeline(latency)
    rng = np.random.default_rng(1)
    triggers = np.sort(rng.uniform(8.0, 24.0, 60))
    errors, latest = run_triggers(frames, latency, triggers)
    assert np.max(np.abs(errors)) <= PERIOD
    # The nearest frame is at most half a period away; the estimate adds only a few ms.
    assert np.mean(np.abs(errors)) < 0.6 * PERIOD
    if latency:
        # Taking the newest frame would be a whole latency late (older picture): the test means something.
        assert np.median(latest) < -0.3


def test_a_wrong_latency_estimate_shifts_the_choice_by_that_much():
    frames = timeline(0.4)
    triggers = np.linspace(8.0, 20.0, 30)
    errors, _ = run_triggers(frames, 0.4, triggers, assumed_latency=0.3)
    # Believing the stream 100 ms faster than it is picks frames about 100 ms too early... in capture.
    assert np.median(errors) == pytest.approx(-0.1, abs=PERIOD)


def test_min_delay_filter_ignores_late_frames():
    clock = PaveClock(window_s=10.0)
    rng = np.random.default_rng(3)
    for k in range(300):
        arrival = 100.0 + k / 30
        ts = 5_000_000 + round(k / 30 * 1000)
        clock.observe(ts, arrival + 0.2 + rng.exponential(0.02) + (0.3 if k % 7 == 0 else 0))
    # offset = arrival - drone time of the luckiest frame = 100 - 5000 + 0.2 (+ ms rounding)
    assert clock.offset == pytest.approx(100.0 - 5000.0 + 0.2, abs=0.002)


def test_timestamp_wrap_and_drone_restart():
    clock = PaveClock()
    clock.observe((1 << 32) - 10, 50.0)
    assert clock.unwrap(20) == (1 << 32) + 20  # 30 ms later, across the wrap
    clock.observe(20, 50.03)
    assert clock.to_local(20) == pytest.approx(50.03, abs=1e-6)
    # The drone rebooted: its clock is back near zero; the old offset must go.
    clock = PaveClock()
    clock.observe(5_000_000, 50.0)
    clock.observe(1000, 80.0)
    assert clock.restarts == 1
    assert clock.to_local(1000) == pytest.approx(80.0)


def test_window_forgets_old_samples_so_drift_is_followed():
    clock = PaveClock(window_s=2.0)
    clock.observe(0, 10.0)          # a lucky early sample with a small delay
    for k in range(1, 200):
        clock.observe(k * 33, 10.05 + k * 0.033)  # later ones all 50 ms slower (clock drift, path change)
    assert clock.offset == pytest.approx(10.05, abs=0.002)


def test_is_final_and_empty_cases():
    selector = FrameSelector(0.1)
    assert selector.select([], 1.0) is None and not selector.is_final([], 1.0)
    frames = [Frame(1000 + 33 * k, 0.0, 0.0) for k in range(10)]
    assert selector.select(frames, 1.0) is None  # nothing observed yet: no clock
    for f in frames:
        selector.observe(f.timestamp_ms, 2.0 + (f.timestamp_ms - 1000) / 1000 + 0.1)
    # capture = arrival - latency: frame k was captured at 2.0 + 0.033 k
    match = selector.select(frames, 2.07)
    assert match.frame is frames[2] and match.error_s == pytest.approx(-0.004, abs=1e-6)
    assert selector.is_final(frames, 2.2) and not selector.is_final(frames, 2.4)
    assert selector.expected_arrival(2.0) == pytest.approx(2.1)
    with pytest.raises(ValueError, match="latency"):
        FrameSelector(-0.1)


def test_frame_buffer_wait_for():
    buffer = FrameBuffer(capacity=3)
    assert not buffer.wait_for(lambda frames: len(frames) > 0, 0.05)
    for k in range(5):
        buffer.append(Frame(k, 0, 0))
    assert len(buffer) == 3 and buffer.total == 5 and buffer.latest().timestamp_ms == 4
    assert buffer.wait_total(5, 0.01)


@dataclass
class Decoded:
    timestamp_ms: int
    arrival: float
    decoded_at: float


def test_newest_takes_the_frame_decoded_last_before_the_trigger_arrived():
    """The paper's selection: whatever frame was newest when the TRIGGER reached the laptop, a whole
    latency older than the trigger, against the matched frame a few ms from it."""
    latency = 0.4
    selector = FrameSelector(latency)
    frames = []
    for k in range(60):          # captured at 10.0 + k / 30 s, arriving 0.4 s later, decoded 8 ms after that
        capture = 10.0 + k / 30
        f = Decoded(5000 + round(k * 1000 / 30), capture + latency, capture + latency + 0.008)
        selector.observe(f.timestamp_ms, f.arrival)
        frames.append(f)
    trigger = 11.0               # the LIDAR crossed its threshold; the TRIGGER arrives 30 ms later
    match = selector.newest(frames, trigger + 0.03, trigger)
    # decoded by 11.03: captured at or before 11.03 - 0.408 = 10.622, i.e. frame 18 (10.6 s)
    assert match.frame is frames[18] and match.candidates == 19
    assert match.error_s == pytest.approx(10.6 - trigger, abs=0.002)   # ~0.4 s early: the whole latency
    assert abs(selector.select(frames, trigger).error_s) <= PERIOD / 2   # the matched frame, for contrast
    # a frame that arrived but was not decoded yet is not the newest; without trigger_time the arrival is
    # the reference; nothing decoded yet: no frame
    assert selector.newest(frames, frames[5].decoded_at - 0.001).frame is frames[4]
    assert selector.newest(frames, 11.03).error_s == pytest.approx(10.6 - 11.03, abs=0.002)
    assert selector.newest(frames, 1.0) is None and selector.newest([], 11.0) is None
    # before the drone's clock is known the choice is the same; only its error is unknown
    blind = FrameSelector(latency).newest(frames, trigger + 0.03, trigger)
    assert blind.frame is frames[18] and blind.capture_time is None and blind.error_s == 0.0
