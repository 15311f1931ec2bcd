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

The rule is its own mirror image: swapping "left" and "right" in every input swaps them in the
output.
"""

from __future__ import annotations

import dataclasses

from ..checks import check_choice, check_range

SIDE_STATUSES = ("free", "blocked", "unknown")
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
                   status: dict) -> FusedChoice:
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
    if status[paper_side] == "blocked":
        if status[other] == "free":
            return FusedChoice(other, "free-space", f,
                               f"the paper's {paper_side} is blocked by near depth; free space shows the {other} free")
        return FusedChoice("none", "none", 0.0,
                           f"the paper's {paper_side} is blocked by near depth and the {other} is "
                           f"{status[other]}: hover")
    if status[paper_side] == "free":
        fs = f if free_side == paper_side else 0.0
        return FusedChoice(paper_side, "paper", 1.0 - (1.0 - p) * (1.0 - fs),
                           f"the paper's {paper_side}, free in the free-space map too")
    if free_side == other and f > p:
        # No evidence for the paper's side, more confident evidence for the other: the other.
        return FusedChoice(other, "free-space", f,
                           f"the paper's {paper_side} ({p:.2f}) is unknown in the free-space map, which shows "
                           f"the {other} free with more confidence ({f:.2f})")
    return FusedChoice(paper_side, "paper", p,
                       f"the paper's {paper_side}; free space has no evidence against it")
