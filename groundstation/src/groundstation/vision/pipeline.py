"""The paper's method end to end, frame by frame: :class:`Analyzer` and :func:`analyze`.

Frames 1 and 2 are processed as they arrive (keypoints, then the verified 1->2 matches), so
after frame 3 only its keypoints, the 2->3 link and the (cheap) classification remain.
"""

from __future__ import annotations

import time

import numpy as np

from ..checks import check_choice, check_range
from ..errors import VisionError
from . import baseline as _baseline
from ._checks import as_gray
from ._threads import single_threaded
from .camera import CameraModel, get_camera, load_camera
from .symmetric import combine, mirror_camera, mirror_decision
from .decision import HFOV_DEG, Decision, bearing_deg
from .depth import estimate_depths
from .freespace import free_space_bands, point_roles
from .fused import choose_probe_side, fuse_decisions
from .safepath import BLOCKING_NEAR_POINTS, DRONE_WIDTH_M, FRONTAL_STOP_POINTS, choose_path, frontal_extent
from .features import detect_features, resolve_detector
from .tracking import (apply_motion, bucket, corners, fit_motion, follow, follow_steadily, match_gain,
                       trackability)
from .matching import MIN_SCALE_RATIO, RATIO, chain, geometric_inliers, match_link, scale_consistent
from .path import N_CLUSTERS, RANDOM_STATE, apply_hull_rule, densest_cluster
from .regions import (FREE, LEFT, MIDDLE, MIDDLE_FRACTION, OBSTACLE, OBSTACLE_FRACTION, PAIRINGS, RIGHT,
                      SECTION_NAMES, TIE_BREAKS, SectionRatios, assign_sections, choose_side, fuse)
from .template import REFERENCE_DISTANCE_CM, get_template

METHODS = ("fused", "free-space", "paper", "baseline")
NOMINAL_LIDAR_CM = (150.0, 135.0, 120.0)
# The passage beside the frontal obstacle runs to this far past its front face (m): the box's
# depth is unknown; the catalogue's boxes are 0.5 m deep and its lanes end 0.5 m past them.
PASS_LENGTH_M = 1.0
# Free evidence needs an expansion this many sigmas above none (freespace.point_roles).
EXPANSION_SIGMAS = 1.0
# tan(31 deg): half the AR.Drone 2.0's nominal 62 degree horizontal field of view: the free-space
# map's 16 bands span it, and bands as wide continue to the edges of what a barrel lens sees.
MAX_BAND_TAN = 0.601
BASIS_SCORE = {"opposite": 0.3, "stepped": 0.2, "evidence": 0.2, "one-sided": 0.15, "ratio": 0.05, "unseen": 0.0}
MIN_TRACKS = 6
# Below this many tracks the confidence is scaled down proportionally: the region ratios of a
# section rest on a handful of points.
FULL_EVIDENCE_TRACKS = 60
# Sanity check of the motion: 30 cm closer, even a wall 10 m away expands by 1.03. A median 30 cm
# distance ratio below this means the frames do not show the forward approach the LIDAR measured
# (the same frame delivered three times, a sideways drift, frames out of order): no decision.
MIN_EXPANSION = 1.005
_warm = False


def _warm_up():
    # The first KMeans fit of a process costs ~20 ms (thread pool start-up); pay it while waiting
    # for frame 2, not after frame 3.
    global _warm
    if not _warm:
        single_threaded()
        densest_cluster(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [5.0, 5.0], [6.0, 5.0], [9.0, 9.0]]))
        _warm = True


_POOL = []


def _mirror_pool():
    """The threads that run the mirror image's analysis of symmetric analysers (created once)."""
    if not _POOL:
        from concurrent.futures import ThreadPoolExecutor

        # One thread: each analyser's mirror work runs in the order it was submitted.
        _POOL.append(ThreadPoolExecutor(max_workers=1, thread_name_prefix="vision-mirror"))
    return _POOL[0]


