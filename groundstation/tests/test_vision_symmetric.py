"""Mirror-exact decisions (vision.symmetric): the combination of the frames' and the mirror's
analyses commutes with the flip, on tiny synthetic decisions with exact expectations."""

import itertools

import numpy as np
import pytest

from groundstation.vision import Analyzer
from groundstation.vision.camera import CameraModel
from groundstation.vision.decision import Decision
from groundstation.vision.regions import LEFT, MIDDLE, RIGHT
from groundstation.vision.symmetric import (CONFIDENCE_TIE, SINGLE_VIEW_SHARE, combine, mirror_camera,
                                            mirror_decision)

W, H = 64, 36
SIDES = ("left", "right", "none")
STATUSES = ("free", "blocked", "unknown")


def decision(side, confidence, *, status=("unknown", "unknown"), paper_side="none", bearing=None, offset=None,
             edge=(0, 0)):
    if side != "none" and bearing is None:
        bearing = 10.0 if side == "left" else -10.0
    target = None if side == "none" else (20.0 if side == "left" else 43.0, 18.0)
    points = np.array([[3.0, 4.0], [30.0, 10.0], [60.0, 20.0]])
    return Decision(side=side, bearing_deg=None if side == "none" else bearing, target_px=target,
                    confidence=confidence, reason=f"synthetic {side}", detector="sift", method="fused",
                    points=points, labels=np.array([1, 0, 1], np.int8),
                    sections=np.array([LEFT, MIDDLE, RIGHT], np.int8), timings_ms={}, notes=[],
                    details={"fusion": {"status": {"left": status[0], "right": status[1]},
                                        "paper_side": paper_side,
                                        "edge_far": {"left": edge[0], "right": edge[1]}}},
                    shape=(H, W), lateral_offset_m=offset)


def key(d):
    return (d.side, d.probe_side, round(d.confidence, 12), None if d.bearing_deg is None else round(d.bearing_deg, 12),
            None if d.lateral_offset_m is None else round(d.lateral_offset_m, 12))


def test_mirror_decision_swaps_sides_columns_and_sections_and_is_an_involution():
    d = decision("left", 0.7, status=("free", "blocked"), paper_side="left", offset=0.6)
    m = mirror_decision(d)
    assert (m.side, m.bearing_deg, m.lateral_offset_m) == ("right", -10.0, -0.6)
    assert m.target_px == (W - 1 - 20.0, 18.0)
    assert m.points[:, 0].tolist() == [60.0, 33.0, 3.0]
    assert m.sections.tolist() == [RIGHT, MIDDLE, LEFT]
    assert m.details["fusion"]["status"] == {"left": "blocked", "right": "free"}
    assert m.details["fusion"]["paper_side"] == "right"
    back = mirror_decision(m)
    assert key(back) == key(d) and back.points.tolist() == d.points.tolist()
    assert back.details["fusion"]["status"] == d.details["fusion"]["status"]


def test_mirror_camera_mirrors_the_principal_point_and_tangential_term():
    cam = CameraModel(640, 360, 560.0, 561.0, 307.25, 190.0, (-0.3, 0.1, 0.002, 0.004, 0.0), "cal")
    m = mirror_camera(cam)
    assert (m.cx, m.dist, m.name) == (639 - 307.25, (-0.3, 0.1, 0.002, -0.004, 0.0), "cal (mirrored)")
    assert mirror_camera(m) == cam


@pytest.mark.parametrize("offset", [None, 0.0, 0.3, -0.3])
def test_combine_commutes_with_the_mirror_for_every_pair_of_views(offset):
    # Every pair of sides, confidences (a tie, a near-tie, a clear difference) and statuses: the
    # combination is symmetric in its two views, and mirroring both views (and the offset from the
    # line) mirrors the result: mirrored frames give the mirrored decision.
    views = [decision(s, c, status=st, paper_side=p, offset=None if s == "none" else (o if s == "left" else -o),
                      edge=(3, 3) if o == 0.7 else (int(c * 10), 5))
             for s in SIDES for c in (0.4, 0.42, 0.8) for st in itertools.product(STATUSES, repeat=2)
             for p in SIDES for o in (0.7, 0.9) if (s == "none") == (c == 0.4) or s != "none"]
    moff = None if offset is None else -offset
    checked = 0
    for a, b in itertools.product(views[::3], views[1::4]):
        d = combine(a, b, offset_from_line_m=offset)
        assert key(d) == key(combine(b, a, offset_from_line_m=offset))
        m = combine(mirror_decision(a), mirror_decision(b), offset_from_line_m=moff)
        assert key(m) == key(mirror_decision(d)), (a.side, a.confidence, b.side, b.confidence)
        checked += 1
    assert checked > 1000


def test_agreement_keeps_the_side_with_the_mean_confidence_and_bearing():
    d = combine(decision("left", 0.6, bearing=8.0, offset=0.5), decision("left", 0.8, bearing=12.0, offset=0.7))
    assert (d.side, d.confidence, d.bearing_deg, d.lateral_offset_m) == ("left", pytest.approx(0.7), 10.0,
                                                                          pytest.approx(0.6))


