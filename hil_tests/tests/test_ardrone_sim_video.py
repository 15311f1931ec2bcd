"""Video of the simulated drone: PaVE frames laid out as the real drone's (pave.bin), H.264 that PyAV
decodes to 640x368 with an IDR every GOP, the latency held in simulated time, drops and reconnects.
"""

import pathlib
import struct
import time

import av
import pytest

from hilrig.ardrone import SimDrone
from hilrig.ardrone.testing import RawClient, free_address

CAPTURES = pathlib.Path(__file__).resolve().parents[1] / "src" / "hilrig" / "ardrone" / "captures"

# Offsets of parrot_video_encapsulation_t (SDK 2.0), written out here independently of hilrig.ardrone.pave.
FIELDS = {
    "version": (4, "B"), "codec": (5, "B"), "header_size": (6, "H"), "payload_size": (8, "I"),
    "encoded_w": (12, "H"), "encoded_h": (14, "H"), "display_w": (16, "H"), "display_h": (18, "H"),
    "frame_number": (20, "I"), "timestamp": (24, "I"), "total_chunks": (28, "B"), "chunk_index": (29, "B"),
    "frame_type": (30, "B"), "control": (31, "B"), "pos_lo": (32, "I"), "pos_hi": (36, "I"),
    "stream_id": (40, "H"), "total_slices": (42, "B"), "slice_index": (43, "B"), "header1": (44, "B"),
    "header2": (45, "B"), "reserved2": (46, "H"), "advertised": (48, "I"),
}


def frames_of(stream: bytes):
    """(fields, header bytes, payload) of each PaVE frame of a stream that starts at a frame."""
    out, i = [], 0
    while i + 64 <= len(stream):
        assert stream[i:i + 4] == b"PaVE", f"no PaVE signature at {i}"
        f = {k: struct.unpack_from("<" + fmt, stream, i + off)[0] for k, (off, fmt) in FIELDS.items()}
        end = i + f["header_size"] + f["payload_size"]
        if end > len(stream):
            break
        out.append((f, stream[i:i + f["header_size"]], stream[i + f["header_size"]:end]))
        i = end
    return out


def nal_types(payload: bytes):
    return [payload[j + 4] & 0x1F for j in range(len(payload) - 4) if payload[j:j + 4] == b"\0\0\0\1"]


def decode(payloads):
    codec = av.CodecContext.create("h264", "r")
    frames = []
    for p in payloads:
        for pkt in codec.parse(p):
            frames.extend(codec.decode(pkt))
    for pkt in codec.parse(b""):
        frames.extend(codec.decode(pkt))
    frames.extend(codec.decode(None))
    return frames


@pytest.fixture
def drone():
    sims = []

    def make(**kw):
        kw.setdefault("latency_ms", 0)
        sim = SimDrone(address=free_address(), lockstep=True, **kw).start()
        sims.append(sim)
        return sim
    yield make
    for s in sims:
        s.stop()


def capture(sim, seconds, *, client=None):
    client = client or RawClient(sim.config.address)
    client.connect_video()
    assert sim.wait_video_clients(1)
    sim.advance(seconds)
    data = client.read_video()
    client.close()
    return data


