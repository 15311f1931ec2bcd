"""``ardrone-sim`` as a process of its own: it serves navdata, video and the LIDAR in real time, and
SIGTERM or Ctrl-C (SIGINT) stops it cleanly with exit status 0. A bad value is one line, status 1;
-v/-q set the verbosity.
"""

import csv
import pathlib
import queue
import signal
import socket
import subprocess
import sys
import threading

from hilrig.ardrone.testing import free_address

SCRIPT = pathlib.Path(sys.executable).parent / "ardrone-sim"


def start(*args):
    proc = subprocess.Popen([str(SCRIPT), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True)
    reader.start()
    proc.reader = reader
    first = lines.get(timeout=60)
    assert '"event": "start"' in first, first
    return proc, lines


def finish(proc):
    """Wait for the exit; close the pipes. Returns (status, stderr text)."""
    try:
        status = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.reader.join(timeout=10)
        err = proc.stderr.read()
        proc.stdout.close()
        proc.stderr.close()
    return status, err


def test_sigterm_stops_a_serving_simulator_with_status_0(tmp_path):
    address = free_address(40)
    lidar = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lidar.bind(("127.0.0.1", 0))
    lidar.settimeout(20)
    log = tmp_path / "pose.csv"
    proc, lines = start("--address", address, "--lidar-udp", str(lidar.getsockname()[1]), "--fps", "10",
                        "--latency-ms", "100", "--log", str(log))
    try:
        nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        nav.settimeout(20)
        nav.sendto(b"\x01\x00\x00\x00", (address, 5554))
        packet = nav.recv(4096)
        assert packet[:4] == bytes.fromhex("88776655")
        assert float(lidar.recv(64)) > 100.0  # cm to the front wall of the empty room
        video = socket.create_connection((address, 5555), timeout=20)
        data = b""
        while len(data) < 64:
            data += video.recv(4096)
        assert data[:4] == b"PaVE"
        proc.send_signal(signal.SIGTERM)
        status, err = finish(proc)
        assert status == 0, err
        rest = []
        while not lines.empty():
            rest.append(lines.get())
        assert any("stopped" in line for line in rest)
        assert video.recv(1 << 20) is not None  # the server side closed: recv returns, no hang
        nav.close()
        video.close()
    finally:
        if proc.poll() is None:
            finish(proc)
        lidar.close()
    with log.open() as f:
        rows = list(csv.DictReader(f))
    assert rows and rows[0]["state"] == "landed"
    # The sockets are free again: a new simulator can bind the same address at once.
    assert free_address(int(address.rsplit(".", 1)[1])) == address


def test_ctrl_c_stops_it_too():
    proc, _ = start("--address", free_address(60), "--no-video")
    proc.send_signal(signal.SIGINT)
    status, err = finish(proc)
    assert status == 0 and "Traceback" not in err


def test_bad_arguments_are_one_line_errors():
    for args, word in ((["--fps", "0"], "fps"), (["--scenario", "no-such-case"], "scenario"),
                       (["--address", "localhost:1"], "address"), (["--log", "x.txt"], "log")):
        out = subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=60)
        assert out.returncode == 1, args
        err = out.stderr.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("ardrone-sim: error:") and word in err[0], err


def test_the_python_api_stops_cleanly_in_real_time_too():
    from hilrig.ardrone import SimDrone

    address = free_address(80)
    sim = SimDrone(address=address, fps=10).start()
    video = socket.create_connection((address, 5555), timeout=10)
    assert sim.wait_video_clients(1)
    assert video.recv(64)[:4] == b"PaVE"  # frames flow in real time
    sim.stop()
    sim.stop()  # twice is harmless
    assert not [t for t in threading.enumerate() if t.name.startswith("ardrone-")]
    assert video.recv(1 << 20) is not None
    video.close()
    assert free_address(80) == address  # every port is free again


def test_verbosity_options_and_usage_errors(capsys):
    import pytest

    from hilrig.ardrone.cli import build_parser

    args = build_parser().parse_args(["-qq"])
    assert (args.quiet, args.verbose) == (2, 0)
    assert build_parser().parse_args(["--quiet", "-v"]).verbose == 1
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["--fps", "many"])
    assert exc.value.code == 2   # a malformed command line stays argparse's usage error