class Analyzer:
    """Incremental analysis of the three frames captured at 150, 135 and 120 cm.

    Parameters
    ----------
    detector : {"sift", "surf", "orb", "akaze"}
        Keypoint detector; "surf" falls back to SIFT (with a note) when this OpenCV lacks it.
    method : {"fused", "free-space", "paper", "baseline"}
        "fused" (default): the paper's side vetoed by the free-space evidence (see ``fused``);
        "free-space": metric depth, free space and the corridor the drone fits through; "paper":
        the first paper's region classification; "baseline": the second paper's Algorithm 1.
    template : {"geometric", "table3"} or Template
        Reference distance-ratio template.
    reference_distance_cm : float
        Distance (cm) of the template's reference ratio (300 in the paper).
    hfov_deg : float
        Horizontal field of view of the camera (degrees).
    fraction : float
        The 40% rule of Figure 5.
    middle_fraction : float
        Width of the middle section (fraction of the frame).
    n_clusters, random_state : int
        K-means settings of the path stage.
    min_scale_ratio : float
        Scale-change cue threshold (1.0 is the paper's strict rule).
    ratio : float
        Lowe's ratio test threshold.
    pairing : {"local", "section"}
        Pairs of the 40% rule: each point with its nearest neighbours of the section (default),
        or with every point of the section as the paper does (see ``regions.PAIRINGS``).
    tie_break : {"evidence", "paper"}
        When both sides are free: compare the free points first (default), or only step the
        reference down as the paper does (see ``regions.TIE_BREAKS``).
    motion_prior : bool
        Search matches around the position predicted by the fitted frame-to-frame motion
        (default), or in a plain window of 20% of the frame width (see ``matching``).
    camera : None, "pinhole", "ardrone2", CameraModel or path
        The camera model keypoints are undistorted with (free-space method); None: an ideal
        pinhole of ``hfov_deg``.
    pass_length_m : float
        How far past the frontal obstacle's face the passage must be free (m).
    drone_width_m : float
        The drone's width (m; 0.52 with the indoor hull).
    symmetric : bool, optional
        Analyse the mirror image of the frames too and combine the two analyses so that mirrored
        frames give exactly the mirrored decision (see ``symmetric``); default True for the fused
        method, False otherwise (the faithful methods stay as published).

    Examples
    --------
    >>> a = Analyzer()                 # doctest: +SKIP
    >>> a.add(frame1, 1); a.add(frame2, 2); a.add(frame3, 3)
    >>> a.decide().side
    'left'
    """

    def __init__(self, *, detector: str = "sift", method: str = "fused", template="geometric",
                 reference_distance_cm: float = REFERENCE_DISTANCE_CM, hfov_deg: float = HFOV_DEG,
                 fraction: float = OBSTACLE_FRACTION, middle_fraction: float = MIDDLE_FRACTION,
                 n_clusters: int = N_CLUSTERS, random_state: int = RANDOM_STATE,
                 min_scale_ratio: float = MIN_SCALE_RATIO, ratio: float = RATIO,
                 pairing: str = "local", tie_break: str = "evidence", motion_prior: bool = True,
                 camera=None, pass_length_m: float = PASS_LENGTH_M, drone_width_m: float = DRONE_WIDTH_M,
                 symmetric: bool | None = None):
        options = {k: v for k, v in locals().items() if k not in ("self", "method", "symmetric")}
        self.method = check_choice(method, "method", METHODS)
        if symmetric is None:
            symmetric = self.method == "fused"
        self.symmetric = check_choice(symmetric, "symmetric", (True, False))
        if self.symmetric and self.method == "baseline":
            raise ValueError("symmetric: the baseline method has no mirrored analysis; use symmetric=False")
        self.detector, note = resolve_detector(detector)
        self.requested_detector = detector
        self.template = get_template(template)
        self.reference_distance_cm = check_range(reference_distance_cm, "reference_distance_cm", 50, 2000)
        self.hfov_deg = check_range(hfov_deg, "hfov_deg", 1.0, 179.0)
        self.fraction = check_range(fraction, "fraction", 0.0, 1.0)
        self.middle_fraction = check_range(middle_fraction, "middle_fraction", 0.0, 0.9)
        self.n_clusters = check_range(int(n_clusters), "n_clusters", 1, 20)
        self.random_state = int(random_state)
        self.min_scale_ratio = check_range(min_scale_ratio, "min_scale_ratio", 0.0, 2.0)
        self.ratio = check_range(ratio, "ratio", 0.05, 1.0)
        self.pairing = check_choice(pairing, "pairing", PAIRINGS)
        self.tie_break = check_choice(tie_break, "tie_break", TIE_BREAKS)
        self.motion_prior = check_choice(motion_prior, "motion_prior", (True, False))
        # A camera file is read (and a bad one refused) now, not after frame 3.
        self.camera = camera if camera in (None, "pinhole", "ardrone2") else get_camera(camera, 640, 360)
        if camera not in (None, "pinhole", "ardrone2") and not isinstance(camera, CameraModel):
            self.camera = load_camera(camera)
        self.pass_length_m = check_range(pass_length_m, "pass_length_m", 0.0, 10.0)
        self.drone_width_m = check_range(drone_width_m, "drone_width_m", 0.05, 5.0)
        self._notes = [note] if note else []
        # The same analysis of the mirrored frames (``symmetric``): its camera is the mirror image
        # of this one, set once the frame size is known.
        self._mirror = Analyzer(method=self.method, symmetric=False, **options) if self.symmetric else None
        self.reset()

    @staticmethod
    def warm_up() -> None:
        """Pay the process's one-time start-up costs (the BLAS/OpenMP runtime, the first K-means:
        seconds on a loaded machine) now, before a flight, rather than on frame 1 of an approach."""
        _warm_up()

    def reset(self) -> None:
        """Forget the frames of the previous approach."""
        self._reset_own()
        for pending in getattr(self, "_pending", ()):
            pending.exception()     # let the mirror's work in flight finish before its state is dropped
        self._pending = []
        if getattr(self, "_mirror", None) is not None:
            self._mirror.reset()

    def _reset_own(self) -> None:
        self._features = {}
        self._gray = {}
        self._shape = None
        self._link12 = None
        self._timings = {}
        self._lidar_cm = list(NOMINAL_LIDAR_CM)
        self._next = 1
        self._flow_tracks = None
        # The last symmetric decision's two analyses (the frames', the mirror's mirrored back).
        self.views = None

    # -- incremental part ------------------------------------------------------------------
    def add(self, frame, index: int, lidar_cm: float | None = None) -> None:
        """Process frame ``index`` (1, 2 or 3) as soon as it is captured.

        Frames must come in order; adding frame 1 again starts a new approach.

        Parameters
        ----------
        frame : ndarray, shape (H, W) or (H, W, 3)
            Grey or BGR image; the three frames must have the same size.
        index : {1, 2, 3}
        lidar_cm : float, optional
            The LIDAR's reading when the frame was captured (cm); default the nominal 150, 135
            or 120. The free-space method takes its steps from these and anchors the depth on
            the last one.

        Raises
        ------
        ValueError
            For a bad frame or an index out of order.
        VisionError
            When the frame size differs from frame 1.
        """
        if self._mirror is None:
            self._add_one(frame, index, lidar_cm)
            return
        gray = as_gray(frame, f"frame{index}")
        # Bad input is refused here, synchronously; the mirror image's analysis of the same frame
        # then runs behind, in order, on the mirror thread (OpenCV and NumPy release the GIL), so
        # the frame after this one is not kept waiting; decide() waits for it.
        self._add_one(gray, index, lidar_cm)
        camera = None
        if index == 1:
            self._pending = []      # a new approach: the mirror resets itself when it gets to frame 1
            h, w = gray.shape
            camera = mirror_camera(get_camera(self.camera, w, h, self.hfov_deg))
        self._pending.append(_mirror_pool().submit(self._mirror_add, np.ascontiguousarray(gray[:, ::-1]), index,
                                                   lidar_cm, camera))

    def join(self) -> None:
        """Wait until the mirror image's analysis has caught up with the frames added so far (a
        symmetric analyser; at once otherwise). In flight frame 3 comes ~0.5 s after frame 2, long
        after; a benchmark timing frame 3 alone calls this first. Errors are left to decide()."""
        for pending in getattr(self, "_pending", ()):
            pending.exception()

    def _mirror_add(self, flipped, index, lidar_cm, camera):
        if camera is not None:
            self._mirror.camera = camera
        self._mirror._add_one(flipped, index, lidar_cm)

    def _add_one(self, frame, index: int, lidar_cm: float | None) -> None:
        check_choice(index, "index", (1, 2, 3))
        if lidar_cm is not None:
            check_range(lidar_cm, "lidar_cm", 10.0, 4000.0)
        if index == 1:
            self._reset_own()   # the mirror analyser resets itself, in its own thread
        elif index != self._next:
            raise ValueError(f"index: frame {self._next} is expected next, got frame {index}")
        if lidar_cm is not None:
            if index > 1 and not lidar_cm < self._lidar_cm[index - 2]:
                raise ValueError(f"lidar_cm: {lidar_cm:g} cm at frame {index} is not nearer than "
                                 f"{self._lidar_cm[index - 2]:g} cm at frame {index - 1}")
            self._lidar_cm[index - 1] = float(lidar_cm)
        t0 = time.perf_counter()
        gray = as_gray(frame, f"frame{index}")
        if index == 1:
            self._shape = gray.shape
        elif gray.shape != self._shape:
            raise VisionError(f"frame{index} is {gray.shape[1]}x{gray.shape[0]} but frame1 is "
                              f"{self._shape[1]}x{self._shape[0]}: the three frames must have the same size")
        if self.method == "baseline":
            gray = _baseline.preprocess(gray)
        if self.method in ("free-space", "fused"):
            # Frame 3 is followed by optical flow, not detected again (see ``tracking``); the
            # fused method's two branches share these tracks.
            self._gray[index] = gray
            if index < 3:
                self._features[index] = detect_features(gray, self.detector, sensitive=True)
        else:
            self._features[index] = detect_features(gray, self.detector)
        t1 = time.perf_counter()
        self._timings[f"features{index}"] = 1e3 * (t1 - t0)
        if index == 1:
            _warm_up()
        if index == 2 and self.method != "baseline":
            with single_threaded():
                i1, i2, stats = match_link(self._features[1], self._features[2], ratio=self.ratio,
                                           min_scale_ratio=self.min_scale_ratio, seed=self.random_state,
                                           motion_prior=self.motion_prior)
            self._link12 = (i1, i2, stats)
            if self.method in ("free-space", "fused"):
                self._pairs12 = self._corner_pairs(i1, i2)
            self._timings["match12"] = 1e3 * (time.perf_counter() - t1)
        self._next = index + 1

    def decide(self, *, offset_from_line_m: float | None = None) -> Decision:
        """The decision, once frame 3 has been added.

        Parameters
        ----------
        offset_from_line_m : float, optional
            The drone's lateral offset from its flight line (m, positive LEFT), from the
            mission's odometry; a symmetric analyser breaks a near-tie between the frames' and
            the mirror's sides with it (see ``symmetric.combine``). Ignored otherwise.

        Returns
        -------
        Decision
            side "none" with the reason when the frames do not allow a decision.
        """
        if self._next != 4:
            raise ValueError(f"index: frame {self._next} has not been added yet; decide() needs all three")
        if self._mirror is not None:
            t0 = time.perf_counter()
            pending, self._pending = self._pending, []
            future = _mirror_pool().submit(self._mirror.decide)
            try:
                own = self._decide_one()
            finally:
                future.exception()
            for added in pending:
                added.result()      # the mirror's frames: their errors are this analyser's
            mirrored = mirror_decision(future.result())
            decision = combine(own, mirrored, offset_from_line_m=offset_from_line_m)
            self.views = (own, mirrored)
            timings = dict(own.timings_ms)
            timings["after_frame3"] = self._timings["features3"] + 1e3 * (time.perf_counter() - t0)
            timings["after_frame3_one_view"] = own.timings_ms.get("after_frame3", 0.0)
            decision.timings_ms = timings
            return decision
        return self._decide_one()

    def _decide_one(self) -> Decision:
        if self.method == "baseline":
            t0 = time.perf_counter()
            with single_threaded():
                decision = _baseline.decide(self._features, self._shape, hfov_deg=self.hfov_deg)
            decision.timings_ms = {**self._timings, **decision.timings_ms}
            decision.timings_ms["decide"] = 1e3 * (time.perf_counter() - t0)
            decision.timings_ms["after_frame3"] = self._timings["features3"] + decision.timings_ms["decide"]
            decision.notes = self._notes + decision.notes
            return decision
        if self.method == "fused":
            return self._decide_fused()
        with single_threaded():
            if self.method == "paper":
                return self._decide_paper()
            return self._decide_free_space()

    # -- the fused method ----------------------------------------------------------------
    def _decide_fused(self) -> Decision:
        """Both branches on one set of tracks: the flow 2 -> 3 of the free-space method feeds the
        paper's region classification too, so after frame 3 there is no keypoint detection and
        no descriptor matching, and the flow runs once."""
        t0 = time.perf_counter()
        with single_threaded():
            free = self._decide_free_space()
            p1, p2, p3, details = self._flow_tracks
            paper = self._decide_paper(tracks=(p1, p2, p3, {**details, "template": self.template.name}))
        decision = fuse_analyses(paper, free, shared_tracks=True)
        decision.timings_ms["after_frame3"] = self._timings["features3"] + 1e3 * (time.perf_counter() - t0)
        return decision

    # -- the paper's method ----------------------------------------------------------------
    def _decide_paper(self, tracks=None) -> Decision:
        """The paper's method; ``tracks`` (p1, p2, p3, details): classify these tracks instead of
        matching frame 3's keypoints (the fused method's shared tracks)."""
        timings = dict(self._timings)
        h, w = self._shape
        f1, f2 = self._features[1], self._features[2]
        f3 = self._features.get(3)
        t0 = time.perf_counter()
        p1, p2, p3, details = self._tracks() if tracks is None else tracks
        timings["match23"] = 0.0 if tracks is not None else 1e3 * (time.perf_counter() - t0)
        sections = assign_sections(p3[:, 0], w, middle_fraction=self.middle_fraction)
        if len(p3) < MIN_TRACKS:
            return self._paper_decision(
                timings, details, p3, sections,
                reason=f"only {len(p3)} points could be tracked across the three frames (keypoints "
                       f"{len(f1)}/{len(f2)}{'' if f3 is None else f'/{len(f3)}'}; at least {MIN_TRACKS} "
                       "needed): too little texture, "
                       "too much motion, or frames of different scenes")
        t0 = time.perf_counter()
        separations = self._separations(p1, p2, p3, sections, details)
        timings["classify"] = 1e3 * (time.perf_counter() - t0)
        if isinstance(separations, str):
            return self._paper_decision(timings, details, p3, sections, reason=separations)
        r15, r30, fusion = separations
        if fusion.side is None:
            return self._paper_decision(timings, details, p3, sections, labels=fusion.labels,
                                        reason=f"no side has free evidence: {fusion.reason}")
        t0 = time.perf_counter()
        labels, target, members, path_reason = self._path(p3, sections, fusion, details)
        timings["path"] = 1e3 * (time.perf_counter() - t0)

        chosen = r30 if fusion.source != "15cm" else r15
        # A score, not a probability: agreement of the two separations, how clearly the sides
        # differed, and how many free points the path rests on (docs/vision.md).
        mode = BASIS_SCORE.get(chosen.basis, 0.0)
        confidence = (0.5 if fusion.agree else 0.3) + mode + 0.2 * min(1.0, len(members) / 10.0)
        confidence *= min(1.0, len(p3) / FULL_EVIDENCE_TRACKS)
        if chosen.basis == "unseen":
            confidence = min(confidence, 0.3)
        return self._paper_decision(
            timings, details, p3, sections, labels=labels, side=fusion.side, target=target,
            confidence=min(1.0, confidence), reason=f"{fusion.reason}; {path_reason}")

    def _tracks(self):
        """Points tracked over the three frames (frame 1, 2, 3 positions) and the match details."""
        f1, f2, f3 = self._features[1], self._features[2], self._features[3]
        t1, t2, t3, details = self._track_indices()
        details["template"] = self.template.name
        return (f1.points[t1].astype(float), f2.points[t2].astype(float), f3.points[t3].astype(float),
                details)

    def _track_indices(self):
        """Tracks 1 -> 2 -> 3 (keypoint indices in each frame) and the match details."""
        f1, f2, f3 = self._features[1], self._features[2], self._features[3]
        i1, i2, stats12 = self._link12
        # The paper matches the frame-2 points already matched to frame 1 onto frame 3.
        j2, j3, stats23 = match_link(f2, f3, rows=i2, ratio=self.ratio, min_scale_ratio=self.min_scale_ratio,
                                     seed=self.random_state, motion_prior=self.motion_prior)
        t1, t2, t3 = chain(i1, i2, j2, j3)
        # The 1->3 link (30 cm) is the best conditioned: verify the whole track against it too.
        if len(t1):
            keep = geometric_inliers(f1.points[t1], f3.points[t3], seed=self.random_state)
            keep &= scale_consistent(f1.sizes[t1], f3.sizes[t3], min_ratio=self.min_scale_ratio)
            t1, t2, t3 = t1[keep], t2[keep], t3[keep]
        details = {
            "keypoints": [len(f1), len(f2), len(f3)],
            "link12": vars(stats12), "link23": vars(stats23), "tracks": int(len(t3)),
        }
        return t1, t2, t3, details

    def _separations(self, p1, p2, p3, sections, details):
        """The 15 cm and 30 cm side choices and their fusion, or the reason there is no motion."""
        ref15 = self.template.reference(15, self.reference_distance_cm)
        ref30 = self.template.reference(30, self.reference_distance_cm)
        opts = {"fraction": self.fraction, "pairing": self.pairing, "later_distances": {}}
        sr15 = SectionRatios(p2, p3, sections, **opts)
        sr30 = SectionRatios(p1, p3, sections, **opts)
        expansion = _median_ratio(sr30)
        details["expansion_30cm"] = expansion
        if not expansion >= MIN_EXPANSION:
            if expansion < 1.0:
                return (f"the scene contracts from frame 1 to frame 3 (median distance ratio "
                        f"{expansion:.3f}): are the frames in capture order?")
            return (f"the frames show no forward motion (median distance ratio {expansion:.3f} "
                    f"from frame 1 to 3, at least {MIN_EXPANSION} expected even for a wall 10 m "
                    "away): repeated or stale frames?")
        r15 = choose_side(sr15, ref15, 15, fraction=self.fraction, tie_break=self.tie_break)
        r30 = choose_side(sr30, ref30, 30, fraction=self.fraction, tie_break=self.tie_break)
        fusion = fuse(r15, r30)
        details["separations"] = {
            f"{r.separation_cm}cm": {
                "reference": r.reference, "reference_used": r.reference_used, "steps": r.steps,
                "region_ratios": r.region_ratios, "initial_classes": r.initial_classes,
                "classes": r.classes(), "side": r.side, "reason": r.reason, "basis": r.basis,
            } for r in (r15, r30)
        }
        details["fusion"] = {"side": fusion.side, "agree": fusion.agree, "source": fusion.source}
        return r15, r30, fusion

    def _path(self, p3, sections, fusion, details):
        """Labels after the hull rule, the target pixel, the points it rests on and why."""
        h, w = self._shape
        labels = fusion.labels.copy()
        side_code = LEFT if fusion.side == "left" else RIGHT
        hulls = {}
        for code in (side_code, MIDDLE):
            idx = np.flatnonzero(sections == code)
            if len(idx):
                hr = apply_hull_rule(p3[idx], labels[idx])
                labels[idx] = hr.labels
                hulls[SECTION_NAMES[code]] = {
                    "hull": None if hr.hull is None else hr.hull.tolist(),
                    "free_inside": hr.free_inside, "obstacle": hr.obstacle, "verdict": hr.verdict}
        details["hulls"] = hulls
        path_idx = np.flatnonzero((sections == side_code) & (labels == FREE))
        if len(path_idx):
            cl = densest_cluster(p3[path_idx], n_clusters=self.n_clusters, random_state=self.random_state)
            members = path_idx[cl.assignment == cl.chosen]
            target = tuple(float(v) for v in cl.centres[cl.chosen])
            details["clusters"] = {
                "centres": cl.centres.tolist(), "density": cl.density.tolist(), "chosen": cl.chosen,
                "members": members.tolist(),
                "assignment": {int(i): int(a) for i, a in zip(path_idx, cl.assignment)}}
            return labels, target, members, (f"path through the densest of {len(cl.centres)} free "
                                             f"clusters ({len(members)} points)")
        # No free point survives in the chosen section: aim at its centre, with low confidence.
        lo = w * (1 - self.middle_fraction) / 2
        target = (lo / 2.0 if side_code == LEFT else w - lo / 2.0, h / 2.0)
        return (labels, target, np.zeros(0, int),
                "no free point left in the section after the hull rule: aiming at its centre")

    def _paper_decision(self, timings, details, points, sections, *, reason, labels=None,
                        side="none", target=None, confidence=0.0) -> Decision:
        """The Decision of the paper's method; side "none" unless a side and target are given."""
        timings["after_frame3"] = timings["features3"] + sum(
            timings.get(k, 0.0) for k in ("match23", "classify", "path"))
        if labels is None:
            labels = np.full(len(points), -1, np.int8)
        bearing = None if target is None else bearing_deg(target[0], self._shape[1], self.hfov_deg)
        return Decision(side=side, bearing_deg=bearing, target_px=target, confidence=confidence,
                        reason=reason, detector=self.detector, method="paper", points=points,
                        labels=labels, sections=sections, timings_ms=timings, notes=list(self._notes),
                        details=details, shape=self._shape)


    # -- depth, free space and the corridor ----------------------------------------------------
    def _corner_pairs(self, i1, i2):
        """Frame-1/frame-2 positions of the SIFT matches, then of frame-2 corners followed back to
        frame 1 (see ``tracking``); done when frame 2 arrives, before frame 3."""
        f1, f2 = self._features[1], self._features[2]
        q1, q2 = f1.points[i1].astype(float), f2.points[i2].astype(float)
        c2 = corners(self._gray[2], exclude=q2)
        m21 = fit_motion(q2, q1)
        c1, ok = follow(self._gray[2], match_gain(self._gray[1], self._gray[2]), c2, guess=apply_motion(m21, c2))
        a1, a2 = np.r_[q1, c1[ok]], np.r_[q2, c2[ok]]
        keep = bucket(a2, self._shape, score=trackability(self._gray[2], a2))
        return a1[keep], a2[keep], int((keep < len(q1)).sum())

    def _decide_free_space(self) -> Decision:
        f1, f2 = self._features[1], self._features[2]
        timings = dict(self._timings)
        h, w = self._shape
        t0 = time.perf_counter()
        i1, i2, stats12 = self._link12
        q1, q2, n_sift = self._pairs12
        # Plain pyramidal flow from frame 2: a frame-wide motion model as the starting guess (tried)
        # is pulled by the near box and sends the far points' search astray; nor a fundamental
        # matrix check, degenerate when most points lie on the frontal box's plane (it rejected
        # the far wall). The forward-backward check and the 15/30 cm depth consistency remain.
        gray3 = match_gain(self._gray[3], self._gray[2])
        q3, ok = follow(self._gray[2], gray3, q2)
        # Then each track against a steady approach (its 1 -> 2 motion continued): beside a near
        # silhouette the coarse pyramid levels drag far points with the near edge.
        la, lb, lc = self._lidar_cm
        q3, ok, refollowed = follow_steadily(self._gray[2], gray3, q1, q2, q3, ok,
                                             step12_m=(la - lb) / 100.0, step23_m=(lb - lc) / 100.0)
        p1_raw, p2_raw, raw3 = q1[ok], q2[ok], q3[ok]
        timings["match23"] = 1e3 * (time.perf_counter() - t0)
        details = {"keypoints": [len(f1), len(f2)], "link12": vars(stats12),
                   "flow": {"sift_pairs": n_sift, "corner_pairs": int(len(q2) - n_sift), "followed_to_3": int(ok.sum()),
                            "refollowed": refollowed},
                   "tracks": int(ok.sum())}
        self._flow_tracks = (p1_raw, p2_raw, raw3, dict(details))
        cam = get_camera(self.camera, w, h, self.hfov_deg)
        details["camera"] = cam.name
        sections = assign_sections(raw3[:, 0], w, middle_fraction=self.middle_fraction)
        l1, l2, l3 = (v / 100.0 for v in self._lidar_cm)
        details["lidar_m"] = [l1, l2, l3]

        def finish(side, reason, *, labels=None, conf=0.0, path=None, depth=None):
            timings["after_frame3"] = timings["features3"] + sum(
                timings.get(k, 0.0) for k in ("match23", "depth", "free_space", "path"))
            lab = np.full(len(raw3), -1, np.int8) if labels is None else labels
            bearing = target = offset = None
            if path is not None and path.side != "none":
                bearing, offset = path.bearing_deg, path.offset_m
                ideal = np.array([[cam.cx - cam.fx * path.target_tan, cam.cy]])
                x, y = cam.distort_points(ideal)[0]
                target = (float(np.clip(x, 0, w - 1)), float(np.clip(y, 0, h - 1)))
            return Decision(side, bearing, target, conf, reason, self.detector, "free-space", raw3, lab, sections,
                            timings, list(self._notes), details, (h, w), lateral_offset_m=offset,
                            depth_m=None if depth is None else depth.depth_m,
                            depth_sigma_m=None if depth is None else depth.depth_sigma_m)

        if len(raw3) < MIN_TRACKS:
            return finish("none", f"only {len(raw3)} points could be tracked across the three frames (keypoints "
                                  f"{len(f1)}/{len(f2)}, {len(i1)} matched 1-2; at least {MIN_TRACKS} needed): too "
                                  "little texture, too much motion, or frames of different scenes: hover")
        t0 = time.perf_counter()
        p1 = cam.undistort_points(p1_raw)
        p2 = cam.undistort_points(p2_raw)
        p3 = cam.undistort_points(raw3)
        tan3 = cam.tangents(p3)
        depth = estimate_depths(p1, p2, p3, step13_m=l1 - l3, step23_m=l2 - l3, lidar_m=l3, tangents=tan3)
        timings["depth"] = 1e3 * (time.perf_counter() - t0)
        z = depth.depth_m
        details["depth"] = {"anchor": depth.anchor, "inliers": int(depth.inlier.sum()),
                            "median_m": float(np.nanmedian(z)) if depth.inlier.any() else None}
        med = details["depth"]["median_m"]
        if med is None or depth.inlier.sum() < MIN_TRACKS:
            return finish("none", f"only {int(depth.inlier.sum())} tracks have a consistent depth: hover", depth=depth)
        rho_med = float(np.nanmedian(depth.inverse_depth[depth.inlier]))
        if rho_med * (l1 - l3) < MIN_EXPANSION - 1.0:
            why = ("the scene contracts from frame 1 to frame 3: are the frames in capture order?" if rho_med < 0 else
                   "the frames show no forward motion (repeated or stale frames?)")
            return finish("none", f"{why} (median inverse depth {rho_med:.3f} 1/m): hover", depth=depth)
        t0 = time.perf_counter()
        pass_depth = l3 + self.pass_length_m
        # The map covers the nominal field of view and, beyond it, what a barrel lens shows out to
        # the outermost band of free space there (freespace.free_space_bands): the wall beside a d0
        # side obstacle's frontal box can lie there; clipped into the nominal view's edge band, its
        # points were outvoted by the box's edge and that near edge band blocked all beyond it.
        left_tan, right_tan = cam.edge_tangents()
        sz = depth.depth_sigma_m
        expanding = depth.inverse_depth > EXPANSION_SIGMAS * depth.sigma
        space = free_space_bands(tan3, z, left_tan=left_tan, right_tan=right_tan, pass_depth_m=pass_depth,
                                 depth_sigma_m=sz, expanding=expanding, nominal_tan=MAX_BAND_TAN)
        obstacle, free = point_roles(tan3, z, pass_depth_m=pass_depth, depth_sigma_m=sz, expanding=expanding)
        labels = np.where(obstacle, OBSTACLE, np.where(free, FREE, -1)).astype(np.int8)
        timings["free_space"] = 1e3 * (time.perf_counter() - t0)
        t0 = time.perf_counter()
        path = choose_path(space, lidar_m=l3, left_tan=float(space.edges[0]), right_tan=float(space.edges[-1]),
                           drone_width_m=self.drone_width_m)
        timings["path"] = 1e3 * (time.perf_counter() - t0)
        details["free_space"] = space.as_dict()
        details["path"] = path.as_dict()
        details["frontal_extent_m"] = frontal_extent(space, tan3, z, obstacle)
        conf = path.confidence * min(1.0, len(raw3) / FULL_EVIDENCE_TRACKS)
        return finish(path.side, path.reason, labels=labels, conf=conf, path=path, depth=depth)


