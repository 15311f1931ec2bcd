"""The safe path from the free-space map: the sidestep the drone fits through, and which side.

In the horizontal plane of the flight (lateral position y, positive LEFT, and depth z, metres,
camera at the origin) every band of the map that is not free puts an obstacle in the way:

* a near band at depth R occupies the lateral interval ``[u_lo R, u_hi R]``;
* an unknown band joined to the LIDAR's beam (a texture-less frontal obstacle, or the plain
  part of a textured one) is taken to be the frontal obstacle, at the LIDAR's reading; the run
  from the beam ends at the first band with clear free evidence (:data:`FRONTAL_STOP_POINTS`);
* any other unknown band is unknown at every depth from :data:`MIN_RANGE_M` to the passage
  depth: whatever corridor its lines of sight cross there is not known to be free (evidence of
  occlusion: a featureless area where the background should show);
* the LIDAR's beam itself: something is at its reading straight ahead;
* a near band at the edge of the map (the leftmost or rightmost) blocks everything beyond it as
  well: the obstacle in it is not known to end where the view does.

A corridor ``[y - w/2, y + w/2]`` (w = the drone's width plus a margin each side) is free when it
crosses none of these, the drone's width lies within the field of view at the passage depth, and
at least one far band shows free space through the corridor there. Each side's sidestep is the smallest |y| that is free;
its clearance is the nearest depth seen inside its corridor. The side with the larger clearance
wins when the difference is beyond the depth noise; otherwise the shorter sidestep; ``none``
(hover) when no side is free. Every rule is the mirror image of itself, so a scene flipped left
to right gets the mirrored decision (only an exact tie goes left).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .freespace import FAR, NEAR, UNKNOWN, FreeSpace

DRONE_WIDTH_M = 0.52      # AR.Drone 2.0 with the indoor hull
SIDE_MARGIN_M = 0.12      # each side of the hull: depth noise and the drone's drift
MIN_RANGE_M = 0.5         # nearer than this the camera sees too little to judge
BEAM_HALF_WIDTH_M = 0.02  # LIDAR-Lite v3: 8 mrad divergence, a few cm at 1-2 m
MAX_SIDESTEP_M = 3.0
STEP_M = 0.01
# Two clearances differ when their inverse depths differ by more than this (1/m): 2.4 m against
# 5 m is 0.22; 5 m against 6 m is 0.03, within the noise of far points.
CLEARANCE_MARGIN = 0.08
SIDESTEP_MARGIN_M = 0.05
# The frontal obstacle's extent: the bands from the LIDAR's beam outwards up to the first one
# with at least this many free-evidence points (one or two far points between featureless bands
# are the far wall glimpsed at the box's silhouette, not a gap).
FRONTAL_STOP_POINTS = 3
CLEAR_M = 20.0  # clearance of a corridor in which nothing is seen
# Lateral extent (m) of a near band at the edge of the map beyond the view: farther than any sidestep.
BEYOND_VIEW_M = 100.0
# Confidence that the chosen corridor is free: CONFIDENCE_FLOOR with the least evidence (one far
# band with MIN_FREE_POINTS), 1.0 with FULL_EVIDENCE_POINTS free-evidence points through it.
CONFIDENCE_FLOOR = 0.4
FULL_EVIDENCE_POINTS = 12
# A side is known to be blocked (the fused rule's veto) only by near bands of at least this many
# obstacle points. One point still makes its band near (no corridor through it), but alone it is
# as likely the frontal obstacle's silhouette with a depth error (degraded frames: p90 74 %) as a
# side obstacle: the side is then unknown, not blocked.
BLOCKING_NEAR_POINTS = 2


@dataclasses.dataclass
class SidePath:
    """One side's best corridor."""

    side: str
    free: bool
    offset_m: float | None      # lateral offset, positive left
    clearance_m: float | None
    evidence: int               # free-evidence points of the far bands the corridor crosses
    reason: str
    # Every corridor of this side within view crosses a near band resting on at least
    # BLOCKING_NEAR_POINTS obstacle points (depth evidence, not merely unknown, nor one point's
    # depth error): the side is known to be blocked.
    blocked: bool = False


@dataclasses.dataclass
class SafePath:
    side: str                    # "left", "right" or "none"
    offset_m: float | None
    bearing_deg: float | None
    target_tan: float | None     # horizontal tangent of the corridor centre at the passage depth
    confidence: float
    reason: str
    sides: dict
    obstacles: list              # [[y_lo, y_hi, depth or None, kind], ...]

    def as_dict(self) -> dict:
        return {"side": self.side, "lateral_offset_m": self.offset_m, "bearing_deg": self.bearing_deg,
                "confidence": self.confidence, "reason": self.reason,
                "sides": {k: dataclasses.asdict(v) for k, v in self.sides.items()},
                "obstacles": self.obstacles}


