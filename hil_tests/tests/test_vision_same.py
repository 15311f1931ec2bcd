"""The vision's decisions are those recorded on branch s6-lens (the free-space map beyond the
nominal view out to the lens's outermost band of free space; before it, d743774: the steady-approach
check, the edge band, the exact tie's paper rule), number for number: speed changes must not change a decision. A change that does change decisions by design
records the file again (``vision-same --record``, then keep these two approaches) and says so.

Two approaches of the quality benchmark (a well-textured frontal box under the real camera's
flaws, many tracks; a side obstacle 120 cm behind on which the frames' and the mirror's views
disagree) were fingerprinted (s6-lens; the clean one unchanged since d743774) by ``python -m hilrig.bench vision-same --record``:
the decision and both views, every point, label, depth and number of the details. Recorded again in
session 8 with the probe side's evidence added to the details (``fusion.side_obstacle``, ``edge_far``,
``far_evidence``, ``near_to_edge``, ``symmetric.probe_reason``): the comparison before it found only
these additions, every recorded number and decision the same. Recorded again in session 9 with the
feature-less bands and the far depth beside the obstacle (``fusion.unknown_outward``, ``far_depth``):
again only these additions (the two approaches' decisions do not hinge on them). Recorded again in
session 10 with the own-motion check (``depth.motion_residuals``: fewer inliers, other depths and
sidesteps in the views, ``depth.anchor.motion_rejected`` added): both decisions and probe sides the
same. The full
comparison over every scenario, clean and degraded, is in docs/benchmarks/vision.md.
"""

import gzip
import json
import pathlib

import pytest

from hilrig.bench.vision_same import analyse, approaches, differences

GOLDEN = pathlib.Path(__file__).parent / "data" / "vision_same_golden.json.gz"


@pytest.fixture(scope="module")
def golden():
    return json.loads(gzip.decompress(GOLDEN.read_bytes()))["approaches"]


def test_decisions_and_views_are_those_recorded(golden):
    found = list(approaches(trials=1, conditions=("clean", "degraded"), textures=("catalogue",),
                            scenarios={k.split()[0] for k in golden}, only=set(golden)))
    assert {key for key, *_ in found} == set(golden)
    for key, images, lidar_cm, camera in found:
        now = analyse(images, lidar_cm, camera)
        assert differences(golden[key], now) == [], key


def test_differences_finds_a_changed_number_and_side():
    before = {"side": "left", "x": [1.0, 2.0], "d": {"z": None}}
    assert differences(before, before) == []
    assert differences(before, {"side": "left", "x": [1.0, 2.0 + 5e-7], "d": {"z": None}}) == []
    assert differences(before, {"side": "left", "x": [1.0, 2.0 + 2e-6], "d": {"z": None}}) == ["/x[1]: 2.0 != 2.000002"]
    assert differences(before, {"side": "right", "x": [1.0, 2.0], "d": {"z": 0.0}}) == [
        "/d/z: None != 0.0", "/side: 'left' != 'right'"]


def test_bad_arguments_give_one_line_and_exit_2(tmp_path, capsys):
    from hilrig.bench.vision_same import main

    assert main(["--against", str(tmp_path / "missing.json")]) == 2
    (tmp_path / "other.json").write_text('{"something": 1}')
    assert main(["--against", str(tmp_path / "other.json")]) == 2
    assert main(["--record", str(tmp_path / "no" / "dir.json")]) == 2
    (tmp_path / "empty.json").write_text('{"approaches": {}}')
    assert main(["--against", str(tmp_path / "empty.json"), "--scenario", "no-such-scene"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(line.startswith("vision-same: ") for line in err), err
    assert "cannot read" in err[0] and "not a file written by --record" in err[1]
    assert "no directory" in err[2] and "unknown scenario no-such-scene" in err[3]