def fuse_analyses(paper: Decision, free: Decision, *, shared_tracks: bool = False) -> Decision:
    """The fused decision from the paper method's and the free-space method's decisions on the
    same three frames (see :func:`groundstation.vision.fused.fuse_decisions` for the rule).

    Parameters
    ----------
    paper, free : Decision
        Decisions of ``method="paper"`` and ``method="free-space"``.
    shared_tracks : bool
        Both classified the same tracks (``Analyzer(method="fused")``): the decision time is the
        free-space one plus the paper's classification, not the two methods' added.

    Returns
    -------
    Decision
        method "fused"; points, labels and depths of the method whose bearing it takes.
    """
    if paper.method != "paper" or free.method != "free-space":
        raise ValueError(f"paper, free: expected a paper and a free-space decision, got {paper.method!r} "
                         f"and {free.method!r}")
    sides = free.details.get("path", {}).get("sides", {})
    status = {}
    for side in ("left", "right"):
        info = sides.get(side)
        status[side] = ("unknown" if info is None else "free" if info["free"] else
                        "blocked" if info.get("blocked") else "unknown")
    corridors = None
    if all(status[s] == "free" for s in ("left", "right")):
        extent = free.details.get("frontal_extent_m") or {}
        corridors = {s: (sides[s]["offset_m"], sides[s]["clearance_m"], extent.get(s)) for s in ("left", "right")}
    choice = fuse_decisions(paper.side, min(1.0, paper.confidence), free.side, min(1.0, free.confidence), status,
                            paper_basis=paper_basis(paper), corridors=corridors,
                            paper_seen_free=paper_seen_free(paper), far_evidence=far_evidence(free),
                            unknown_outward=unknown_outward(free))
    base = free if choice.source == "free-space" else paper
    timings = {f"paper.{k}": v for k, v in paper.timings_ms.items()}
    timings.update({f"free_space.{k}": v for k, v in free.timings_ms.items()})
    if shared_tracks:
        timings["after_frame3"] = free.timings_ms["after_frame3"] + sum(
            paper.timings_ms.get(k, 0.0) for k in ("classify", "path"))
    else:
        # The two methods run one after the other after frame 3: their latencies add.
        timings["after_frame3"] = paper.timings_ms["after_frame3"] + free.timings_ms["after_frame3"]
    offset = None
    if choice.source == "free-space":
        offset = free.lateral_offset_m
    elif choice.source == "paper" and status[choice.side] == "free":
        offset = sides[choice.side]["offset_m"]
    details = {"paper": paper.details, "free_space": free.details,
               "fusion": {"paper_side": paper.side, "paper_confidence": paper.confidence,
                          "paper_basis": paper_basis(paper),
                          "free_space_side": free.side, "free_space_confidence": free.confidence,
                          "status": status, "source": choice.source,
                          "edge_far": edge_far_evidence(free), "far_evidence": far_evidence(free),
                          "side_obstacle": side_obstacles(free), "near_to_edge": near_to_edge(free),
                          "unknown_outward": unknown_outward(free), "far_depth": far_depth(free)},
               "paper_reason": paper.reason, "free_space_reason": free.reason}
    side = choice.side
    probe = side if side != "none" else choose_probe_side([details["fusion"]])[0]
    return Decision(side=side, bearing_deg=None if side == "none" else base.bearing_deg,
                    target_px=None if side == "none" else base.target_px, confidence=choice.confidence,
                    reason=f"{choice.reason} (paper: {paper.reason}; free space: {free.reason})",
                    detector=paper.detector, method="fused", points=base.points, labels=base.labels,
                    sections=base.sections, timings_ms=timings,
                    notes=list(dict.fromkeys(paper.notes + free.notes)), details=details,
                    shape=paper.shape, lateral_offset_m=offset,
                    depth_m=free.depth_m if base is free else None,
                    depth_sigma_m=free.depth_sigma_m if base is free else None, probe_side=probe)