def test_one_view_hovering_takes_the_other_unless_it_saw_that_side_blocked():
    d = combine(decision("none", 0.0, status=("unknown", "unknown")), decision("right", 0.8, status=("unknown", "free")))
    assert (d.side, d.confidence) == ("right", pytest.approx(SINGLE_VIEW_SHARE * 0.8))
    # ... only when the choosing view's map shows that side free (not the paper's side alone).
    d = combine(decision("none", 0.0, status=("unknown", "unknown")), decision("right", 0.8))
    assert (d.side, d.confidence, d.bearing_deg) == ("none", 0.0, None)
    d = combine(decision("none", 0.0, status=("unknown", "blocked")), decision("right", 0.8, status=("unknown", "free")))
    assert (d.side, d.confidence, d.bearing_deg) == ("none", 0.0, None)
    # Blocked in the hovering view's map, but its own paper branch chose that side and the other
    # view's map shows it free: three of four pieces of evidence: the side.
    d = combine(decision("none", 0.0, status=("unknown", "blocked"), paper_side="right"),
                decision("right", 0.8, status=("blocked", "free")))
    assert d.side == "right"


def test_opposite_sides_go_to_the_more_confident_then_the_offset_from_the_line_never_a_fixed_side():
    assert combine(decision("left", 0.9), decision("right", 0.5)).side == "left"
    assert combine(decision("left", 0.5), decision("right", 0.9)).side == "right"
    near = 0.5 + CONFIDENCE_TIE / 2
    assert combine(decision("left", 0.5), decision("right", near), offset_from_line_m=0.1).side == "left"
    assert combine(decision("left", 0.5), decision("right", near), offset_from_line_m=-0.1).side == "right"
    assert combine(decision("left", 0.5), decision("right", near)).side == "right"
    # An exact tie without an offset: hover, the only decision that is its own mirror image.
    assert combine(decision("left", 0.5), decision("right", 0.5)).side == "none"
    assert combine(decision("left", 0.5), decision("right", 0.5), offset_from_line_m=0.05).side == "left"
    # ... unless both views' paper branches chose the same side (each view preferring its own left
    # by a band of the free-space map is the map's, not the scene's: frontal-4's exact approach).
    assert combine(decision("left", 0.5, paper_side="right"), decision("right", 0.5, paper_side="right")).side == "right"
    assert combine(decision("left", 0.5, paper_side="left"), decision("right", 0.5, paper_side="left")).side == "left"
    assert combine(decision("left", 0.5, paper_side="left"), decision("right", 0.5, paper_side="right")).side == "none"
    # A side both free-space maps show free beats one only its own map does (confidences saturate).
    assert combine(decision("right", 1.0, status=("unknown", "free")),
                   decision("left", 1.0, status=("free", "free"))).side == "right"
    # Then, within the near-tie and without an offset, the shorter sidestep.
    assert combine(decision("left", 0.5, offset=0.9), decision("right", 0.5, offset=-0.7)).side == "right"
    # A side the other view saw blocked is dropped.
    assert combine(decision("left", 0.9, status=("free", "unknown")),
                   decision("right", 0.5, status=("blocked", "free"))).side == "right"
    assert combine(decision("left", 0.9, status=("free", "blocked")),
                   decision("right", 0.5, status=("blocked", "free"))).side == "none"


def test_bad_offset_and_symmetric_arguments_name_the_parameter():
    with pytest.raises(ValueError, match="offset_from_line_m"):
        combine(decision("left", 0.5), decision("left", 0.5), offset_from_line_m=float("nan"))
    with pytest.raises(ValueError, match="symmetric"):
        Analyzer(method="baseline", symmetric=True)
    with pytest.raises(ValueError, match="symmetric"):
        Analyzer(symmetric="yes")
    assert Analyzer().symmetric and not Analyzer(method="paper").symmetric


def test_a_hover_names_the_side_to_probe_and_it_mirrors():
    # No side from either view; the left blocked in one view: probe the right (and the mirror, the left).
    a = decision("none", 0.0, status=("blocked", "unknown"))
    b = decision("none", 0.0, status=("unknown", "unknown"))
    d = combine(a, b)
    assert (d.side, d.probe_side) == ("none", "right")
    assert "probe the right" in d.details["symmetric"]["probe_reason"]
    assert combine(mirror_decision(a), mirror_decision(b)).probe_side == "left"
    # neither blocked: more free evidence at the edge of the view; with none, the paper's side in both views
    a = decision("none", 0.0, edge=(0, 4), paper_side="left")
    b = decision("none", 0.0, edge=(1, 0), paper_side="left")
    assert combine(a, b).probe_side == "right"
    a, b = decision("none", 0.0, paper_side="left"), decision("none", 0.0, paper_side="left")
    assert combine(a, b).probe_side == "left"
    assert combine(a, decision("none", 0.0, paper_side="right")).probe_side == "none"   # an exact tie
    assert combine(a, decision("none", 0.0, paper_side="right"), offset_from_line_m=-0.05).probe_side == "right"
    # both sides blocked in some view: nothing to probe; a decided side is its own probe
    assert combine(decision("none", 0.0, status=("blocked", "unknown")),
                   decision("none", 0.0, status=("unknown", "blocked"))).probe_side == "none"
    assert combine(decision("left", 0.8, status=("free", "unknown")),
                   decision("left", 0.7, status=("free", "unknown"))).probe_side == "left"
