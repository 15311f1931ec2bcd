"""SURF selection: used when this OpenCV can create it, else SIFT with a message saying why.

This OpenCV has no non-free module, so a fake ``cv2.xfeatures2d.SURF_create`` (a working
Feature2D standing in for SURF) exercises the "SURF available" path, and removing or breaking it
exercises the two fallbacks; the message must reach the CLI (text and JSON).
"""

import json
import pathlib

import cv2
import pytest

import groundstation.vision.features as features
from groundstation.cli import main
from groundstation.vision import Analyzer, as_gray, detect_features, read_frame, resolve_detector, surf_status

DATA = pathlib.Path(__file__).parent / "data" / "vision"
SCENE = [str(DATA / f"side1_left_d0_{i}.png") for i in (1, 2, 3)]


@pytest.fixture
def clear_caches():
    features.surf_status.cache_clear()
    features._detector.cache_clear()
    yield
    features.surf_status.cache_clear()
    features._detector.cache_clear()


@pytest.fixture
def fake_surf(monkeypatch, clear_caches):
    calls = []

    def surf_create(hessian):
        calls.append(hessian)
        return cv2.SIFT_create()

    if getattr(cv2, "xfeatures2d", None) is None:
        monkeypatch.setattr(cv2, "xfeatures2d", type("xfeatures2d", (), {})(), raising=False)
    monkeypatch.setattr(cv2.xfeatures2d, "SURF_create", surf_create, raising=False)
    return calls


def test_surf_is_used_when_this_opencv_has_it(fake_surf, capsys):
    assert surf_status() == (True, "")
    assert resolve_detector("surf") == ("surf", "")
    a = Analyzer(detector="surf")
    assert a.detector == "surf" and not a._notes
    f = detect_features(as_gray(read_frame(SCENE[2])), "surf")
    assert f.detector == "surf" and len(f) > 50
    assert features.SURF_HESSIAN in fake_surf   # created through SURF_create, with our threshold
    assert "surf" in features.available_detectors()

    assert main(["analyze", *SCENE, "--detector", "surf", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["detector"] == "surf" and d["notes"] == [] and d["side"] == "right"


def test_surf_built_without_nonfree_falls_back_to_sift_saying_why(monkeypatch, clear_caches, capsys):
    def refuse(hessian):
        raise cv2.error("SURF: this algorithm is patented and is excluded in this configuration")

    if getattr(cv2, "xfeatures2d", None) is None:
        monkeypatch.setattr(cv2, "xfeatures2d", type("xfeatures2d", (), {})(), raising=False)
    monkeypatch.setattr(cv2.xfeatures2d, "SURF_create", refuse, raising=False)
    used, note = resolve_detector("surf")
    assert used == "sift"
    assert "OPENCV_ENABLE_NONFREE" in note and note.endswith("SIFT is used instead")
    assert "surf" not in features.available_detectors()

    assert main(["analyze", *SCENE, "--detector", "surf"]) == 0
    out = capsys.readouterr()
    assert f"note: {note}" in out.err and "(fused, sift)" in out.out
    assert main(["analyze", *SCENE, "--detector", "surf", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["detector"] == "sift" and d["notes"] == [note]


def test_surf_without_contrib_module_falls_back_to_sift_saying_why(monkeypatch, clear_caches):
    monkeypatch.delattr(cv2, "xfeatures2d", raising=False)
    used, note = resolve_detector("surf")
    assert used == "sift" and "no xfeatures2d" in note and "SIFT is used instead" in note
    assert Analyzer(detector="surf")._notes == [note]