def paper_basis(paper: Decision) -> str:
    """What the paper method's side rests on: the basis of the separation whose side it took
    ("opposite", "stepped", "evidence", "ratio", "one-sided", "unseen"; "" without a side)."""
    seps = paper.details.get("separations") or {}
    source = (paper.details.get("fusion") or {}).get("source")
    chosen = seps.get("15cm" if source == "15cm" else "30cm") or {}
    return chosen.get("basis") or ""


def _map_halves(free: Decision):
    """The free-space map's bands on each half, from the beam outward: ``{"left": [band, ...],
    "right": [...]}`` with each band a ``(status, free_points, near_points, nearest_m)`` tuple
    (nearest_m None where the map has none), or None without a map. A band centred on the beam
    belongs to neither half."""
    fs = free.details.get("free_space")
    if not isinstance(fs, dict) or "edges_tan" not in fs:
        return None
    edges = fs["edges_tan"]
    nearest = fs.get("nearest_m") or [None] * len(fs["status"])
    halves = {"left": [], "right": []}
    for b, (status, n, m, z) in enumerate(zip(fs["status"], fs["free_points"], fs["near_points"], nearest)):
        centre = 0.5 * (edges[b] + edges[b + 1])
        if centre != 0.0:
            halves["left" if centre > 0 else "right"].append((abs(centre), (status, int(n), int(m), z)))
    return {side: [band for _, band in sorted(bands, key=lambda cb: cb[0])] for side, bands in halves.items()}


