"""The threaded TCP video client against a local server streaming the real capture, with reconnects."""

import pathlib
import socket
import struct
import threading
import time

from groundstation.drone.video import FrameBuffer, VideoClient, VideoPipeline

DATA = pathlib.Path(__file__).parent / "data" / "ardrone"
PAVE64 = (DATA / "pave.bin").read_bytes()


def _offsets(data):
    offsets, pos = [], 0
    while pos < len(data):
        offsets.append(pos)
        header_size, payload_size = struct.unpack_from("<HI", data, pos + 6)
        pos += header_size + payload_size
    return offsets


class StreamServer:
    """Serves one script entry per connection: (bytes to send, then "close" or "stall")."""

    def __init__(self, script):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.script = list(script)
        self.accepted = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        while not self.stop.is_set() and self.script:
            try:
                conn, _ = self.sock.accept()
            except socket.timeout:
                continue
            self.accepted += 1
            data, end = self.script.pop(0)
            with conn:
                for i in range(0, len(data), 1400):
                    conn.sendall(data[i:i + 1400])
                    time.sleep(0.0005)
                if end == "stall":
                    # Connected but silent, like a drone whose encoder hung: the client must give up.
                    while not self.stop.is_set():
                        try:
                            if conn.recv(10, socket.MSG_DONTWAIT) == b"":
                                break
                        except BlockingIOError:
                            pass
                        time.sleep(0.02)

    def close(self):
        self.stop.set()
        self.thread.join(3)
        self.sock.close()


def test_client_reconnects_after_silence_and_close_and_resyncs():
    offsets = _offsets(PAVE64)
    half = offsets[13] + 1500  # the middle of frame 17575's payload
    server = StreamServer([(PAVE64[:half], "stall"), (PAVE64, "close")])
    buffer = FrameBuffer(capacity=64)
    client = VideoClient("127.0.0.1", server.port, VideoPipeline(buffer), silence=0.3)
    client.start()
    try:
        assert buffer.wait_total(27, timeout=20.0), f"{buffer.total} frames, {client.stats}, {client.pipeline.stats}"
        assert client.pipeline.drain(5.0)
    finally:
        client.stop()
        server.close()
    numbers = [f.frame_number for f in buffer.snapshot()]
    # First connection: up to the frame before the cut. The half frame never reaches the decoder;
    # after the reconnect the P-frames before the IDR are skipped.
    assert numbers == list(range(17565, 17575)) + list(range(17565, 17582))
    assert client.stats["connects"] >= 2 and server.accepted >= 2
    stats = client.pipeline.stats
    assert stats["decode_errors"] == 0 and stats["skipped_until_key"] == 6
    assert all(f.image.shape == (360, 640, 3) for f in buffer.snapshot()[-3:])
    arrivals = [f.arrival for f in buffer.snapshot()]
    assert arrivals == sorted(arrivals) and all(f.decoded_at >= f.arrival for f in buffer.snapshot())


def test_client_over_tcp_with_junk_between_frames_decodes_every_frame():
    # The real capture served as a drone with a noisy stream would: a few junk bytes after every
    # complete frame. Joined mid-GOP (3 P-frames before the first IDR), then again from the IDR on.
    offsets = _offsets(PAVE64) + [len(PAVE64)]
    chunks = [PAVE64[a:b] for a, b in zip(offsets, offsets[1:])]
    junk = [b"\x00" * 5, b"PaV", b"PaVE" + bytes(60), bytes(range(7, 40))]
    noisy = b"".join(c + junk[k % len(junk)] for k, c in enumerate(chunks))
    from_idr = b"".join(c + junk[k % len(junk)] for k, c in enumerate(chunks[3:]))
    server = StreamServer([(noisy, "close"), (from_idr, "stall")])
    buffer = FrameBuffer(capacity=64)
    client = VideoClient("127.0.0.1", server.port, VideoPipeline(buffer), silence=0.5)
    client.start()
    try:
        assert buffer.wait_total(34, timeout=20.0), f"{buffer.total} frames, {client.pipeline.stats}"
        assert client.pipeline.drain(5.0)
    finally:
        client.stop()
        server.close()
    numbers = [f.frame_number for f in buffer.snapshot()]
    assert numbers == list(range(17565, 17582)) * 2  # every frame from the first IDR on, both times
    stats = client.pipeline.stats
    assert stats["decode_errors"] == 0 and stats["reference_gaps"] == 0 and stats["resyncs"] >= 30
    assert stats["skipped_until_key"] == 3  # only the P-frames before the first IDR
    assert all(f.image.shape == (360, 640, 3) for f in buffer.snapshot()[-2:])


def test_client_retries_until_the_server_exists():
    # Reserve a port, then start serving on it only after the client has failed once.
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    buffer = FrameBuffer()
    client = VideoClient("127.0.0.1", port, VideoPipeline(buffer), silence=0.2).start()
    try:
        deadline = time.monotonic() + 5
        while client.stats["connect_failures"] == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert client.stats["connect_failures"] >= 1
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", port))
        server.listen(1)
        server.settimeout(5)
        conn, _ = server.accept()
        conn.sendall(PAVE64)
        assert buffer.wait_total(17, timeout=10.0)
        conn.close()
        server.close()
    finally:
        client.stop()


def test_cli_records_the_stream(tmp_path, capsys):
    from groundstation.cli import main as cli_main

    server = None
    for host in range(1, 255):
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.bind((f"127.0.43.{host}", 5555))
        except OSError:
            sock.close()
            continue
        sock.listen(1)
        server = sock
        break
    assert server is not None
    address = server.getsockname()[0]

    def serve():
        conn, _ = server.accept()
        with conn:
            conn.sendall(PAVE64)
            time.sleep(1.5)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    target = tmp_path / "rec.bin"
    try:
        assert cli_main(["video", "--address", address, "--record", str(target), "--seconds", "1"]) == 0
    finally:
        thread.join(3)
        server.close()
    assert target.read_bytes() == PAVE64
    assert "17 frames decoded" in capsys.readouterr().out
    assert cli_main(["video", "--address", address]) == 1  # --record missing: one line, no traceback
