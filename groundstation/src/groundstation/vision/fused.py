"""The fused decision: the paper method's side, vetoed by the free-space evidence.

On clean pictures the paper's region classification picks the preferred side; on degraded ones it
sometimes picks the side a side obstacle blocks. The free-space map never picked a blocked side in
the benchmark but hovers more often. The rule keeps the paper's choice unless the depth evidence
says that side is blocked:

* paper side S, free space says S is blocked (every corridor on S crosses a near band): take the
  other side when free space shows it free, else hover ("none");
* paper side S, free space says S is free or does not know: keep S and the paper's bearing, with
  the free-space lateral offset when S is free there; except when S is unknown and the free-space
  path chose the other side with a higher confidence than the paper's: then the other side;
* paper "none": take the free-space side when it is confident enough, else hover.

When both sides are free in the map the paper's choice is checked against the corridors: the side
whose clearance is clearly larger (beyond the depth noise, ``safepath.CLEARANCE_MARGIN``) wins,
and a paper side resting only on point counts or on an exact tie of its region ratios (bases
"evidence", "ratio", "one-sided", "unseen": more texture on one side, or the fixed ``left <= right``
order) yields to the geometry: the shorter sidestep, then the larger clearance. A scene and its
mirror image then give mirrored decisions: what breaks a tie mirrors with the scene.

The rule is its own mirror image: swapping "left" and "right" in every input swaps them in the
output.
"""

from __future__ import annotations

import dataclasses

from ..checks import check_choice, check_range

from .safepath import CLEARANCE_MARGIN, SIDESTEP_MARGIN_M

SIDE_STATUSES = ("free", "blocked", "unknown")
# The paper's bases that rest on the scene's geometry (a section obstacle and the other free, or
# one section's ratio crossing the reference first); the others count points or break an exact
# tie by a fixed order.
GEOMETRIC_BASES = ("opposite", "stepped")
OTHER = {"left": "right", "right": "left"}
# A free-space side is taken on its own (the paper gave "none") from this confidence on: the
# free-space path's floor (0.4, one far band) scaled by the share of a full set of tracks.
MIN_FREE_SPACE_CONFIDENCE = 0.3


@dataclasses.dataclass
class FusedChoice:
    """The outcome of :func:`fuse_decisions`.

    Attributes
    ----------
    side : {"left", "right", "none"}
    source : {"paper", "free-space", "none"}
        Whose bearing, target and offset the decision takes: the paper's (with the free-space
        offset when that side is free), the free-space path's, or neither (hover).
    confidence : float
        In [0, 1].
    reason : str
    """

    side: str
    source: str
    confidence: float
    reason: str


