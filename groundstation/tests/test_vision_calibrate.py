"""``groundstation calibrate`` and the template file: a user fits the reference to their camera.

The calibration frames are synthetic: a random texture magnified about the image centre exactly
as a fronto-parallel board would be, with a camera whose optical centre sits 10 cm behind the
LIDAR (dR = (Z + 10) / (Z + 10 - s)), so the fit must follow the data, not the pinhole default.
"""

import json
import pathlib

import cv2
import numpy as np
import pytest

from groundstation.cli import main
from groundstation.errors import VisionError
from groundstation.vision import Analyzer, calibrate_from_frames, get_template, load_template, save_template

DATA = pathlib.Path(__file__).parent / "data" / "vision"
SCENE = [str(DATA / f"side1_left_d0_{i}.png") for i in (1, 2, 3)]
OFFSET_CM = 10.0
DISTANCES = (200, 300, 400)


def _texture(h=180, w=320):
    rng = np.random.default_rng(3)
    t = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 3.0)
    t = (t - t.min()) / (t.max() - t.min())
    return (255 * t).astype(np.uint8)


def _magnified(image, factor):
    h, w = image.shape
    m = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), 0.0, factor)
    return cv2.warpAffine(image, m, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def _expected(z, s):
    return (z + OFFSET_CM) / (z + OFFSET_CM - s)


@pytest.fixture(scope="module")
def board_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("board")
    base = _texture()
    args = []
    for z in DISTANCES:
        # At Z the board shows the base texture scaled by 300/Z (relative to 300 cm).
        at_z = _magnified(base, 300.0 / z)
        paths = []
        for s in (0, 15, 30):
            p = folder / f"board_{z}_{s}.png"
            cv2.imwrite(str(p), _magnified(at_z, _expected(z, s)) if s else at_z)
            paths.append(str(p))
        args += ["--at", str(z), *paths]
    return folder, args


def test_calibrate_cli_fits_the_camera_and_analyze_uses_the_file(capsys, board_files):
    folder, args = board_files
    out = folder / "mine.json"
    assert main(["calibrate", *args, "--out", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for s in (15, 30):
        measured = dict(map(tuple, d["measured"][str(s)]))
        for z in DISTANCES:
            assert measured[z] == pytest.approx(_expected(z, s), abs=0.004)
        assert d["model"][str(s)]["b"] == pytest.approx(s - OFFSET_CM, abs=3.0)
    t = load_template(out)
    assert t.name == "calibrated"
    # Not the pinhole reference (1.0526 / 1.1111): the offset camera's.
    assert t.reference(15) == pytest.approx(_expected(300, 15), abs=0.002)
    assert t.reference(30) == pytest.approx(_expected(300, 30), abs=0.002)

    assert main(["analyze", *SCENE, "--method", "paper", "--template", str(out), "--json"]) == 0
    decision = json.loads(capsys.readouterr().out)
    assert decision["details"]["template"] == "calibrated"
    assert decision["details"]["separations"]["15cm"]["reference"] == pytest.approx(t.reference(15), abs=1e-4)


def test_calibrate_text_output_names_the_fit(capsys, board_files):
    _, args = board_files
    assert main(["calibrate", *args[:10]]) == 0
    out = capsys.readouterr().out
    assert "15 cm: dR(Z) = 1 +" in out and "reference at 300 cm" in out


def test_calibrate_from_frames_needs_two_distances_and_ordered_frames():
    base = _texture()
    one = [(300, base, _magnified(base, _expected(300, 15)), _magnified(base, _expected(300, 30)))]
    with pytest.raises(ValueError, match="sets: at least two distances"):
        calibrate_from_frames(one)
    reversed_order = [(z, _magnified(base, _expected(z, 30)), _magnified(base, _expected(z, 15)), base)
                      for z in (200, 300)]
    with pytest.raises(ValueError, match="frames in order"):
        calibrate_from_frames(reversed_order)


@pytest.mark.parametrize("argv, message", [
    (["--at", "300", "a.png", "b.png", "c.png", "--at", "x", "a.png", "b.png", "c.png"], "is not a number"),
    (["--at", "300", "nope.png", "b.png", "c.png"], "nope.png: no such file"),
    (["--at", "300", "a.png", "b.png", "c.png", "--out", "/no/such/dir/t.json"], "no such directory"),
    (["--at", "300", "a.png", "b.png", "c.png", "--out", "t.txt"], "should end in .json"),
])
def test_calibrate_errors_are_one_line(capsys, argv, message):
    assert main(["calibrate", *argv]) != 0
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and err.count("\n") == 1


def test_template_file_round_trip_and_bad_files(tmp_path):
    t = get_template("table3")
    p = save_template(t, tmp_path / "t3.json")
    back = Analyzer(template=str(p)).template
    assert back.name == "table3" and back.reference(15) == t.reference(15) == 1.05
    assert back.reference(30) == t.reference(30) == 1.10
    (tmp_path / "bad.json").write_text('{"format": "something else"}')
    with pytest.raises(VisionError, match="not a distance-ratio template"):
        load_template(tmp_path / "bad.json")
    (tmp_path / "binary.json").write_bytes(b"\x89PNG\x00\xff")
    with pytest.raises(VisionError, match="not a distance-ratio template"):
        get_template(str(tmp_path / "binary.json"))
    with pytest.raises(VisionError, match="no such template file"):
        get_template(str(tmp_path / "missing.json"))
