"""Free space from the sparse depth: per image column band, the nearest depth and its confidence.

Only what can touch the drone counts. A point is an obstacle of the flight when it is nearer than
the passage depth (``pass_depth_m``: the LIDAR's frontal obstacle plus the length of the
passage beside it) and within ``altitude_m`` of the camera's height; a point farther than the
passage depth is evidence of free space when its line of sight stays within that altitude band
all the way to the passage depth (so the far wall seen above a box says nothing about the box).

Each band is then:

* ``near`` (status 1): two or more obstacle points not drowned in free evidence (see
  :data:`NEAR_SHARE`), or one and hardly any free evidence (one point of a poor-texture box must
  not be outvoted by nothing);
* ``far`` (status 0): not near, and at least :data:`MIN_FREE_POINTS` free-evidence points;
* ``unknown`` (status -1): too few points. Featureless regions are unknown, not free.

Bands are equal slices of the horizontal tangent ``u = (cx - x) / fx`` (positive left) of the
undistorted frame, so each covers the same angle whatever the lens. With ``nominal_tan`` the
``n_bands`` slices cover the nominal field of view and bands of the same width continue beyond it
over what a barrel lens shows (the AR.Drone 2.0's reaches tangent 0.67 to 0.76 against the nominal
0.60), out to the outermost band with free space there; the bands outside it fold into it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..checks import check_range

N_BANDS = 16
ALTITUDE_M = 0.35
MIN_FREE_POINTS = 2
MAX_RELATIVE_SIGMA = 0.25
# A band is near with two obstacle points when they are not drowned in free evidence (at least
# NEAR_SHARE of its free points: two stray points among 26 of the far wall are not a box, while a
# box's edge inside a band brings its share), and always with SURE_NEAR_POINTS of them.
NEAR_SHARE = 0.2
SURE_NEAR_POINTS = 6
# How many depth sigmas nearer than the passage depth an obstacle point must be.
OBSTACLE_SIGMAS = 1.0
NEAR, FAR, UNKNOWN = 1, 0, -1
STATUS_NAMES = {NEAR: "near", FAR: "far", UNKNOWN: "unknown"}


@dataclasses.dataclass
class FreeSpace:
    """The free-space map of frame 3, band by band (index 0 = leftmost).

    Attributes
    ----------
    edges : ndarray, shape (B + 1,)
        Band borders as horizontal tangents (positive left), decreasing from the left edge.
    status : ndarray of int8, shape (B,)
        NEAR, FAR or UNKNOWN.
    nearest_m : ndarray, shape (B,)
        Nearest depth of the band (m): of its obstacle points when near, of its free evidence
        when far (its lower quartile); NaN when unknown.
    confidence : ndarray, shape (B,)
        In [0, 1]: how many points the band's status rests on.
    n_near, n_far : ndarray of int, shape (B,)
        Obstacle points and free-evidence points of each band.
    pass_depth_m : float
        The depth within which a point blocks the flight.
    """

    edges: np.ndarray
    status: np.ndarray
    nearest_m: np.ndarray
    confidence: np.ndarray
    n_near: np.ndarray
    n_far: np.ndarray
    pass_depth_m: float

    def as_dict(self) -> dict:
        return {"edges_tan": self.edges.tolist(), "status": [STATUS_NAMES[int(s)] for s in self.status],
                "nearest_m": self.nearest_m.tolist(), "confidence": self.confidence.tolist(),
                "near_points": self.n_near.tolist(), "free_points": self.n_far.tolist(),
                "pass_depth_m": self.pass_depth_m}


def point_roles(tangents, depth_m, *, pass_depth_m: float, altitude_m: float = ALTITUDE_M, depth_sigma_m=None,
                expanding=None):
    """Which points block the flight and which show free space.

    Parameters
    ----------
    tangents : ndarray, shape (N, 2)
        Horizontal (positive left) and vertical (positive up) tangents of each point.
    depth_m : ndarray, shape (N,)
        Depth at frame 3 (m); NaN for rejected points (neither role).
    pass_depth_m, altitude_m : float
    depth_sigma_m : ndarray, shape (N,), optional
        Depth uncertainty: a point whose depth is this uncertain (sigma over
        :data:`MAX_RELATIVE_SIGMA` of the depth: a corner where a near edge crosses a far
        surface moves with neither) takes neither role.

    expanding : ndarray of bool, shape (N,), optional
        Points whose expansion is measurably positive (inverse depth beyond 2 sigma). Only those
        are free evidence: a point that does not move at all is as likely fixed to the image
        (vignetting, compression blocks, dirt on the lens, a silhouette corner) as far away.

    Returns
    -------
    obstacle, free : ndarray of bool, shape (N,)
    """
    t = np.asarray(tangents, float).reshape(-1, 2)
    z = np.asarray(depth_m, float)
    ok = np.isfinite(z)
    zz = np.where(ok, z, 0.0)
    if depth_sigma_m is not None:
        sz = np.asarray(depth_sigma_m, float)
        ok &= ~(np.where(np.isfinite(sz), sz, np.inf) > MAX_RELATIVE_SIGMA * np.maximum(zz, 1e-9)) | (zz >= pass_depth_m)
    obstacle = ok & (zz < pass_depth_m) & (np.abs(t[:, 1]) * zz <= altitude_m)
    if depth_sigma_m is not None:
        # An obstacle must be nearer than the passage depth by more than its own uncertainty: a
        # far wall's point misjudged at 2.1 +- 0.25 m against a 2.2 m passage depth is no
        # evidence that the side is blocked (it made a free side "near" and the drone hover).
        obstacle &= zz + OBSTACLE_SIGMAS * np.where(np.isfinite(sz), sz, np.inf) < pass_depth_m
    free = ok & (zz >= pass_depth_m) & (np.abs(t[:, 1]) * pass_depth_m <= altitude_m)
    if expanding is not None:
        free &= np.asarray(expanding, bool)
    return obstacle, free


def free_space_bands(tangents, depth_m, *, left_tan: float, right_tan: float, pass_depth_m: float,
                     altitude_m: float = ALTITUDE_M, n_bands: int = N_BANDS,
                     min_free_points: int = MIN_FREE_POINTS, depth_sigma_m=None, expanding=None,
                     nominal_tan: float | None = None) -> FreeSpace:
    """The band map of :class:`FreeSpace`.

    Parameters
    ----------
    tangents : ndarray, shape (N, 2)
        Tangents of the points (see :func:`point_roles`).
    depth_m : ndarray, shape (N,)
    left_tan, right_tan : float
        Horizontal tangents of the left and right frame edges (left_tan > right_tan).
    pass_depth_m, altitude_m : float
    n_bands, min_free_points : int
    depth_sigma_m, expanding : ndarray, shape (N,), optional
        See :func:`point_roles`.
    nominal_tan : float, optional
        Half the nominal field of view as a tangent: the ``n_bands`` bands span
        ``[-nominal_tan, nominal_tan]`` (within the frame) and bands of their width continue
        beyond it towards the frame's edges, out to the outermost one that is far (free space);
        the points beyond that band are counted in it. By default the ``n_bands`` bands span
        the frame. The map's view is ``edges[0]`` to ``edges[-1]``.
    """
    check_range(n_bands, "n_bands", 1, 512)
    check_range(pass_depth_m, "pass_depth_m", 0.1, 100.0)
    if not left_tan > right_tan:
        raise ValueError(f"left_tan: {left_tan!r} must exceed right_tan {right_tan!r}")
    t = np.asarray(tangents, float).reshape(-1, 2)
    z = np.asarray(depth_m, float)
    obstacle, free = point_roles(t, z, pass_depth_m=pass_depth_m, altitude_m=altitude_m, depth_sigma_m=depth_sigma_m,
                                 expanding=expanding)
    core_l, core_r = left_tan, right_tan
    if nominal_tan is not None:
        check_range(nominal_tan, "nominal_tan", 1e-3, 100.0)
        core_l, core_r = min(left_tan, nominal_tan), max(right_tan, -nominal_tan)
    width = (core_l - core_r) / n_bands
    # Column of each point in bands of the core's width, counted from the core's left edge
    # (negative beyond it on the left, n_bands or more beyond it on the right).
    col = np.floor((core_l - t[:, 0]) / width).astype(int) if len(t) else np.zeros(0, int)
    near_at, far_at = col[obstacle], col[free]

    def status_of(nn: int, nf: int) -> int:
        if (nn >= 2 and nn >= NEAR_SHARE * nf) or nn >= SURE_NEAR_POINTS or (nn == 1 and nf < 2 * min_free_points):
            return NEAR
        return FAR if nf >= min_free_points else UNKNOWN

    # Bands beyond the core on each side, as many as fit (a remainder under half a band widens the
    # outermost one), each outermost band holding every point beyond it. The lens's margin is
    # compressed, vignetted and blurred: the outer bands are kept only out to the outermost one
    # that shows free space; the others fold into the band inside them (all of them: the core's
    # edge band, the map of the nominal view).
    k_all_l = int(np.floor((left_tan - core_l) / width + 0.5))
    k_all_r = int(np.floor((core_r - right_tan) / width + 0.5))
    k_l, k_r = k_all_l, k_all_r
    while k_l > 0 and status_of(int((near_at <= -k_l).sum()), int((far_at <= -k_l).sum())) != FAR:
        k_l -= 1
    while k_r > 0 and status_of(int((near_at >= n_bands - 1 + k_r).sum()),
                                int((far_at >= n_bands - 1 + k_r).sum())) != FAR:
        k_r -= 1
    edges = np.concatenate([core_l + width * np.arange(k_l, 0, -1), np.linspace(core_l, core_r, n_bands + 1),
                            core_r - width * np.arange(1, k_r + 1)])
    if k_l and k_l == k_all_l:
        edges[0] = left_tan          # the outermost band ends at the frame's edge
    if k_r and k_r == k_all_r:
        edges[-1] = right_tan
    n_bands += k_l + k_r
    band = np.clip(col + k_l, 0, n_bands - 1)
    status = np.full(n_bands, UNKNOWN, np.int8)
    nearest = np.full(n_bands, np.nan)
    conf = np.zeros(n_bands)
    n_near = np.bincount(band[obstacle], minlength=n_bands)
    n_far = np.bincount(band[free], minlength=n_bands)
    for b in range(n_bands):
        nn, nf = int(n_near[b]), int(n_far[b])
        status[b] = status_of(nn, nf)
        if status[b] == NEAR:
            nearest[b] = float(np.percentile(z[obstacle & (band == b)], 25))
            conf[b] = min(1.0, nn / 3.0)
        elif status[b] == FAR:
            nearest[b] = float(np.percentile(z[free & (band == b)], 25))
            conf[b] = min(1.0, nf / 6.0)
    return FreeSpace(edges, status, nearest, conf, n_near, n_far, float(pass_depth_m))