def fuse_decisions(paper_side: str, paper_confidence: float, free_side: str, free_confidence: float,
                   status: dict, *, paper_basis: str = "", corridors: dict | None = None,
                   paper_seen_free: bool = True, far_evidence: dict | None = None,
                   unknown_outward: dict | None = None) -> FusedChoice:
    """The paper method's side, checked against the free-space evidence of each side.

    Parameters
    ----------
    paper_side : {"left", "right", "none"}
        The paper method's choice.
    paper_confidence : float
        Its confidence, in [0, 1].
    free_side : {"left", "right", "none"}
        The free-space path's choice.
    free_confidence : float
        Its confidence, in [0, 1].
    status : dict
        ``{"left": s, "right": s}`` with s one of "free" (a corridor there is free), "blocked"
        (every corridor in view crosses a near band) or "unknown".
    paper_basis : str
        What the paper's side rests on (``regions.SeparationResult.basis``: "opposite",
        "stepped", "evidence", "ratio", "one-sided", "unseen"); "" when unknown.
    paper_seen_free : bool
        Whether the paper's own classification shows its side a free region (equation 6 at the
        template's reference). False when it chose the lesser of two obstacle regions: then the
        side is taken only when the free-space map shows it free.
    far_evidence : dict, optional
        ``{"left": n, "right": n}``: free-evidence points of the map's far bands on each half of
        the picture. When neither side is known, the paper's side is taken only with some (a
        picture with no free evidence at the flight's height shows nothing the paper's section
        could be free by, there: the far points above and below a texture-less side obstacle).
    corridors : dict, optional
        ``{"left": (offset_m, clearance_m, extent_m), "right": (...)}``: each free side's
        sidestep (m) and clearance (m) from the free-space path, and how far the frontal
        obstacle's points reach on that side (m, or None); needed to compare two free sides.
    unknown_outward : dict, optional
        ``{"left": n, "right": n}``: bands without features outward of the near obstacles on each
        half (``pipeline.unknown_outward``). Of two free sides whose clearances do not differ, the
        one with fewer is taken: a feature-less area beside the frontal obstacle is what a
        texture-less obstacle looks like.

    Returns
    -------
    FusedChoice

    Notes
    -----
    Agreement (the paper's side is free in the map) combines the two confidences as independent
    evidence, ``1 - (1 - p)(1 - f)``; an unknown side keeps the paper's confidence; a side taken
    from the free space keeps the free-space confidence.

    Examples
    --------
    >>> fuse_decisions("left", 0.6, "right", 0.5, {"left": "blocked", "right": "free"}).side
    'right'
    """
    check_choice(paper_side, "paper_side", ("left", "right", "none"))
    check_choice(free_side, "free_side", ("left", "right", "none"))
    p = float(check_range(paper_confidence, "paper_confidence", 0.0, 1.0))
    f = float(check_range(free_confidence, "free_confidence", 0.0, 1.0))
    if not isinstance(status, dict) or set(status) != {"left", "right"}:
        raise ValueError(f"status: expected a dict with keys 'left' and 'right', got {status!r}")
    for side in ("left", "right"):
        check_choice(status[side], f"status[{side!r}]", SIDE_STATUSES)
    if free_side != "none" and status[free_side] != "free":
        raise ValueError(f"status: the free-space side {free_side!r} is {status[free_side]!r}, not 'free'")

    if paper_side == "none":
        if free_side != "none" and f >= MIN_FREE_SPACE_CONFIDENCE:
            return FusedChoice(free_side, "free-space", f,
                               f"the paper method gives no side; free space shows the {free_side} free")
        why = "no side" if free_side == "none" else f"the {free_side} with too little confidence ({f:.2f})"
        return FusedChoice("none", "none", 0.0, f"the paper method gives no side and free space {why}: hover")
    other = OTHER[paper_side]
    if not paper_seen_free and status[paper_side] != "free":
        # Both sections obstacle regions: the paper picked the lesser evil; only the depth
        # evidence can show a way (a wall of boxes with a gap narrower than the drone: hover).
        if status[other] == "free":
            return FusedChoice(other, "free-space", f,
                               f"the paper's {paper_side} is an obstacle region too, not free in the free-space "
                               f"map; free space shows the {other} free")
        return FusedChoice("none", "none", 0.0,
                           f"the paper's {paper_side} is the lesser of two obstacle regions and free space shows "
                           f"no side free: hover")
    if status[paper_side] == "blocked":
        if status[other] == "free":
            return FusedChoice(other, "free-space", f,
                               f"the paper's {paper_side} is blocked by near depth; free space shows the {other} free")
        return FusedChoice("none", "none", 0.0,
                           f"the paper's {paper_side} is blocked by near depth and the {other} is "
                           f"{status[other]}: hover")
    if status[paper_side] == "free" and status[other] == "free" and corridors is not None:
        better = _geometric_choice(corridors, paper_side, paper_basis, unknown_outward)
        if better is not None and better[0] == other:
            fo = f if free_side == other else 0.0
            return FusedChoice(other, "free-space", max(fo, 1.0 - CORRIDOR_CONFIDENCE_LOSS),
                               f"both sides are free; the paper's {paper_side} yields: {better[1]}")
    if status[paper_side] == "free":
        fs = f if free_side == paper_side else 0.0
        return FusedChoice(paper_side, "paper", 1.0 - (1.0 - p) * (1.0 - fs),
                           f"the paper's {paper_side}, free in the free-space map too")
    # The paper's side is unknown in the map: no corridor there shows free space (featureless bands
    # where the background should show: a texture-less side obstacle is seen as nothing at all,
    # and the paper's section then holds only the far points around it).
    if status[other] == "free":
        return FusedChoice(other, "free-space", f if free_side == other else 1.0 - CORRIDOR_CONFIDENCE_LOSS,
                           f"the paper's {paper_side} ({p:.2f}) is unknown in the free-space map, which shows "
                           f"the {other} free")
    # The other side unknown too, or blocked by near depth (a side obstacle there: the paper's
    # classification then agrees with the depth that its side is the way out). Either way the
    # paper's side is taken only with free evidence at the flight's height on its half of the
    # picture: a box on that side, texture-less or not, hides the far wall there.
    known = "knows neither side" if status[other] == "unknown" else f"shows the {other} blocked"
    if far_evidence is not None and not far_evidence.get(paper_side):
        return FusedChoice("none", "none", 0.0,
                           f"the paper's {paper_side}: free space {known} and sees no free space on the "
                           f"{paper_side} at the flight's height: hover")
    if far_evidence is None and status[other] == "blocked":
        return FusedChoice("none", "none", 0.0,
                           f"the paper's {paper_side} is unknown in the free-space map and the {other} blocked: hover")
    return FusedChoice(paper_side, "paper", min(p, UNKNOWN_SIDES_CONFIDENCE),
                       f"the paper's {paper_side}, unknown in the free-space map, which {known}")


