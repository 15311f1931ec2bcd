"""The tick diagnosis's own parts, without flying: its hooks come off again and its figures."""

from __future__ import annotations

import sys

import pytest

from hilrig.bench import ticks


def test_the_hooks_measure_the_runners_sleep_and_tick_and_come_off_again():
    import groundstation.mission.runner as runner_module
    from groundstation.mission.flightlog import FlightLog

    before = (runner_module.time, runner_module.Runner._tick, runner_module.shorten_switch_interval, FlightLog.batch,
              runner_module.ask_realtime)
    probe = ticks.TickProbe()
    with probe.installed(fixed=False):
        assert runner_module.shorten_switch_interval() == sys.getswitchinterval()   # "before": left as it is
        assert runner_module.ask_realtime() is False
        runner_module.time.sleep(0.001)
    assert (runner_module.time, runner_module.Runner._tick, runner_module.shorten_switch_interval,
            FlightLog.batch, runner_module.ask_realtime) == before
    (late, queue, wakeups), = probe.sleeps
    assert late >= 0.0 and queue >= 0.0 and wakeups >= 1


def test_the_figures_of_one_flight():
    probe = ticks.TickProbe()
    probe.sleeps = [(0.5, 0.5, 1), (3.0, 0.5, 2), (4.0, 3.5, 1), (0.2, 0.0, 1)]
    probe.work_ms = [0.5, 0.5, 2.5, 0.5]
    fig = ticks.flight_figures(probe, [40.0, 40.0, 44.0, 36.0])
    assert fig["sd"] == pytest.approx(8 ** 0.5)     # the population sd of 40, 40, 44, 36
    assert fig["late_2"] == 50.0 and fig["late_2_not_queue"] == 25.0 and fig["woke_again"] == 25.0
    assert fig["work_2"] == 25.0 and fig["late_mean"] == pytest.approx(1.925)


@pytest.mark.parametrize("args, what", [(["--pairs", "0"], "--pairs"), (["--speed", "9"], "--speed")])
def test_a_bad_argument_is_one_line_and_status_2(args, what, capsys):
    assert ticks.main(args) == 2
    assert what in capsys.readouterr().err