def test_header_layout_matches_the_real_capture(drone):
    real = frames_of((CAPTURES / "pave.bin").read_bytes())
    sim = drone(gop=15)
    ours = frames_of(capture(sim, 1.1))
    assert len(ours) >= 30
    same = ("version", "codec", "header_size", "encoded_w", "encoded_h", "display_w", "display_h",
            "total_chunks", "chunk_index", "control", "total_slices", "slice_index", "reserved2", "pos_hi")
    for f, head, _ in ours:
        for key in same:
            assert f[key] == real[0][0][key], key
        assert f["advertised"] == f["payload_size"]  # as in every frame of the capture
        assert head[52:64] == bytes(12) == real[0][1][52:64]
    # frame types, SPS/PPS sizes and NAL units as the real drone's IDR and P frames
    real_idr = next(x for x in real if x[0]["frame_type"] == 1)
    for f, _, payload in ours:
        if f["frame_type"] == 1:
            assert nal_types(payload) == nal_types(real_idr[2]) == [7, 8, 5]
            sps_len, pps_len = f["header1"], f["header2"]
            assert payload[4] & 0x1F == 7 and payload[sps_len + 4] & 0x1F == 8
            assert payload[sps_len + pps_len + 4] & 0x1F == 5
            assert payload[5] == real_idr[2][5] == 66  # baseline profile
        else:
            assert f["frame_type"] == 3 and f["header1"] == f["header2"] == 0
            assert nal_types(payload) == [1]
    # frame numbers count up, the stream position is the running payload total, timestamps in ms
    for (a, _, pa), (b, _, _) in zip(ours, ours[1:]):
        assert b["frame_number"] == a["frame_number"] + 1
        assert b["pos_lo"] == a["pos_lo"] + a["payload_size"]
        assert 25 <= b["timestamp"] - a["timestamp"] <= 40  # 30 fps


def test_stream_decodes_to_640x368_with_an_idr_every_gop(drone):
    sim = drone(gop=20)
    ours = frames_of(capture(sim, 2.0))
    types = [f["frame_type"] for f, _, _ in ours]
    idr_at = [i for i, t in enumerate(types) if t == 1]
    assert idr_at[0] == 0 and all(b - a == 20 for a, b in zip(idr_at, idr_at[1:])) and len(idr_at) >= 2
    pictures = decode([p for _, _, p in ours])
    assert len(pictures) == len(ours)
    assert {(p.width, p.height) for p in pictures} == {(640, 368)}
    assert [p.key_frame for p in pictures] == [t == 1 for t in types]


def test_frames_are_held_for_the_latency_in_simulated_time(drone):
    sim = drone(latency_ms=400)
    ours = frames_of(capture(sim, 1.0))
    # Captured during the first 0.6 s only: the later ones are still held back.
    assert ours and max(f["timestamp"] for f, _, _ in ours) <= 600 + 5
    for sent in sim.sent_frames:
        assert sent.sent_t - sent.capture_t == pytest.approx(0.4, abs=sim.dt + 1e-6)


def test_dropped_frames_take_the_rest_of_their_gop_and_the_stream_still_decodes(drone):
    sim = drone(drop_rate=0.2, seed=3, gop=15)
    ours = frames_of(capture(sim, 3.0))
    numbers = [f["frame_number"] for f, _, _ in ours]
    assert sim.stats()["frames_dropped"] > 0
    assert len(numbers) < numbers[-1] + 1  # gaps in the numbering show the losses to a client
    # After every gap the next frame is an IDR.
    for (a, _, _), (b, _, _) in zip(ours, ours[1:]):
        if b["frame_number"] != a["frame_number"] + 1:
            assert b["frame_type"] == 1
    assert len(decode([p for _, _, p in ours])) == len(ours)


def test_two_clients_and_a_reconnect_each_get_the_stream(drone):
    sim = drone()
    first, second = RawClient(sim.config.address), RawClient(sim.config.address)
    first.connect_video()
    second.connect_video()
    assert sim.wait_video_clients(2)
    sim.advance(0.5)
    a, b = frames_of(first.read_video()), frames_of(second.read_video())
    assert len(a) == len(b) >= 14
    first.close()
    sim.advance(0.2)
    again = RawClient(sim.config.address)
    again.connect_video()
    for _ in range(500):
        if sum(e["event"] == "video_client" for e in sim.events) == 3:
            break
        time.sleep(0.01)
    sim.advance(0.5)
    later = frames_of(again.read_video())
    assert later and later[0][0]["frame_number"] > a[-1][0]["frame_number"]
    second.close()
    again.close()