def frontal_bands(space: FreeSpace) -> set:
    """The bands of the frontal obstacle: from the LIDAR's beam outwards up to the first band with
    clear free evidence (:data:`FRONTAL_STOP_POINTS`)."""
    edges, status = space.edges, space.status
    n = len(status)
    centre = [b for b in range(n) if edges[b] >= 0.0 >= edges[b + 1]]
    frontal = set()
    for start in centre:
        for step in (-1, 1):
            b = start
            while 0 <= b < n and not (status[b] == FAR and space.n_far[b] >= FRONTAL_STOP_POINTS):
                frontal.add(b)
                b += step
    return frontal


def frontal_extent(space: FreeSpace, tangents, depth_m, obstacle) -> dict:
    """How far the frontal obstacle's points reach to each side (m, lateral, both positive).

    The band map places the obstacle's edges on band borders (a 0.075 tangent step, 9 cm at
    1.2 m), so a drone a few centimetres off the box's centre sees the same sidesteps on both
    sides; the points themselves measure the offset. Used only to break ties between two free
    sides (``fused``), never to clear a corridor.

    Parameters
    ----------
    space : FreeSpace
    tangents : ndarray, shape (N, 2)
    depth_m : ndarray, shape (N,)
    obstacle : ndarray of bool, shape (N,)
        The obstacle points (``freespace.point_roles``).

    Returns
    -------
    dict
        ``{"left": m or None, "right": m or None}``: None without obstacle points on that side.
    """
    t = np.asarray(tangents, float).reshape(-1, 2)
    z = np.asarray(depth_m, float)
    frontal = sorted(frontal_bands(space))
    out = {"left": None, "right": None}
    if not frontal or not len(t):
        return out
    u_hi, u_lo = space.edges[min(frontal)], space.edges[max(frontal) + 1]
    on = np.asarray(obstacle, bool) & (t[:, 0] <= u_hi) & (t[:, 0] >= u_lo) & np.isfinite(z)
    y = t[on, 0] * z[on]
    if (y > 0).any():
        out["left"] = float(y.max())
    if (y < 0).any():
        out["right"] = float(-y.min())
    return out


def blocking_intervals(space: FreeSpace, lidar_m: float) -> list:
    """The lateral intervals (m, positive left) the flight cannot cross, with their kind and depth."""
    edges, status = space.edges, space.status
    n = len(status)
    frontal = frontal_bands(space)
    out = [[-BEAM_HALF_WIDTH_M, BEAM_HALF_WIDTH_M, float(lidar_m), "lidar"]]
    d = space.pass_depth_m
    for b in range(n):
        u_hi, u_lo = float(edges[b]), float(edges[b + 1])
        if status[b] == NEAR:
            r = float(space.nearest_m[b])
            # The map's outermost bands end at the edge of the view, not the obstacle in them: a
            # near band there blocks everything beyond it at its depth too (multi-narrow-gap: a
            # corridor slid past the barrier's last near band, into what the frame does not show).
            lo = -BEYOND_VIEW_M if b == n - 1 else u_lo * r
            hi = BEYOND_VIEW_M if b == 0 else u_hi * r
            out.append([lo, hi, r, "near"])
        elif status[b] == UNKNOWN:
            if b in frontal:
                out.append([u_lo * lidar_m, u_hi * lidar_m, float(lidar_m), "frontal-unknown"])
            else:
                lo = min(u_lo * MIN_RANGE_M, u_lo * d)
                hi = max(u_hi * MIN_RANGE_M, u_hi * d)
                out.append([lo, hi, None, "unknown"])
    return out