def _blocks(band) -> bool:
    """A near band is an obstacle's evidence with at least BLOCKING_NEAR_POINTS obstacle points (one
    point alone is as likely a depth error: safepath.BLOCKING_NEAR_POINTS)."""
    return band[0] == "near" and band[2] >= BLOCKING_NEAR_POINTS


def edge_far_evidence(free: Decision):
    """Free-evidence points of the far bands that reach the edge of the free-space map on its left
    and right halves (from the outermost band inward, up to the first band that is not far), or
    None without a map.

    The far wall seen beside the obstacle out to the frame's edge is a way round that may go on
    beyond the view; far points glimpsed through a slit between two obstacles are not: a side
    obstacle's band, near or without features, ends the run at the edge.
    """
    halves = _map_halves(free)
    if halves is None:
        return None
    out = {}
    for side, bands in halves.items():
        total = 0
        for status, n, _, _ in reversed(bands):
            if status != "far":
                break
            total += n
        out[side] = total
    return out


def side_obstacles(free: Decision):
    """Whether each half of the free-space map shows an obstacle of its own beside the frontal one:
    a near band (at least ``BLOCKING_NEAR_POINTS`` obstacle points) beyond free space seen between
    it and the beam (far bands with at least ``FRONTAL_STOP_POINTS`` free points in a row: the slit
    between two boxes), or whose nearest point lies deeper than the LIDAR's range at frame 3 by more
    than ``SIDE_DEPTH_STEP_M`` (a box standing behind the frontal one). ``{"left": bool, "right":
    bool}``, or None without a map.

    Near bands that run on from the beam at the frontal obstacle's depth to the map's edge without
    such a gap are the frontal obstacle going on beyond the view (its end unknown, a way round
    perhaps just past the frame's edge), not a side obstacle: the LIDAR's probe may look there.
    """
    halves = _map_halves(free)
    if halves is None:
        return None
    lidar = free.details.get("lidar_m")
    lidar = float(lidar[-1]) if isinstance(lidar, (list, tuple)) and lidar and lidar[-1] is not None else None
    out = {}
    for side, bands in halves.items():
        found, gap, run = False, False, 0
        for band in bands:
            status, n, _, z = band
            if status == "far":
                run += n
                gap = gap or run >= FRONTAL_STOP_POINTS
                continue
            run = 0
            if _blocks(band):
                behind = lidar is not None and z is not None and float(z) > lidar + SIDE_DEPTH_STEP_M
                found = found or gap or behind
        out[side] = found
    return out


