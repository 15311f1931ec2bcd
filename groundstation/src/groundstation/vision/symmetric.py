"""Mirror-exact decisions: the frames and their mirror image analysed alike, the two combined.

No stage of the analysis commutes exactly with a left-right flip of the frames: SIFT's pyramid
subsamples even columns (column x of a 640-pixel frame is column 639 - x of its mirror, odd for
even x), the Lucas-Kanade pyramid likewise, K-means starts from point order, sums run in point
order, and the rules compare with strict inequalities and a fixed left-then-right order. Making each
stage exactly equivariant is not possible at the pixel level, so the evidence is symmetrised
instead: the same analysis ``D`` runs on the frames ``f`` and on their mirror ``flip(f)``, and

    D_sym(f) = combine(D(f), mirror(D(flip(f))))

with ``combine`` symmetric in its two arguments and commuting with ``mirror``. Because
``flip(flip(f)) == f`` exactly, ``D_sym(flip(f)) == mirror(D_sym(f))`` for any deterministic
``D``: mirrored scenes give mirrored decisions by construction, whatever the scene.

A near-tie (the two analyses choose opposite sides with about the same confidence) is broken by
the drone's lateral offset from its flight line, which mirrors with the scene, never by a fixed
side; a perfect tie without that offset is a hover (the only side equal to its own mirror image).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..checks import check_range
from .camera import CameraModel
from .decision import Decision
from .fused import choose_probe_side
from .regions import LEFT, RIGHT

OTHER = {"left": "right", "right": "left", "none": "none"}
# Two analyses choosing opposite sides: the more confident one wins when the confidences differ by
# more than this; within it the drone's offset from its line decides (the shorter way round).
CONFIDENCE_TIE = 0.05
# An offset from the flight line smaller than this (m) is no evidence of a side (the odometry's
# drift over an approach is a few centimetres).
OFFSET_TIE_M = 0.02
# One analysis chooses a side and the other hovers: the side is taken (unless the hovering one saw
# it blocked) at this share of its confidence, since only one of the two views supports it.
SINGLE_VIEW_SHARE = 0.85
# Two views' sidesteps differ when their magnitudes differ by more than this (m).
SIDESTEP_TIE_M = 0.05


def mirror_camera(camera: CameraModel) -> CameraModel:
    """The camera that takes the mirror image of ``camera``'s pictures.

    The principal point mirrors (``cx -> (width - 1) - cx``) and the tangential coefficient of the
    horizontal axis changes sign (``p2 -> -p2``: OpenCV's model with x -> -x); the radial terms
    and ``p1`` stay. Mirroring twice gives the camera back (exactly for a centred ``cx``).
    """
    k1, k2, p1, p2, k3 = camera.dist
    return dataclasses.replace(camera, cx=(camera.width - 1) - camera.cx, dist=(k1, k2, p1, -p2, k3),
                               name=camera.name[:-len(MIRRORED)] if camera.name.endswith(MIRRORED)
                               else camera.name + MIRRORED)


MIRRORED = " (mirrored)"


def mirror_decision(d: Decision) -> Decision:
    """The decision ``d`` seen in the mirror: sides, bearings, offsets, columns and sections swapped.

    Parameters
    ----------
    d : Decision
        A decision on frames of width ``d.shape[1]``.

    Returns
    -------
    Decision
        A new decision; ``details`` gains ``"mirrored": True`` and a swapped ``fusion.status``.
    """
    w = d.shape[1]
    points = np.asarray(d.points, float).copy()
    if points.size:
        points[:, 0] = (w - 1) - points[:, 0]
    sections = np.asarray(d.sections).copy()
    sections[np.asarray(d.sections) == LEFT] = RIGHT
    sections[np.asarray(d.sections) == RIGHT] = LEFT
    details = dict(d.details)
    fusion = details.get("fusion")
    if isinstance(fusion, dict) and isinstance(fusion.get("status"), dict):
        st = fusion["status"]
        details["fusion"] = {**fusion, "status": {"left": st.get("right"), "right": st.get("left")}}
        for key in ("paper_side", "free_space_side"):
            if key in fusion:
                details["fusion"][key] = OTHER.get(fusion[key], fusion[key])
        for key in ("edge_far", "far_evidence", "side_obstacle", "near_to_edge", "unknown_outward", "far_depth"):
            if isinstance(fusion.get(key), dict):
                details["fusion"][key] = {"left": fusion[key].get("right"), "right": fusion[key].get("left")}
    details["mirrored"] = True
    return dataclasses.replace(
        d, side=OTHER[d.side], bearing_deg=None if d.bearing_deg is None else -d.bearing_deg,
        probe_side=OTHER[d.probe_side],
        target_px=None if d.target_px is None else ((w - 1) - d.target_px[0], d.target_px[1]),
        lateral_offset_m=None if d.lateral_offset_m is None else -d.lateral_offset_m,
        points=points, sections=sections, details=details)


def _fusion(d: Decision) -> dict:
    return d.details.get("fusion") or {}


def _vetoed(other: Decision, chooser: Decision) -> bool:
    """Whether ``other``'s evidence vetoes ``chooser``'s side: its free-space map saw that side
    blocked by near depth, unless its own paper branch chose that side as well and ``chooser``'s
    map shows it free (then three of the four pieces of evidence support the side: the blocked
    band is taken for the depth noise of one view)."""
    side = chooser.side
    if (_fusion(other).get("status") or {}).get(side) != "blocked":
        return False
    return not (_fusion(other).get("paper_side") == side and (_fusion(chooser).get("status") or {}).get(side) == "free")


def _mean(values):
    values = [float(v) for v in values if v is not None]
    return sum(values) / len(values) if values else None


def combine(own: Decision, mirrored: Decision, *, offset_from_line_m: float | None = None) -> Decision:
    """One decision from two analyses of the same scene: of the frames, and of their mirror image
    (already mirrored back with :func:`mirror_decision`).

    Symmetric in ``own`` and ``mirrored`` for the decision's side, confidence, bearing and lateral
    offset, and commuting with :func:`mirror_decision` (with ``offset_from_line_m`` negated), so
    that the analysis of mirrored frames gives the mirrored decision.

    Parameters
    ----------
    own, mirrored : Decision
        The two analyses, in the frames' orientation.
    offset_from_line_m : float, optional
        The drone's lateral offset from its flight line (m, positive LEFT), from the mission's
        odometry: breaks a near-tie toward the side the drone already is on (the obstacle stands
        on the line, so that way round is shorter). None: unknown.

    Returns
    -------
    Decision
        ``own``'s points and labels (the picture's evidence) with the combined side, confidence,
        bearing, target and offset; ``details["symmetric"]`` records both sides.

    Notes
    -----
    * Both choose side S: S, with the mean confidence, bearing and offset of the two.
    * One chooses S, the other hovers: S at ``SINGLE_VIEW_SHARE`` of its confidence when the
      choosing view's free-space map shows S free, unless the hovering analysis saw S blocked by near depth (then hover) without its own paper branch
      choosing S while the choosing view's map shows S free (see :func:`_vetoed`).
    * Opposite sides: a side the other analysis vetoes is dropped; otherwise the side more of the
      two free-space maps show free; then the more confident side when the confidences differ by
      more than ``CONFIDENCE_TIE``, else the side the drone is offset to (beyond
      ``OFFSET_TIE_M``), else the shorter sidestep (beyond ``SIDESTEP_TIE_M``), else the more
      confident one; an exact tie goes to the side both views' paper branches chose, else hovers.
    """
    if offset_from_line_m is not None:
        offset_from_line_m = float(check_range(offset_from_line_m, "offset_from_line_m", -100.0, 100.0))
        if not math.isfinite(offset_from_line_m):
            raise ValueError(f"offset_from_line_m: {offset_from_line_m!r} is not finite")
    a, b = own, mirrored
    ca, cb = float(a.confidence), float(b.confidence)
    if a.side == b.side:
        side, conf, why = a.side, 0.5 * (ca + cb), f"the frames and their mirror image agree: {a.side}"
        backers = [a, b] if side != "none" else []
    elif "none" in (a.side, b.side):
        one, other = (a, b) if a.side != "none" else (b, a)
        side = one.side
        if (_fusion(one).get("status") or {}).get(side) != "free":
            # One view's side without its own free-space map showing it free (the paper's side
            # alone, capped) is too weak to override the other view's hover: the two views of a
            # poorly seen scene then disagree on the little far evidence there is.
            side, conf, backers = "none", 0.0, []
            why = f"one view chose the {one.side} without seeing it free, the other no side: hover"
        elif _vetoed(other, one):
            side, conf, backers = "none", 0.0, []
            why = f"one view chose the {one.side}, which the other saw blocked: hover"
        else:
            conf, backers = SINGLE_VIEW_SHARE * float(one.confidence), [one]
            why = f"one view chose the {side}, the other no side without vetoing it"
    else:
        candidates = [d for d in (a, b) if not _vetoed(a if d is b else b, d)]
        if len(candidates) == 1:
            side, conf, backers = candidates[0].side, SINGLE_VIEW_SHARE * float(candidates[0].confidence), candidates
            why = f"the views disagree; the {OTHER[side]} was seen blocked: {side}"
        elif not candidates:
            side, conf, backers, why = "none", 0.0, [], "the views disagree and each saw the other's side blocked: hover"
        else:
            hi, lo = (a, b) if ca > cb else (b, a)
            # How many of the two free-space maps show each view's side free: a side both maps
            # see free beats one that only its own view's map does (confidences saturate at 1).
            seen = {d.side: sum((_fusion(v).get("status") or {}).get(d.side) == "free" for v in (a, b)) for d in (a, b)}
            reach = {d.side: abs(d.lateral_offset_m) for d in (a, b) if d.lateral_offset_m is not None}
            if seen[a.side] != seen[b.side]:
                pick = a if seen[a.side] > seen[b.side] else b
                why = (f"the views disagree; the {pick.side} is free in {seen[pick.side]} of the two free-space maps, "
                       f"the {OTHER[pick.side]} in {seen[OTHER[pick.side]]}")
            elif abs(ca - cb) > CONFIDENCE_TIE:
                pick, why = hi, f"the views disagree; the {hi.side} is the more confident ({max(ca, cb):.2f} vs {min(ca, cb):.2f})"
            elif offset_from_line_m is not None and abs(offset_from_line_m) > OFFSET_TIE_M:
                want = "left" if offset_from_line_m > 0 else "right"
                pick = a if a.side == want else b
                why = (f"the views disagree with a near-tie ({ca:.2f} vs {cb:.2f}); the drone is "
                       f"{abs(offset_from_line_m):.2f} m {want} of its line: {want}")
            elif len(reach) == 2 and abs(reach["left"] - reach["right"]) > SIDESTEP_TIE_M:
                want = "left" if reach["left"] < reach["right"] else "right"
                pick = a if a.side == want else b
                why = (f"the views disagree with a near-tie ({ca:.2f} vs {cb:.2f}); the {want} needs the shorter "
                       f"sidestep ({reach['left']:.2f} m left, {reach['right']:.2f} m right)")
            elif ca != cb:
                pick, why = hi, f"the views disagree with a near-tie; the {hi.side} is the more confident ({ca:.2f} vs {cb:.2f})"
            elif _fusion(a).get("paper_side") == _fusion(b).get("paper_side") in ("left", "right"):
                # An exact tie of two views that each prefer their own left (or right): the band
                # edges of the free-space map, not the scene, made the difference. The paper's
                # branch seeing the same side in both views is evidence of the scene.
                want = _fusion(a)["paper_side"]
                pick = a if a.side == want else b
                why = f"the views disagree with equal confidence; the paper's branch chose the {want} in both"
            else:
                pick, why = None, "the views disagree with equal confidence and no offset from the line: hover"
            if pick is None:
                side, conf, backers = "none", 0.0, []
            else:
                side, conf, backers = pick.side, SINGLE_VIEW_SHARE * float(pick.confidence), [pick]
    target = None
    if backers:
        xs = [d.target_px for d in backers if d.target_px is not None]
        if xs:
            target = (_mean(x[0] for x in xs), _mean(x[1] for x in xs))
    details = dict(own.details)
    probe, probe_reason = side, ""
    if side == "none" and isinstance(_fusion(a).get("status"), dict) and isinstance(_fusion(b).get("status"), dict):
        probe, probe_reason = choose_probe_side([_fusion(a), _fusion(b)], offset_from_line_m=offset_from_line_m)
    details["symmetric"] = {"own_side": a.side, "own_confidence": ca, "mirror_side": b.side,
                            "mirror_confidence": cb, "offset_from_line_m": offset_from_line_m,
                            "own_reason": a.reason, "mirror_reason": b.reason, "probe_reason": probe_reason}
    return dataclasses.replace(
        own, side=side, confidence=min(1.0, max(0.0, conf)),
        bearing_deg=_mean(d.bearing_deg for d in backers) if backers else None,
        target_px=target, lateral_offset_m=_mean(d.lateral_offset_m for d in backers) if backers else None,
        probe_side=probe,
        reason=f"{why} (frames: {a.reason} | mirror: {b.reason})", details=details)
