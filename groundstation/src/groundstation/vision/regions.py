"""Region classification, section 3.3 of the paper: equations 5 and 6, Figures 5 to 8.

For one frame separation (15 cm: frames 2->3, 30 cm: frames 1->3):

1. the image is split into sections (left, middle, right); within each section the distance
   ratio of every pair of its points is computed (Figure 5a);
2. a point is an *obstacle point* when more than 40% of its usable pair ratios exceed the
   reference ratio (the template at 300 cm; Figure 5b);
3. a section's region ratio is (obstacle points) / (free points) (eq. 5): above 1 it is an
   obstacle region, below 1 a free region (eq. 6);
4. when the left and right sections agree, the reference is stepped (up when both are obstacle,
   down when both are free) until one of them flips (Figure 7): the side that becomes free first,
   or stays free longest, offers less resistance.

The 15 cm and 30 cm results are then fused (Figure 8, :func:`fuse`).

Label codes of points: :data:`OBSTACLE` (1), :data:`FREE` (0), :data:`UNKNOWN` (-1: no usable
pair in its section, so no evidence either way).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..checks import check_choice, check_points, check_range
from .neighbours import MIN_POINTS_FOR_TREE, candidate_query, nearest_far_enough
from .ratios import MIN_PAIR_DISTANCE_PX

OBSTACLE, FREE, UNKNOWN = 1, 0, -1
LEFT, MIDDLE, RIGHT = 0, 1, 2
SECTION_NAMES = ("left", "middle", "right")
OBSTACLE_FRACTION = 0.4
MIDDLE_FRACTION = 1.0 / 3.0
# The paper steps the 15 cm reference by 0.01 (1.05, 1.06, 1.07, Figure 7). Near 3 m that is a
# change of ~55 cm in distance; the 30 cm ratio changes twice as fast with distance, so its step
# is 0.02 to move the threshold by the same distance.
STEP_PER_15CM = 0.01
MAX_STEPS = 20
MAX_PARTNERS = 150
# Pairing of the 40% rule. "section": every pair of the section (the paper, Figure 5). "local":
# each point with its NEIGHBOURS nearest points of the section. A pair spanning a depth edge
# (a near box point with the far wall behind it) has a ratio that belongs to neither surface;
# near neighbours mostly lie on the same surface, so a far point beside a near box is not outvoted
# by the box's points (see docs/vision.md for the measured difference).
PAIRINGS = ("section", "local")
NEIGHBOURS = 10
# Tie-break when both sides are free regions. "paper": lower the reference until one side turns
# into an obstacle region (Figure 7). "evidence": first compare the number of free points (a
# texture-less obstacle shows as a lack of points, so the side with clearly more free points has
# more evidence of free space), and step only when they are within EVIDENCE_FACTOR of each other.
TIE_BREAKS = ("paper", "evidence")
EVIDENCE_FACTOR = 1.5


def assign_sections(x, width: int, *, middle_fraction: float = MIDDLE_FRACTION) -> np.ndarray:
    """Section of each point from its x coordinate.

    Parameters
    ----------
    x : array_like, shape (N,)
        Column (pixels) of each point.
    width : int
        Frame width (pixels).
    middle_fraction : float
        Width of the middle section as a fraction of the frame, in [0, 1). 0 gives two halves
        (the paper's left and right sections only).

    Returns
    -------
    ndarray of int8, shape (N,)
        :data:`LEFT`, :data:`MIDDLE` or :data:`RIGHT`.
    """
    check_range(middle_fraction, "middle_fraction", 0.0, 0.95)
    if width <= 0:
        raise ValueError(f"width: {width!r} must be positive")
    x = np.asarray(x, float).ravel()
    lo = width * (1.0 - middle_fraction) / 2.0
    hi = width - lo
    out = np.full(x.shape, MIDDLE, np.int8)
    out[x < lo] = LEFT
    out[x >= hi] = RIGHT
    return out


def obstacle_points(ratios, reference: float, *, fraction: float = OBSTACLE_FRACTION):
    """The thresholding of Figure 5: which points lie on an obstacle.

    Parameters
    ----------
    ratios : array_like, shape (N, N)
        Pair distance ratios (see :func:`~groundstation.vision.ratios.distance_ratios`); the
        diagonal and NaN entries are ignored.
    reference : float
        Reference ratio: a pair whose ratio exceeds it is marked 1 (Figure 5b).
    fraction : float
        A point is an obstacle point when strictly more than this fraction of its usable pairs
        are marked (0.4 in the paper).

    Returns
    -------
    labels : ndarray of int8, shape (N,)
        :data:`OBSTACLE`, :data:`FREE`, or :data:`UNKNOWN` (no usable pair).
    percent : ndarray of float, shape (N,)
        Percentage of marked pairs (NaN when unknown), as in the last row of Figure 5b.
    """
    r = np.asarray(ratios, float)
    if r.ndim != 2 or r.shape[0] != r.shape[1]:
        raise ValueError(f"ratios: expected a square matrix, got shape {r.shape}")
    check_range(fraction, "fraction", 0.0, 1.0)
    n = len(r)
    usable = np.isfinite(r) & ~np.eye(n, dtype=bool)
    marked = usable & (np.where(usable, r, 0.0) > reference)
    count = usable.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = marked.sum(1) / count
    labels = np.where(share > fraction, OBSTACLE, FREE).astype(np.int8)
    labels[count == 0] = UNKNOWN
    percent = np.where(count > 0, 100.0 * share, np.nan)
    return labels, percent


def region_ratio(labels) -> float:
    """Equation 5: the number of obstacle points over the number of free points of a section.

    Returns
    -------
    float
        ``inf`` when there are obstacle points and no free point, NaN when there is neither.
    """
    lab = np.asarray(labels)
    n_obstacle = int((lab == OBSTACLE).sum())
    n_free = int((lab == FREE).sum())
    if n_free == 0:
        return math.inf if n_obstacle else math.nan
    return n_obstacle / n_free


def region_class(ratio: float) -> str:
    """Equation 6: "obstacle" when the region ratio is >= 1, "free" below 1, "unknown" for NaN.

    The paper leaves a ratio of exactly 1 undefined; it is an obstacle region here, to be
    conservative.
    """
    if math.isnan(ratio):
        return "unknown"
    return "obstacle" if ratio >= 1.0 else "free"


@dataclasses.dataclass
class SeparationResult:
    """The classification of one frame separation.

    Attributes
    ----------
    separation_cm : int
    reference : float
        The reference ratio at 300 cm before stepping.
    reference_used : float
        The reference at which the side was decided.
    steps : int
        Signed number of reference steps (+ up, - down) of Figure 7.
    labels : ndarray of int8, shape (N,)
        Point labels at ``reference_used``.
    percent : ndarray of float, shape (N,)
        Share (%) of each point's pairs above ``reference_used``.
    region_ratios : dict of str to float
        Eq. 5 per section at ``reference_used``.
    initial_classes : dict of str to str
        Eq. 6 per section at the unstepped reference.
    side : str or None
        "left" or "right", None when no side has free evidence.
    reason : str
    basis : str
        How the side was found: "opposite" (one free, one obstacle region), "stepped" (Figure 7),
        "evidence" (more free points), "ratio" (no flip: lower eq. 5 ratio), "one-sided" (the
        other side has no points), "unseen" (the only side not seen blocked), "" (no side).
    """

    separation_cm: int
    reference: float
    reference_used: float
    steps: int
    labels: np.ndarray
    percent: np.ndarray
    region_ratios: dict
    initial_classes: dict
    side: str | None
    reason: str
    basis: str = ""

    def classes(self) -> dict:
        """Eq. 6 per section at ``reference_used``."""
        return {k: region_class(v) for k, v in self.region_ratios.items()}


class SectionRatios:
    """Within-section pair ratios of one separation, computed once and thresholded many times.

    Each point is paired with every other point of its section as in Figure 5, up to
    ``max_partners`` partners: beyond that a fixed random subset of the section is the partner
    set (the share of pairs above the reference estimated from 150 pairs has a standard error of
    at most 4 percentage points, while the cost no longer grows with the square of the texture).

    The reference stepping of Figure 7 re-thresholds the same ratios up to 40 times. A point is
    an obstacle point when more than ``fraction`` of its n usable pairs exceed the reference,
    i.e. when its m-th largest ratio does (m = floor(fraction * n) + 1): that one value per point
    is computed once, and each step is then a comparison of N numbers.

    ``later_distances``: an optional dict of the later frame's distance matrices per section
    (key: the section code), used for the few rows of the local pairing that are computed densely
    (see ``neighbours``), and where the later frame's neighbour candidates (a k-d tree query) are
    kept for the other separation: the local pairing needs no N x N matrices.
    """

    def __init__(self, earlier, later, sections, *, min_distance: float = MIN_PAIR_DISTANCE_PX,
                 fraction: float = OBSTACLE_FRACTION, max_partners: int = MAX_PARTNERS, seed: int = 0,
                 pairing: str = "section", neighbours: int = NEIGHBOURS, later_distances=None):
        self.earlier = check_points(earlier, "earlier")
        self.later = check_points(later, "later")
        self.sections = np.asarray(sections, np.int8).ravel()
        if len(self.sections) != len(self.earlier) or len(self.later) != len(self.earlier):
            raise ValueError("sections: one section per point is needed, and the same points in both frames")
        check_range(fraction, "fraction", 0.0, 1.0)
        check_range(max_partners, "max_partners", 2, 100000)
        check_choice(pairing, "pairing", PAIRINGS)
        check_range(neighbours, "neighbours", 1, 1000)
        self.fraction = fraction
        self.pairing = pairing
        self.members = {k: np.flatnonzero(self.sections == k) for k in (LEFT, MIDDLE, RIGHT)}
        self.matrices = {}
        n = len(self.earlier)
        self.pivot = np.full(n, np.nan)  # the m-th largest usable ratio of each point
        self.usable = np.zeros(n, np.intp)
        rng = np.random.default_rng(seed)
        for k, idx in self.members.items():
            if pairing == "local":
                # The 15 and 30 cm ratios share the later frame (3): its distances are computed
                # once when the caller passes the same dict to both.
                # The 15 and 30 cm separations share the later frame (3): its neighbour candidates
                # are found once when the caller passes the same dict to both.
                cache = None if later_distances is None else later_distances.setdefault(("candidates", k), {})
                d_b = None if later_distances is None else later_distances.get(k)
                r = _local_ratios(self.earlier[idx], self.later[idx], neighbours, min_distance, d_b, cache)
            else:
                if len(idx) > max_partners:
                    partners = np.sort(rng.choice(len(idx), max_partners, replace=False))
                else:
                    partners = np.arange(len(idx))
                r = _ratios_to(self.earlier[idx], self.later[idx], partners, min_distance)
            self.matrices[k] = r
            if not len(idx):
                continue
            ok = np.isfinite(r)
            count = ok.sum(1)
            desc = -np.sort(np.where(ok, -r, np.inf), axis=1)  # descending, unusable last (-inf)
            m = np.floor(fraction * count + 1e-9).astype(np.intp) + 1
            has = m <= count
            piv = np.full(len(idx), np.nan)
            piv[has] = desc[np.flatnonzero(has), m[has] - 1]
            self.pivot[idx] = piv
            self.usable[idx] = count

    def labels(self, reference: float) -> np.ndarray:
        """Point labels at ``reference`` (fast path of :func:`obstacle_points`)."""
        lab = np.where(self.pivot > reference, OBSTACLE, FREE).astype(np.int8)
        lab[self.usable == 0] = UNKNOWN
        return lab

    def region_ratios(self, labels) -> dict:
        """Eq. 5 of every section for the given labels."""
        return {SECTION_NAMES[k]: region_ratio(labels[idx]) for k, idx in self.members.items()}

    def classify(self, reference: float, fraction: float | None = None):
        """Labels, percentages and eq. 5 ratios of every section at ``reference``."""
        if fraction is not None and fraction != self.fraction:
            raise ValueError(f"fraction: these ratios were prepared for {self.fraction}, not {fraction}")
        labels = self.labels(reference)
        return labels, self.percent(reference), self.region_ratios(labels)

    def percent(self, reference: float) -> np.ndarray:
        """Share (%) of each point's usable pairs above ``reference`` (NaN without pairs)."""
        out = np.full(len(self.earlier), np.nan)
        for k, idx in self.members.items():
            if len(idx):
                r = self.matrices[k]
                ok = np.isfinite(r)
                count = ok.sum(1)
                above = (ok & (np.where(ok, r, 0.0) > reference)).sum(1)
                with np.errstate(invalid="ignore", divide="ignore"):
                    out[idx] = np.where(count > 0, 100.0 * above / count, np.nan)
        return out


def _distance_matrix(points) -> np.ndarray:
    x, y = points[:, 0], points[:, 1]
    return np.hypot(np.subtract.outer(x, x), np.subtract.outer(y, y))


def _local_ratios(earlier, later, k, min_distance, d_b=None, cache=None) -> np.ndarray:
    """Ratios (n, k) of each point to its k nearest neighbours (later frame) at >= min_distance.

    Missing neighbours (sections of fewer than k + 1 points) are NaN; the order of a row's
    ratios is not kept (only their counts and order statistics are used). ``d_b``: the later
    frame's distance matrix when already computed. The neighbours come from a k-d tree, the
    same sets as the dense matrices give (see ``neighbours``); ``cache``: a dict keeping the
    later frame's candidate query (``"query"``) for another earlier frame.
    """
    n = len(earlier)
    out = np.full((n, k), np.nan)
    if n < 2:
        return out
    kk = min(k, n - 1)

    def dense(rows):
        r = np.arange(n) if rows is None else rows
        db = d_b[r] if d_b is not None else np.hypot(np.subtract.outer(later[r, 0], later[:, 0]),
                                                       np.subtract.outer(later[r, 1], later[:, 1]))
        da = np.hypot(np.subtract.outer(earlier[r, 0], earlier[:, 0]), np.subtract.outer(earlier[r, 1], earlier[:, 1]))
        key = np.where(da >= max(min_distance, 1e-9), db, np.inf)
        key[np.arange(len(r)), r] = np.inf
        nearest = np.argpartition(key, kk - 1, axis=1)[:, :kk] if kk < n else np.argsort(key, axis=1)[:, :kk]
        return np.where(np.isfinite(np.take_along_axis(key, nearest, axis=1)), nearest, -1)

    query = None
    if n >= MIN_POINTS_FOR_TREE:
        query = None if cache is None else cache.get("query")
        if query is None:
            query = candidate_query(later)
            if cache is not None:
                cache["query"] = query
    nearest = nearest_far_enough(later, earlier, kk, min_distance, dense, query=query)
    ok = nearest >= 0
    j = np.where(ok, nearest, 0)
    i = np.arange(n)[:, None]
    # The dense matrices' own expressions, elementwise: the same numbers.
    db = np.hypot(later[i, 0] - later[j, 0], later[i, 1] - later[j, 1])
    da = np.hypot(earlier[i, 0] - earlier[j, 0], earlier[i, 1] - earlier[j, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = db / da
    out[:, :kk] = np.where(ok, r, np.nan)
    return out


def _ratios_to(earlier, later, partners, min_distance) -> np.ndarray:
    """Ratios (n, len(partners)) of each point to its partners; NaN for itself and close pairs."""
    ex, ey = earlier[:, 0], earlier[:, 1]
    lx, ly = later[:, 0], later[:, 1]
    d_a = np.hypot(np.subtract.outer(ex, ex[partners]), np.subtract.outer(ey, ey[partners]))
    d_b = np.hypot(np.subtract.outer(lx, lx[partners]), np.subtract.outer(ly, ly[partners]))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = d_b / d_a
    r[d_a < max(min_distance, 1e-9)] = np.nan
    r[partners, np.arange(len(partners))] = np.nan
    return r


def _free_evidence(ratio: float) -> int:
    return {"free": 1, "obstacle": 0, "unknown": -1}[region_class(ratio)]


def choose_side(section_ratios: SectionRatios, reference: float, separation_cm: int, *,
                fraction: float = OBSTACLE_FRACTION, step: float | None = None,
                max_steps: int = MAX_STEPS, tie_break: str = "paper") -> SeparationResult:
    """Decide the freer side of one separation, stepping the reference as in Figure 7.

    Parameters
    ----------
    section_ratios : SectionRatios
    reference : float
        The template's ratio at 300 cm for this separation.
    separation_cm : int
        15 or 30 (the step size follows it, see :data:`STEP_PER_15CM`).
    fraction : float
        The 40% rule.
    step : float, optional
        Reference step; default 0.01 per 15 cm of separation.
    max_steps : int
        Steps tried in each direction before giving up on a flip.
    tie_break : {"paper", "evidence"}
        When both sides are free regions: step the reference down (paper) or first compare the
        number of free points (see :data:`TIE_BREAKS`).

    Returns
    -------
    SeparationResult
    """
    if step is None:
        step = STEP_PER_15CM * separation_cm / 15.0
    if step <= 0:
        raise ValueError(f"step: {step!r} must be positive")

    if fraction != section_ratios.fraction:
        raise ValueError(f"fraction: the section ratios were prepared for {section_ratios.fraction}")

    def at(ref):
        lab = section_ratios.labels(ref)
        return lab, section_ratios.region_ratios(lab)

    lab, rr = at(reference)
    initial = {k: region_class(v) for k, v in rr.items()}

    def result(ref, k, lab, rr, side, reason, basis=""):
        return SeparationResult(separation_cm, reference, ref, k, lab, section_ratios.percent(ref), rr,
                                initial, side, reason, basis if side else "")

    left, right = _free_evidence(rr["left"]), _free_evidence(rr["right"])
    if left == -1 and right == -1:
        return result(reference, 0, lab, rr, None,
                      "no usable point pairs in the left or right section")
    if left != right and left != -1 and right != -1:
        side = "left" if left == 1 else "right"
        other = "right" if side == "left" else "left"
        return result(reference, 0, lab, rr, side,
                      f"{side} section is a free region and {other} an obstacle region "
                      f"at reference {reference:.3f}", "opposite")
    if -1 in (left, right):
        known = "left" if left != -1 else "right"
        if max(left, right) == 1:
            return result(reference, 0, lab, rr, known,
                          f"{known} section is a free region; the other has no usable points", "one-sided")
        # Only one side has evidence, and it says obstacle. Raising the reference until it turns
        # free would send the drone into what it saw; the side without points may be a blank
        # wall or a texture-less obstacle: it is chosen, and the caller lowers the confidence.
        other = "right" if known == "left" else "left"
        return result(reference, 0, lab, rr, other,
                      f"{known} section is an obstacle region and {other} has no usable points: "
                      f"{other} is the only side not seen to be blocked", "unseen")

    both_obstacle = left == 0
    check_choice(tie_break, "tie_break", TIE_BREAKS)
    if not both_obstacle and tie_break == "evidence":
        n_left = int((lab[section_ratios.members[LEFT]] == FREE).sum())
        n_right = int((lab[section_ratios.members[RIGHT]] == FREE).sum())
        if max(n_left, n_right) >= EVIDENCE_FACTOR * max(1, min(n_left, n_right)):
            side = "left" if n_left > n_right else "right"
            return result(reference, 0, lab, rr, side,
                          f"both sections are free regions; {side} has {max(n_left, n_right)} free "
                          f"points against {min(n_left, n_right)}: more evidence of free space", "evidence")
    direction = 1 if both_obstacle else -1
    for k in range(1, max_steps + 1):
        ref = reference + direction * k * step
        if ref <= 1.0:
            break  # below 1 every approaching point is marked: the stepping has no more meaning
        lab2, rr2 = at(ref)
        cl, cr = region_class(rr2["left"]), region_class(rr2["right"])
        target = "free" if both_obstacle else "obstacle"
        flipped = [s for s, c in (("left", cl), ("right", cr)) if c == target]
        if not flipped:
            continue
        if len(flipped) == 1:
            f = flipped[0]
            side = f if both_obstacle else ("right" if f == "left" else "left")
            verb = "becomes free first" if both_obstacle else "stays free longest"
            who = f if both_obstacle else side
            return result(ref, direction * k, lab2, rr2, side,
                          f"both sections were {'obstacle' if both_obstacle else 'free'} regions; "
                          f"{who} {verb} (reference {ref:.3f})", "stepped")
        break  # both flipped at the same step: decided below by the ratios
    side = _lower_ratio_side(rr)
    return result(reference, 0, lab, rr, side,
                  f"both sections are {'obstacle' if both_obstacle else 'free'} regions at every "
                  f"reference tried; {side} has the lower obstacle/free ratio "
                  f"({rr[side]:.2f} against {rr['right' if side == 'left' else 'left']:.2f})", "ratio")


def _lower_ratio_side(rr) -> str:
    l, r = rr["left"], rr["right"]
    return "left" if l <= r else "right"


@dataclasses.dataclass
class Fusion:
    """The fused classification of the two separations (Figure 8).

    Attributes
    ----------
    side : str or None
    labels : ndarray of int8, shape (N,)
    agree : bool
        Both separations chose the same side.
    source : str
        "both", "30cm" or "15cm" (the last when the 30 cm result has no side at all).
    reason : str
    """

    side: str | None
    labels: np.ndarray
    agree: bool
    source: str
    reason: str


def fuse(r15: SeparationResult, r30: SeparationResult) -> Fusion:
    """Fuse the 15 cm and 30 cm results as in Figure 8.

    When both choose the same side the confidence is high and the free points are combined: a
    point is free when either separation found it free (the union extends the free region, as
    Figure 8c shows), an obstacle only when both did. Otherwise the 30 cm result is kept (its
    larger baseline makes its ratios twice as strong against the same pixel noise); only when it
    has no side at all is the 15 cm result used.
    """
    if len(r15.labels) != len(r30.labels):
        raise ValueError("r30: the two results must label the same points")
    if r15.side is not None and r15.side == r30.side:
        lab = np.full(len(r15.labels), UNKNOWN, np.int8)
        obstacle = (r15.labels == OBSTACLE) & (r30.labels == OBSTACLE)
        free = (r15.labels == FREE) | (r30.labels == FREE)
        lab[free] = FREE
        lab[obstacle] = OBSTACLE
        # A point obstacle in one and unknown in the other keeps the evidence it has.
        one = ((r15.labels == OBSTACLE) & (r30.labels == UNKNOWN)) | ((r30.labels == OBSTACLE) & (r15.labels == UNKNOWN))
        lab[one] = OBSTACLE
        return Fusion(r15.side, lab, True, "both",
                      f"15 cm and 30 cm agree on {r15.side}: {r30.reason}")
    if r30.side is not None:
        return Fusion(r30.side, r30.labels.copy(), False, "30cm",
                      f"15 cm ({r15.side or 'none'}) and 30 cm ({r30.side}) disagree; the 30 cm "
                      f"result is kept: {r30.reason}")
    if r15.side is not None:
        return Fusion(r15.side, r15.labels.copy(), False, "15cm",
                      f"30 cm has no side ({r30.reason}); the 15 cm result is used: {r15.reason}")
    return Fusion(None, r30.labels.copy(), False, "30cm", r30.reason)