def near_to_edge(free: Decision):
    """Whether the near bands run on from the beam to the free-space map's edge, on its left and
    right halves (``{"left": bool, "right": bool}``), or None without a map. Where they do, the
    obstacle in the beam (or one beside it at its depth, with no slit seen between them) goes on
    beyond the view; where they end within it, the way round is nearer. A band without features
    between two near ones is no slit seen (campaign flight side-3-left-d0 t02 of session 9: one
    plain band between the frontal box and the side box beside it, near bands on to the left edge,
    the right's last band without features: the probe goes right, the free side)."""
    halves = _map_halves(free)
    if halves is None:
        return None
    # A band without features among them (a plain patch, or a gap where nothing far shows through)
    # does not end the run: only far evidence shows a way between; the band at the edge must be near.
    return {side: bool(bands) and bands[-1][0] == "near" and all(status != "far" for status, _, _, _ in bands)
            for side, bands in halves.items()}


# A near band whose nearest point lies this much deeper than the LIDAR's range (m) is something behind
# the frontal obstacle's face (the side box 60 cm behind it), not the frontal obstacle itself: the
# depth's noise at 1.2 m is about 0.1 m (docs/benchmarks/vision.md).
SIDE_DEPTH_STEP_M = 0.3


def far_evidence(free: Decision):
    """Free-evidence points of the far bands on the left and right halves of the free-space map
    that lie outward of every near band of that half with at least ``BLOCKING_NEAR_POINTS``
    obstacle points, or None without a map.

    A way round on one side passes outside the near obstacles seen there; far points in a slit
    between two near bands (the far wall glimpsed between the frontal box and a side box beside
    it) show no such way: side-4-right-d0 #4 (clean, held-out textures) took the side box's side
    on two far points in the slit between the boxes.
    """
    halves = _map_halves(free)
    if halves is None:
        return None
    return {side: sum(n for status, n, _, _ in _outward(bands) if status == "far") for side, bands in halves.items()}