def choose_path(space: FreeSpace, *, lidar_m: float, left_tan: float, right_tan: float,
                drone_width_m: float = DRONE_WIDTH_M, margin_m: float = SIDE_MARGIN_M) -> SafePath:
    """Pick the side and the lateral offset from the free-space map (see the module docstring).

    Parameters
    ----------
    space : FreeSpace
    lidar_m : float
        LIDAR reading at frame 3 (m).
    left_tan, right_tan : float
        Horizontal tangents (positive left) of the frame's left and right edges.
    drone_width_m, margin_m : float
        The drone's width and the clearance wanted each side of it (m).

    Returns
    -------
    SafePath
    """
    half = drone_width_m / 2.0 + margin_m
    d = space.pass_depth_m
    intervals = blocking_intervals(space, lidar_m)
    # The obstacle points behind each interval (the LIDAR's and the unknown bands' count as many).
    interval_points = [BLOCKING_NEAR_POINTS] + [int(space.n_near[b]) for b in range(len(space.status))
                                                 if space.status[b] == NEAR or space.status[b] == UNKNOWN]
    iv = np.array([[a, b] for a, b, _, _ in intervals], float).reshape(-1, 2)
    k = int(round(MAX_SIDESTEP_M / STEP_M))
    magnitudes = STEP_M / 2.0 + STEP_M * np.arange(k)
    edges, status = space.edges, space.status
    sides = {}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        y = sign * magnitudes
        lo, hi = y - half, y + half
        crossed = ((lo[:, None] < iv[None, :, 1]) & (hi[:, None] > iv[None, :, 0])).any(1) if len(iv) else \
            np.zeros(len(y), bool)
        # The drone's own width must be in view at the passage depth (the margins may reach past
        # the frame's edge: at 1.2 m from a 0.8 m box the frame shows only 0.3 m beside it).
        in_view = (y + drone_width_m / 2.0 <= left_tan * d) & (y - drone_width_m / 2.0 >= right_tan * d)
        # Free evidence at the passage depth: far bands whose tangent range meets the corridor's.
        u_lo, u_hi = lo / d, hi / d
        far = status == FAR
        meets = (u_lo[:, None] < edges[None, :-1]) & (u_hi[:, None] > edges[None, 1:]) & far[None, :]
        evidence = (meets * space.n_far[None, :]).sum(1)
        ok = ~crossed & in_view & (evidence > 0)
        near_iv = np.array([[a, b] for (a, b, _, kind), nb in zip(intervals, interval_points)
                            if kind == "near" and nb >= BLOCKING_NEAR_POINTS], float).reshape(-1, 2)
        by_near = ((lo[:, None] < near_iv[None, :, 1]) & (hi[:, None] > near_iv[None, :, 0])).any(1) \
            if len(near_iv) else np.zeros(len(y), bool)
        blocked = bool(in_view.any() and by_near[in_view].all())
        if not ok.any():
            why = ("no corridor within the field of view" if not in_view.any() else
                   "every corridor crosses an obstacle or an area without features" if (~crossed & in_view).sum() == 0
                   else "no free space is seen through the corridors that do not cross an obstacle")
            sides[side] = SidePath(side, False, None, None, 0, why, blocked)
            continue
        i = int(np.argmax(ok))
        offset = float(y[i])
        seen = [r for a, b, r, kind in intervals if r is not None and kind != "lidar" and a < hi[i] and b > lo[i]]
        for bnd in np.flatnonzero(meets[i]):
            seen.append(float(space.nearest_m[bnd]))
        clearance = min(seen) if seen else CLEAR_M
        sides[side] = SidePath(side, True, offset, float(clearance), int(evidence[i]),
                               f"a {2 * half:.2f} m corridor at {abs(offset):.2f} m to the {side} is free, "
                               f"clearance {clearance:.1f} m")
    left, right = sides["left"], sides["right"]
    obstacles = [[round(a, 3), round(b, 3), None if r is None else round(r, 3), kind] for a, b, r, kind in intervals]
    if not left.free and not right.free:
        return SafePath("none", None, None, None, 0.0,
                        f"no side is known to be free (left: {left.reason}; right: {right.reason}): hover",
                        sides, obstacles)
    if left.free != right.free:
        chosen = left if left.free else right
        other = right if left.free else left
        basis = f"the {other.side} is not free ({other.reason})"
    else:
        diff = 1.0 / left.clearance_m - 1.0 / right.clearance_m
        step_diff = abs(left.offset_m) - abs(right.offset_m)
        if abs(diff) > CLEARANCE_MARGIN:
            chosen = left if diff < 0 else right
            basis = (f"both sides are free; the {chosen.side} has the larger clearance "
                     f"({left.clearance_m:.1f} m left, {right.clearance_m:.1f} m right)")
        elif abs(step_diff) > SIDESTEP_MARGIN_M:
            chosen = left if step_diff < 0 else right
            basis = (f"both sides are free with similar clearance; the {chosen.side} needs the shorter sidestep "
                     f"({abs(left.offset_m):.2f} m left, {abs(right.offset_m):.2f} m right)")
        else:
            chosen = left if (left.clearance_m, -abs(left.offset_m)) >= (right.clearance_m, -abs(right.offset_m)) \
                else right
            basis = "both sides are free and alike"
    # The confidence is that the chosen corridor is free: how much free space is seen through it.
    conf = CONFIDENCE_FLOOR + (1.0 - CONFIDENCE_FLOOR) * min(1.0, chosen.evidence / FULL_EVIDENCE_POINTS)
    u_t = chosen.offset_m / d
    return SafePath(chosen.side, chosen.offset_m, math.degrees(math.atan(u_t)), u_t, float(min(1.0, conf)),
                    f"{basis}; {chosen.reason}", sides, obstacles)
