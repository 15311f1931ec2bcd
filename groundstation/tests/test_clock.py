"""The one clock-offset estimator (Nano, PaVE video, the rig's rate) and the mission clock."""

import numpy as np
import pytest

from groundstation.clock import ClockOffset, FlightClock


def test_minimum_delay_is_the_offset_late_messages_do_not_move_it():
    clock = ClockOffset(window_s=10.0)
    assert clock.offset is None and clock.to_local(1.0) is None
    rng = np.random.default_rng(3)
    for k in range(300):
        device = 5000.0 + k / 30
        clock.observe(device, 100.0 + k / 30 + 0.2 + rng.exponential(0.02) + (0.3 if k % 7 == 0 else 0))
    assert clock.offset == pytest.approx(100.0 - 5000.0 + 0.2, abs=0.002)
    assert clock.to_local(5010.0) == pytest.approx(110.2, abs=0.002)
    assert clock.observed == 300


def test_the_window_forgets_old_samples_so_drift_is_followed():
    clock = ClockOffset(window_s=2.0)
    clock.observe(0.0, 10.0)          # a lucky early sample
    for k in range(1, 200):
        clock.observe(k * 0.033, 10.05 + k * 0.033)  # later ones all 50 ms slower
    assert clock.offset == pytest.approx(10.05, abs=1e-9)


def test_a_device_at_half_rate_maps_onto_the_laptop_clock():
    # the rig at half speed: the device's clock advances 0.5 s per laptop second
    clock = ClockOffset(rate=0.5)
    for k in range(50):
        clock.observe(2.0 + 0.05 * k, 1000.0 + 0.1 * k + 0.010 + (0.02 if k % 3 else 0.0))
    # device 2.0 s was at laptop 1000.0; device 2.5 s is 1 laptop second later (+10 ms minimum delay)
    assert clock.to_local(2.5) == pytest.approx(1001.010, abs=1e-9)


def test_reset_forgets_everything():
    clock = ClockOffset()
    clock.observe(1.0, 2.0)
    clock.reset()
    assert clock.offset is None


@pytest.mark.parametrize("kw", [dict(window_s=0), dict(rate=-1), dict(rate=float("nan")), dict(window_s="x")])
def test_bad_arguments_name_the_parameter(kw):
    name = next(iter(kw))
    with pytest.raises(ValueError, match=name):
        ClockOffset(**kw)


def test_flight_clock_counts_mission_seconds_from_start():
    now = [50.0]
    clock = FlightClock(monotonic=lambda: now[0])
    clock.start()
    now[0] = 52.5
    assert clock.now() == 2.5 and clock.to_mission(51.0) == 1.0 and clock.rate == 1.0
    assert clock.local_seconds(3.0) == 3.0


def test_a_clock_of_another_rate_is_a_subclass_away():
    class Half(FlightClock):
        rate = 0.5

    now = [0.0]
    clock = Half(monotonic=lambda: now[0])
    clock.start()
    now[0] = 4.0
    assert clock.now() == 2.0 and clock.local_seconds(1.0) == 2.0
    with pytest.raises(ValueError, match="monotonic"):
        FlightClock(monotonic=3)