def _outward(bands) -> list:
    """The bands of one half outward of its outermost near band with at least BLOCKING_NEAR_POINTS
    obstacle points (all of them when it has none)."""
    near = [i for i, band in enumerate(bands) if _blocks(band)]
    return bands[near[-1] + 1:] if near else bands


def unknown_outward(free: Decision):
    """Bands without features outward of the near obstacles on the left and right halves of the
    free-space map (``{"left": n, "right": n}``), or None without a map.

    A band beside the frontal obstacle where neither the far wall nor anything near shows a feature
    is what a texture-less surface looks like: the issue's evidence of occlusion, "a feature-less
    area framed by near edges, background features missing". It counts against its side: of two
    free sides, the one with fewer such bands is the one seen to be open (side-1-left-d120 #1 with
    the held-out textures took the left, three bands of a plain side box 1.2 m behind the frontal
    one, against none on the right).
    """
    halves = _map_halves(free)
    if halves is None:
        return None
    return {side: sum(status == "unknown" for status, _, _, _ in _outward(bands)) for side, bands in halves.items()}


def far_depth(free: Decision):
    """The nearest depth (m) of the far bands outward of the near obstacles on the left and right
    halves of the free-space map (``{"left": m, "right": m}``, None on a half without any), or None
    without a map. Far evidence a little deeper than the pass (a side box 1.2 m behind the frontal
    one, seen at 2.4 m) is a nearer way out than the far wall at 5 m on the other side."""
    halves = _map_halves(free)
    if halves is None:
        return None
    out = {}
    for side, bands in halves.items():
        depths = [float(z) for status, n, _, z in _outward(bands) if status == "far" and n and z is not None]
        out[side] = round(min(depths), 3) if depths else None
    return out


