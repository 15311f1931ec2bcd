"""groundstation.link and its commands against the simulated Nano running the compiled firmware:
the port vanishing and coming back, link impairments up to a bit error rate of 1e-3, the CLI."""

from __future__ import annotations

import json
import time

import pytest

from groundstation import cli
from groundstation.errors import LinkError
from groundstation.link import LinkStatus
from groundstation.protocol import Health, Ping, StreamDecoder
from hilrig.nano import Profile


def uart_truth(path):
    """Every message the firmware's UART sent, decoded from simnano's UART log (before impairments)."""
    lines = path.read_text().splitlines()
    data = bytes(int(line.split()[2], 16) for line in lines if line.startswith("u "))
    return StreamDecoder().feed(data)


def test_port_vanishing_and_coming_back(nano_flight):
    statuses = []
    flight = nano_flight(profile=Profile().distance(0, 300), link_options=dict(
        backoff=(0.02, 0.2), on_status=lambda s, text: statuses.append((s, text))))
    flight.run(1.5)
    assert flight.link.status == LinkStatus.CONNECTED
    flight.sim.unplug()
    flight.run(1.5)  # the Nano talks on, nobody hears it
    deadline = time.monotonic() + 5
    while flight.link.status != LinkStatus.LOST and time.monotonic() < deadline:
        time.sleep(0.01)
    assert flight.link.status == LinkStatus.LOST
    assert "lost" in flight.link.status_text and "reopening" in flight.link.status_text
    flight.sim.replug()
    deadline = time.monotonic() + 5
    while flight.link.status != LinkStatus.CONNECTED and time.monotonic() < deadline:
        time.sleep(0.01)
    assert flight.link.status == LinkStatus.CONNECTED and flight.link.stats["reopens"] == 1
    ack = flight.command(Ping(), timeout=0.5, retries=3)
    assert ack.cmd_msgid == Ping.ID
    flight.run(2.5)
    health = flight.messages(Health)
    assert health[-1].time_ms > 4000, "messages after the port came back"
    # the frames sent while unplugged are counted as lost through the sequence numbers
    assert flight.link.stats["lost"] >= 10
    assert [s for s, _ in statuses].count(LinkStatus.LOST) >= 1


@pytest.mark.parametrize("impairment", [
    dict(ber=1e-4),
    dict(ber=1e-3),
    dict(drop=1e-2),
    dict(burst=(5e-3, 8)),
    dict(ber=1e-3, drop=2e-3, burst=(2e-3, 5)),
])
def test_impaired_link_accepts_no_corrupted_message(nano_flight, tmp_path, impairment):
    log = tmp_path / "uart.log"
    profile = Profile().noise(1.0).distance(0, 250).hold(1.0).move_to(90, speed_cm_s=40).hold(1.0)
    flight = nano_flight(profile=profile, uart_log=log, seed=7, **impairment)
    flight.sim.command("distance 250")  # nothing else: the profile gives the approach
    flight.sim.resume()
    acks = unanswered = 0
    while flight.sim.time < profile.end:
        try:
            ack = flight.link.commander.send(Ping(), timeout=0.3, retries=8).check()
        except LinkError:
            # at the worst impairment about 2 % of the bytes are damaged, so a PING and its ACK are lost
            # together some 40 % of the time; on a loaded machine 9 losses in a row happened (CI on 49f8c51)
            unanswered += 1
            continue
        assert ack.cmd_msgid == Ping.ID
        acks += 1
        time.sleep(0.02)
    flight.sim.pause()
    flight.settle()
    # commands got through the impaired link (how many in the 6 simulated seconds depends on the machine's
    # load: on a busy CI machine 4 at drop=1e-2, from 8 retries of 0.3 s each), nearly always at once
    assert acks >= 2 and unanswered <= acks, (acks, unanswered)

    truth = uart_truth(log)
    sent = {(m.seq, m) for m in truth}
    received = [r.message for r in flight.received]
    assert received, "nothing got through"
    for m in received:
        assert (m.seq, m) in sent, f"accepted a message the Nano never sent: {m}"
    stats = flight.link.stats
    # every frame that did not get through, between the first and the last that did, is counted as
    # lost (frames_ok includes the TRIGGER copies the link then set aside)
    index = [i for i, m in enumerate(truth) if (m.seq, m) in {(x.seq, x) for x in received}]
    assert stats["lost"] == index[-1] - index[0] + 1 - stats["frames_ok"], stats
    assert stats["duplicates"] == 0
    sim = flight.sim.stats()["link"]
    damaged = sim["up_flipped_bits"] + sim["up_dropped"] + sim["up_burst_bytes"]
    expected = sim["up_bytes"] * (8 * impairment.get("ber", 0) + impairment.get("drop", 0)
                                  + impairment.get("burst", (0, 0))[0])
    if expected >= 7:  # the impairment really happened (Poisson: P(none) < 0.1 %)
        assert damaged > 0, sim
    if sim["up_flipped_bits"] + sim["up_burst_bytes"] + sim["up_dropped"]:
        # the damage was seen: a frame rejected, or its STX lost and its bytes skipped as garbage
        assert stats["crc_errors"] + stats["bad_length"] + stats["unknown_msgid"] + stats["garbage_bytes"] > 0
    # the Nano counted the corrupted commands it rejected (a few, so that one lands before a HEALTH
    # and not all of them on an STX, which makes garbage rather than a rejected frame)
    if sim["down_flipped_bits"] + sim["down_burst_bytes"] >= 5:
        assert max(h.rx_rejected for h in flight.messages(Health)) > 0


