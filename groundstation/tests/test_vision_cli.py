"""``groundstation analyze``: output formats and clear errors (never a traceback)."""

import json
import pathlib

import cv2
import numpy as np
import pytest

from groundstation.cli import main

DATA = pathlib.Path(__file__).parent / "data" / "vision"
SCENE = [str(DATA / f"side1_left_d0_{i}.png") for i in (1, 2, 3)]


def run(capsys, *argv):
    code = main(["analyze", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_has_the_documented_fields(capsys):
    code, out, err = run(capsys, *SCENE, "--json")
    assert code == 0
    d = json.loads(out)
    for key in ("side", "bearing_deg", "target_px", "confidence", "timings_ms", "reason", "detector"):
        assert key in d
    assert d["side"] == "right" and d["method"] == "fused" and d["details"]["fusion"]["paper_side"] == "right"
    code, out, err = run(capsys, *SCENE, "--json", "--method", "free-space")
    assert code == 0
    d = json.loads(out)
    assert d["side"] == "right" and d["detector"] == "sift" and d["method"] == "free-space"
    assert d["lateral_offset_m"] < -0.4 and 1.0 < d["depth"]["median_m"] < 10 and d["depth"]["points"] > 50
    assert d["bearing_deg"] < 0 and len(d["target_px"]) == 2
    assert d["timings_ms"]["after_frame3"] > 0
    assert "points" not in d
    assert "Traceback" not in err


def test_json_points_and_annotation(capsys, tmp_path):
    out_png = tmp_path / "decision.png"
    code, out, _ = run(capsys, *SCENE, "--json", "--points", "--annotate", str(out_png))
    assert code == 0
    d = json.loads(out)
    assert {p["label"] for p in d["points"]} <= {"obstacle", "free", "unknown"}
    assert len(d["points"]) == sum(d["counts"].values())
    img = cv2.imread(str(out_png))
    assert img is not None and img.shape == (400, 640, 3)


def test_text_output(capsys):
    code, out, _ = run(capsys, *SCENE)
    assert code == 0
    assert out.startswith("side: right\n") and "bearing: -" in out and "positive = left" in out


def test_baseline_method(capsys):
    code, out, _ = run(capsys, *SCENE, "--json", "--method", "baseline")
    d = json.loads(out)
    assert code == 0 and d["method"] == "baseline" and d["side"] in ("left", "right", "none")


def test_surf_falls_back_with_a_note(capsys):
    import groundstation.vision as v

    code, out, _ = run(capsys, *SCENE, "--json", "--detector", "surf")
    d = json.loads(out)
    assert code == 0
    if v.surf_status()[0]:
        assert d["detector"] == "surf"
    else:
        assert d["detector"] == "sift"
        assert any("SURF is excluded" in n or "SURF is not available" in n for n in d["notes"])


def test_missing_file(capsys, tmp_path):
    code, out, err = run(capsys, SCENE[0], SCENE[1], str(tmp_path / "nope.png"))
    assert code == 1 and "nope.png: no such file" in err
    assert "Traceback" not in err and err.count("\n") == 1


def test_not_an_image(capsys, tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_text("not a picture")
    code, _, err = run(capsys, SCENE[0], SCENE[1], str(bad))
    assert code == 1 and "cannot be read as an image" in err


def test_different_sizes(capsys, tmp_path):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(SCENE[2]), (320, 180)))
    code, _, err = run(capsys, SCENE[0], SCENE[1], str(small))
    assert code == 1 and "same size" in err and "frame3" in err


def test_too_few_features_gives_none_with_a_reason(capsys, tmp_path):
    paths = []
    for i in range(3):
        p = tmp_path / f"grey{i}.png"
        cv2.imwrite(str(p), np.full((360, 640, 3), 128, np.uint8))
        paths.append(str(p))
    code, out, _ = run(capsys, *paths, "--json")
    d = json.loads(out)
    assert code == 0 and d["side"] == "none" and d["bearing_deg"] is None
    assert "points could be tracked" in d["reason"]


def test_annotation_into_a_missing_directory(capsys, tmp_path):
    code, _, err = run(capsys, *SCENE, "--annotate", str(tmp_path / "no" / "dir" / "x.png"))
    assert code == 1 and "no such directory" in err


def test_bad_detector_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["analyze", *SCENE, "--detector", "magic"])
    assert e.value.code == 2


def test_cli_choices_match_the_package():
    import groundstation.commands.analyze as cmd
    import groundstation.vision as v

    assert cmd.DETECTORS == v.DETECTORS
    assert cmd.METHODS == v.METHODS
    assert cmd.TEMPLATE_NAMES == v.TEMPLATE_NAMES


def test_annotation_caption_is_a_colour_legend(capsys, tmp_path):
    # A person must be able to tell the classes apart: the caption names each mark in its colour.
    from groundstation.vision.annotate import CYAN, GREEN, RED, YELLOW

    out_png = tmp_path / "legend.png"
    assert main(["analyze", *SCENE, "--method", "paper", "--annotate", str(out_png)]) == 0
    capsys.readouterr()
    band = cv2.imread(str(out_png))[20:40].reshape(-1, 3).astype(int)
    for colour in (RED, GREEN, CYAN, YELLOW):
        assert (np.abs(band - colour).sum(1) < 30).sum() >= 10, colour


def test_template_is_selectable_on_the_command_line(capsys):
    refs = {}
    for name in ("geometric", "table3"):
        code, out, _ = run(capsys, *SCENE, "--json", "--method", "paper", "--template", name)
        d = json.loads(out)
        assert code == 0 and d["details"]["template"] == name
        refs[name] = (d["details"]["separations"]["15cm"]["reference"],
                      d["details"]["separations"]["30cm"]["reference"])
    assert refs["table3"] == (1.05, 1.10)
    assert refs["geometric"] == (round(300 / 285, 4), round(300 / 270, 4))
    with pytest.raises(SystemExit) as exit_info:      # argparse's usage error
        run(capsys, *SCENE, "--template", "nonsense")
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "FILE.json" in err and "Traceback" not in err


def test_options_of_one_method_are_refused_with_another(capsys):
    assert main(["analyze", *SCENE, "--method", "free-space", "--template", "table3"]) == 1
    assert "--template applies to --method paper" in capsys.readouterr().err
    assert main(["analyze", *SCENE, "--method", "paper", "--camera", "ardrone2"]) == 1
    assert "--method free-space" in capsys.readouterr().err