def paper_seen_free(paper: Decision) -> bool:
    """Whether the paper method's chosen side was a free region (equation 6) at the template's
    reference in every separation that chose it; False when it only was the lesser obstacle region."""
    if paper.side not in ("left", "right"):
        return False
    seps = paper.details.get("separations") or {}
    chose = [r for r in seps.values() if r.get("side") == paper.side]
    # Every separation that chose the side must have seen it free (conservative: a 15 cm result
    # that agrees does not clear a side the 30 cm one found an obstacle region).
    return all((r.get("initial_classes") or {}).get(paper.side) == "free" for r in chose) if chose else not seps


def _median_ratio(section_ratios) -> float:
    values = [m[np.isfinite(m)] for m in section_ratios.matrices.values() if m.size]
    values = np.concatenate(values) if values else np.zeros(0)
    return float(np.median(values)) if values.size else float("nan")


def analyze(frame1, frame2, frame3, *, detector: str = "sift", method: str = "fused", lidar_cm=None,
            **options) -> Decision:
    """Analyse the three frames of an approach (150, 135 and 120 cm) and decide the safe side.

    Parameters
    ----------
    frame1, frame2, frame3 : ndarray, shape (H, W) or (H, W, 3)
        Grey or BGR frames, the same size, in capture order.
    detector : {"sift", "surf", "orb", "akaze"}
    method : {"fused", "free-space", "paper", "baseline"}
    lidar_cm : sequence of 3 float, optional
        The LIDAR's readings at the three frames (cm); default 150, 135, 120.
    **options
        Further :class:`Analyzer` parameters (template, fraction, ...).

    Returns
    -------
    Decision
    """
    analyzer = Analyzer(detector=detector, method=method, **options)
    if lidar_cm is not None and len(lidar_cm) != 3:
        raise ValueError(f"lidar_cm: expected 3 readings, got {lidar_cm!r}")
    for index, frame in enumerate((frame1, frame2, frame3), start=1):
        analyzer.add(frame, index, None if lidar_cm is None else lidar_cm[index - 1])
    return analyzer.decide()