# Both sides unknown in the map: the paper's side alone, with at most this confidence.
UNKNOWN_SIDES_CONFIDENCE = 0.5
# A side taken over the paper's on geometry alone keeps at least this confidence (1 - loss).
CORRIDOR_CONFIDENCE_LOSS = 0.5


def _geometric_choice(corridors: dict, paper_side: str, paper_basis: str, unknown_outward: dict | None = None):
    """(side, why) that the corridors of two free sides prefer over the paper's, or None."""
    try:
        (lo, lc, le), (ro, rc, re) = corridors["left"], corridors["right"]
        lo, lc, ro, rc = abs(float(lo)), float(lc), abs(float(ro)), float(rc)
        le = None if le is None else float(le)
        re = None if re is None else float(re)
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"corridors: expected {{'left': (offset_m, clearance_m, extent_m), 'right': (...)}}, "
                         f"got {corridors!r}") from None
    diff = 1.0 / lc - 1.0 / rc
    if abs(diff) > CLEARANCE_MARGIN:
        side = "left" if diff < 0 else "right"
        return side, f"the {side} has the larger clearance ({lc:.1f} m left, {rc:.1f} m right)"
    if isinstance(unknown_outward, dict):
        lu, ru = int(unknown_outward.get("left") or 0), int(unknown_outward.get("right") or 0)
        if lu != ru:
            side = "left" if lu < ru else "right"
            return side, (f"the {OTHER[side]} shows more of the view beside the obstacle without features, where a "
                          f"texture-less obstacle may stand ({lu} bands left, {ru} right): the {side}")
    if abs(lo - ro) > SIDESTEP_MARGIN_M:
        side = "left" if lo < ro else "right"
        return side, f"the {side} needs the shorter sidestep ({lo:.2f} m left, {ro:.2f} m right)"
    # The band map puts the obstacle's edges on band borders (9 cm apart at 1.2 m): how far the
    # frontal obstacle's points reach measures the drone's offset from its centre, which mirrors
    # with the scene.
    if le is not None and re is not None and abs(le - re) > EXTENT_MARGIN_M:
        side = "left" if le < re else "right"
        return side, (f"the {side} is the shorter way round the obstacle (its points reach {le:.2f} m left, "
                      f"{re:.2f} m right)")
    if paper_basis in GEOMETRIC_BASES:
        return None
    # The paper's side rests on point counts or a fixed order: the geometry breaks the tie.
    why = f"the paper's basis ({paper_basis or 'unknown'}) is no geometric evidence"
    if le is not None and re is not None and le != re:
        side = "left" if le < re else "right"
        return side, f"{why}; the obstacle reaches {le:.3f} m left, {re:.3f} m right: the {side}"
    if lo != ro:
        side = "left" if lo < ro else "right"
        return side, f"{why}; the {side} needs the shorter sidestep ({lo:.2f} m left, {ro:.2f} m right)"
    if lc != rc:
        side = "left" if lc > rc else "right"
        return side, f"{why}; the {side} has the larger clearance ({lc:.2f} m left, {rc:.2f} m right)"
    return None