def test_cli_listen_ping_config_mode(nano_flight, capsys):
    flight = nano_flight(profile=Profile().noise(1.0).distance(0, 250))
    flight.link.close()  # the CLI opens the port itself (exclusively)
    flight.sim.resume()
    port = flight.sim.port

    assert cli.main(["ping", "--port", port, "--count", "2"]) == 0
    out = capsys.readouterr().out
    assert out.count("ACK from the Nano") == 2

    assert cli.main(["listen", "--port", port, "--json", "--count", "5"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 5
    first = json.loads(lines[0])
    assert {"type", "seq", "time_ms", "arrival", "wall", "mission_t"} <= set(first)
    assert first["wall"].endswith("Z") and first["mission_t"] is None

    assert cli.main(["config", port]) == 0
    assert "thresholds   150 135 120 cm" in capsys.readouterr().out
    assert cli.main(["config", port, "--thresholds", "165", "150", "135", "--safety", "55"]) == 0
    out = capsys.readouterr().out
    assert "thresholds   165 150 135 cm" in out and "safety       55 cm" in out

    assert cli.main(["mode", "--port", port, "passive"]) == 0
    assert "mode PASSIVE (COMMAND)" in capsys.readouterr().out
    assert cli.main(["mode", port, "active"]) == 0
    assert "mode ACTIVE (COMMAND)" in capsys.readouterr().out

    # a configuration the Nano would refuse because of its own other fields (T3 120 under a safety
    # distance of 125): refused after reading them, before any SET_CONFIG, naming the rule
    assert cli.main(["config", port, "--thresholds", "150", "135", "120"]) == 0
    capsys.readouterr()
    assert cli.main(["config", port, "--safety", "125"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    err = [line for line in err if not line.startswith("link:")]
    assert len(err) == 1 and "T3 120 must be more than the safety distance 125" in err[0], err
    assert cli.main(["config", port]) == 0
    assert "safety       55 cm" in capsys.readouterr().out


@pytest.mark.parametrize("argv, rule", [
    (["--thresholds", "120", "135", "150"], "farthest first"),
    (["--thresholds", "150", "150", "120"], "T1 150 <= T2 150"),
    (["--thresholds", "150", "140", "120", "--hysteresis", "5"], "gap T1-T2 (10 cm) must be more than twice"),
    (["--thresholds", "150", "135", "50", "--safety", "60"], "T3 50 must be more than the safety distance 60"),
    (["--thresholds", "5000", "135", "120"], "--thresholds T1: 5000 is out of range 20..4000"),
    (["--rate", "51"], "--rate: 51 is out of range 0..50"),
    (["--hysteresis", "101"], "--hysteresis: 101 is out of range 0..100"),
    (["--timeout", "0"], "--timeout: 0 is not positive"),
])
def test_cli_config_refuses_bad_thresholds_before_opening_the_port(tmp_path, capsys, argv, rule):
    # the port does not exist: the rule is the only message, so nothing was opened
    assert cli.main(["config", str(tmp_path / "ttyNONE"), *argv]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and rule in err[0] and "cannot open" not in err[0], err


def test_cli_missing_port_is_one_line_and_exit_1(tmp_path, capsys):
    for argv in (["listen", str(tmp_path / "ttyNONE")], ["ping", str(tmp_path / "ttyNONE")],
                 ["config", str(tmp_path / "ttyNONE")], ["mode", str(tmp_path / "ttyNONE"), "active"]):
        assert cli.main(argv) == 1
        err = capsys.readouterr().err.strip().splitlines()
        err = [line for line in err if not line.startswith("link:")]
        assert len(err) == 1 and "cannot open" in err[0] and "ttyNONE" in err[0], err
    # a bad option is refused before the port is opened, naming the option
    for argv in (["ping", str(tmp_path / "ttyNONE"), "--timeout", "-1"],
                 ["mode", str(tmp_path / "ttyNONE"), "active", "--timeout", "0"]):
        assert cli.main(argv) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--timeout" in err[0] and "cannot open" not in err[0], err


def test_cli_listen_says_when_the_port_vanishes_and_goes_on_when_it_is_back(nano_flight, capsys):
    import threading

    flight = nano_flight(profile=Profile().noise(1.0).distance(0, 250))
    flight.link.close()  # the CLI opens the port itself
    flight.sim.resume()
    port = flight.sim.port
    result = {}
    listen = threading.Thread(target=lambda: result.update(
        rc=cli.main(["listen", port, "--no-distance", "--count", "8"])), daemon=True)
    out, err = [], []

    def wait_for(predicate, what, timeout=20.0):
        deadline = time.monotonic() + timeout
        while not predicate():
            captured = capsys.readouterr()
            out.append(captured.out)
            err.append(captured.err)
            assert time.monotonic() < deadline, f"{what}: stdout {''.join(out)!r} stderr {''.join(err)!r}"
            time.sleep(0.02)

    listen.start()
    wait_for(lambda: "HEALTH" in "".join(out), "a first HEALTH")
    flight.sim.unplug()
    wait_for(lambda: "lost" in "".join(err), "a status line for the lost port")
    flight.sim.replug()
    wait_for(lambda: not listen.is_alive(), "listen going on to its count after the port came back", 60)
    captured = capsys.readouterr()
    out.append(captured.out)
    err.append(captured.err)
    assert result["rc"] == 0
    status = [line for line in "".join(err).splitlines() if line.startswith("link:")]
    lost = [line for line in status if "lost" in line and " frames, " not in line]  # not the summary
    assert len(lost) == 1 and "reopening" in lost[0], status  # one line per loss, not one per attempt
    assert any("open again" in line for line in status), status
    assert "Traceback" not in "".join(err)
    assert "".join(out).count("HEALTH") + "".join(out).count("MODE") + "".join(out).count("CONFIG") >= 8


def test_cli_listen_stopped_with_ctrl_c_prints_its_statistics_and_exits_0(nano_flight, capsys):
    import os
    import signal
    import threading

    flight = nano_flight(profile=Profile().noise(1.0).distance(0, 250))
    flight.link.close()
    flight.sim.resume()
    # Ctrl-C is SIGINT to the process: KeyboardInterrupt in the main thread, where listen runs
    timer = threading.Timer(3.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    try:
        rc = cli.main(["listen", "--port", flight.sim.port, "--no-distance"])
    finally:
        timer.cancel()
    captured = capsys.readouterr()
    import re

    assert rc == 0
    stats = [line for line in captured.err.splitlines() if line.startswith("link: ") and "frames" in line]
    assert len(stats) == 1 and "lost" in stats[0] and "rejected" in stats[0], captured.err
    frames = int(re.search(r"(\d+) frames", stats[0]).group(1))
    assert frames > 0   # the Nano's DISTANCE at least (left out of the output by --no-distance)
    assert "interrupted" not in captured.err and "Traceback" not in captured.err