def _scenario_with_texture(tmp_path, image_name):
    import json

    from hilrig.world import load_scenario
    from hilrig.world.scenario import scenario_to_json

    obj = scenario_to_json(load_scenario("side-1-left-d60"))
    obj["boxes"][0]["surface"] = {"kind": "texture", "image": image_name}
    path = tmp_path / "case.json"
    path.write_text(json.dumps(obj))
    return path


def test_a_texture_that_is_not_an_image_is_refused_when_the_scenario_loads(tmp_path, capsys):
    from hilrig.ardrone import cli

    (tmp_path / "notes.png").write_text("not a picture")
    path = _scenario_with_texture(tmp_path, "notes.png")
    with pytest.raises(ValueError, match=r"boxes\[0\]\.surface: image: cannot read .*notes\.png.* as an image"):
        SimDrone(address=free_address(), lockstep=True, scenario=str(path))
    assert cli.main(["--address", free_address(), "--scenario", str(path), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("ardrone-sim: error: scenario") and "notes.png" in err and "\n" not in err


def test_a_failing_render_thread_stops_the_simulator_with_its_reason():
    from hilrig.ardrone.scene import Scene

    class BrokenCamera(Scene):
        def image(self, s):
            raise RuntimeError("the camera broke")

    events = []
    sim = SimDrone(address=free_address(), scene=BrokenCamera(), on_event=events.append, speed=1.0).start()
    try:
        assert sim.wait(5.0), "the simulator kept running without video"
        assert sim.failure == "render thread: RuntimeError: the camera broke"
        assert any(e["event"] == "failed" and "the camera broke" in e["reason"] for e in events)
        assert sim.stats()["failure"] == sim.failure
    finally:
        sim.stop()


def test_camera_flaws_reach_the_video(drone):
    clean, flawed = drone(), drone(camera_flaws=True)
    assert clean.scene.camera.flaws is None and flawed.scene.camera.flaws is not None
    state = flawed.state
    state.vx = 0.5  # flying: motion blur and rolling shutter
    a, b = clean.scene.image(state), flawed.scene.image(state)
    assert a.shape == b.shape == (360, 640, 3)
    assert abs(float(a[:20, :20].mean()) - float(b[:20, :20].mean())) > 1.0  # vignetting, distortion, noise


def test_a_failing_encode_thread_stops_the_simulator_with_its_reason():
    events = []
    sim = SimDrone(address=free_address(), on_event=events.append, speed=1.0)

    def broken(image):
        raise RuntimeError("the encoder broke")

    sim._encoder.encode = broken
    sim.start()
    try:
        assert sim.wait(10.0), "the simulator kept running without video"
        assert sim.failure == "encode thread: RuntimeError: the encoder broke"
        assert any(e["event"] == "failed" and "the encoder broke" in e["reason"] for e in events)
    finally:
        sim.stop()


def test_the_encoded_picture_keeps_the_rendered_grey_levels():
    # the encoder's input converted by OpenCV (BT.601, limited range) decodes, through libswscale,
    # to the picture it was given (libswscale's own conversion, both ways, darkened it by 1.9 levels;
    # its decoding alone darkens by about 1)
    import cv2
    import numpy as np

    from hilrig.ardrone.video import H264Encoder
    from hilrig.world import load_scenario, render

    sc = load_scenario("side-1-left-d60")
    image = render(sc.world, sc.start, anisotropy=1.0, truth=False).image
    encoder = H264Encoder()
    payloads = [encoder.encode(image).payload for _ in range(2)]
    encoder.close()
    decoded = decode(payloads)[0].to_ndarray(format="bgr24")
    assert decoded.shape == (368, 640, 3)
    grey_in = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(float)
    grey_out = cv2.cvtColor(decoded[:360], cv2.COLOR_BGR2GRAY).astype(float)
    assert abs(grey_out.mean() - grey_in.mean()) < 1.5
    assert np.abs(grey_out - grey_in).mean() < 4.0
    assert np.abs(decoded[360:].astype(float) - decoded[359:360]).mean() < 4.0  # the padding repeats the last row