# Two sidesteps differ when the obstacle's reach on the two sides differs by more than this (m):
# a drone 3 cm or more off the obstacle's centre line takes the shorter way round.
EXTENT_MARGIN_M = 0.03


def choose_probe_side(fusions: list, *, offset_from_line_m: float | None = None) -> tuple:
    """The side the LIDAR may probe when the camera gives no side: one where no view saw a side obstacle.

    The mission then slides that way with the LIDAR's beam on the obstacle's face and passes only
    where the beam reads a lane clear for the hull (``SIDESTEP``): the range sensor decides what the
    pictures could not (a free side beyond the frame's edge at the stop, a texture-less side
    obstacle), and a side where the depth shows an obstacle of its own beside the frontal one is
    not probed.

    Parameters
    ----------
    fusions : list of dict
        Each view's ``details["fusion"]`` (the frames', and the mirror image's mirrored back):
        ``status`` (``{"left": s, "right": s}``, s as in :func:`fuse_decisions`), and optionally
        ``side_obstacle`` (``{"left": bool, "right": bool}``: a near obstacle on that half beyond
        a slit of free space, or deeper than the LIDAR's range, ``pipeline.side_obstacles``;
        without it a ``"blocked"`` status counts as one), ``edge_far`` and ``far_evidence`` (``{"left": n,
        "right": n}``: free-evidence points of the far bands that reach the edge of the map on
        that side, and of those outward of its near bands, see ``pipeline.edge_far_evidence`` and
        ``pipeline.far_evidence``), ``far_depth`` (``{"left": m, "right": m}``: the nearest depth of
        that far evidence, ``pipeline.far_depth``), ``near_to_edge`` (``{"left": bool, "right": bool}``,
        ``pipeline.near_to_edge``), ``paper_side``.
    offset_from_line_m : float, optional
        The drone's lateral offset from its flight line (m, positive LEFT): the shorter way round
        when the evidence ties. None: unknown.

    Returns
    -------
    side : {"left", "right", "none"}
        "none" when some view shows a side obstacle on each side, or when two open sides tie
        exactly.
    reason : str

    Notes
    -----
    Both sides open: the side with more free evidence at the edge of the view (the far wall beside
    the obstacle, not glimpsed through a slit), then the side whose far evidence lies clearly deeper
    (inverse depths apart by more than ``safepath.CLEARANCE_MARGIN``: the other's is a box standing
    behind the frontal one), then more free evidence outward of the near bands, then the side where
    fewer views see the obstacle's near bands run on to the frame's edge (``near_to_edge``), then the
    side the paper's branch chose in every view (``paper_side``), then the side the drone is offset
    to. (The count of feature-less bands that breaks a tie of two free sides in
    :func:`fuse_decisions` is no evidence here: with no free evidence either side, how many plain
    bands each side shows follows where the frontal box stands in the frame, and the benchmark's
    side-4-left-d60 #2 and side-4-right-d60 #0 show the same counts with the side box on opposite
    sides.) Every rule mirrors with the scene. A wrong probe is not a
    collision course: the LIDAR's beam finds no lane where the side obstacle stands, and the slide
    goes on past it.

    Examples
    --------
    >>> choose_probe_side([{"status": {"left": "blocked", "right": "unknown"}}])
    ('right', 'the left shows an obstacle beside the frontal one, the right not: probe the right')
    """
    if not fusions:
        raise ValueError("fusions: expected at least one view's fusion details")
    status = []
    for f in fusions:
        st = f.get("status") if isinstance(f, dict) else None
        if not isinstance(st, dict) or set(st) != {"left", "right"}:
            raise ValueError(f"fusions: each needs a status with keys 'left' and 'right', got {f!r}")
        status.append(st)

    def blocked(f, st, side):
        obstacle = f.get("side_obstacle")
        return bool(obstacle.get(side)) if isinstance(obstacle, dict) else st[side] == "blocked"

    open_ = [s for s in ("left", "right") if not any(blocked(f, st, s) for f, st in zip(fusions, status))]
    if not open_:
        return "none", "both sides show an obstacle beside the frontal one: nothing to probe"
    if len(open_) == 1:
        side = open_[0]
        return side, f"the {OTHER[side]} shows an obstacle beside the frontal one, the {side} not: probe the {side}"

    def total(key, side):
        return sum(int((f.get(key) or {}).get(side) or 0) for f in fusions)

    def nearest(side):
        depths = [float(z) for f in fusions for z in [(f.get("far_depth") or {}).get(side)] if z is not None]
        return min(depths) if depths else None

    left, right = total("edge_far", "left"), total("edge_far", "right")
    if left != right:
        side = "left" if left > right else "right"
        return side, (f"neither side is blocked; free evidence at the edge of the view: {left} points left, {right} "
                      f"right: probe the {side}")
    zl, zr = nearest("left"), nearest("right")
    if zl is not None and zr is not None and abs(1.0 / zl - 1.0 / zr) > CLEARANCE_MARGIN:
        side = "left" if zl > zr else "right"
        return side, (f"neither side is blocked; the free evidence beside the obstacle lies deeper on the {side} "
                      f"({zl:.1f} m left, {zr:.1f} m right: something stands behind on the {OTHER[side]}): "
                      f"probe the {side}")
    left, right = total("far_evidence", "left"), total("far_evidence", "right")
    if left != right:
        side = "left" if left > right else "right"
        return side, (f"neither side is blocked; free evidence outward of the near obstacles: {left} points left, "
                      f"{right} right: probe the {side}")
    left, right = total("near_to_edge", "left"), total("near_to_edge", "right")
    if left != right:
        side = "left" if left < right else "right"
        return side, (f"neither side is blocked and the free evidence ties; the obstacle's near bands run on to "
                      f"the frame's edge on the {OTHER[side]} in more views ({max(left, right)} of {len(fusions)}): "
                      f"probe the {side}")
    papers = {f.get("paper_side") for f in fusions}
    if len(papers) == 1 and papers <= {"left", "right"}:
        side = papers.pop()
        return side, (f"neither side is blocked and the free evidence ties; the paper's branch chose the {side} "
                      f"in {'every view' if len(fusions) > 1 else 'the view'}: probe the {side}")
    if offset_from_line_m is not None and abs(offset_from_line_m) > PROBE_OFFSET_TIE_M:
        side = "left" if offset_from_line_m > 0 else "right"
        return side, (f"neither side is blocked and the evidence ties; the drone is {abs(offset_from_line_m):.2f} m "
                      f"{side} of its line: probe the {side}")
    return "none", "neither side is blocked and the evidence ties exactly: nothing tells which side to probe"


# An offset from the flight line smaller than this (m) is no evidence of a side (odometry drift).
PROBE_OFFSET_TIE_M = 0.02
