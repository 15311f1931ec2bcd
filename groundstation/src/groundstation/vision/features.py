"""Keypoint detection: SIFT by default, SURF when this OpenCV has it, ORB and AKAZE selectable.

A keypoint's *scale* is its OpenCV ``size`` (the diameter of its neighbourhood in pixels); the
paper's scale-change cue (Table 2) compares it between frames.
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np

from ..checks import check_choice

DETECTORS = ("sift", "surf", "orb", "akaze")

# SURF's Hessian threshold: 400 is the value OpenCV's documentation suggests for a few hundred
# to a thousand points on a VGA-sized image, the regime of the paper (MATLAB's default is 1000).
SURF_HESSIAN = 400.0
# Frames 1 and 2 of the free-space method: motion blur and compression halve SIFT's keypoints at
# the default contrast threshold (0.04), mostly on the far walls, i.e. the free space. Frames 1 and
# 2 are detected while the drone flies on, so a lower threshold costs no decision time; frame 3
# keeps the default (its time is the decision's), and a frame-3 keypoint finds its match among
# the extra frame-1/2 keypoints where the default would have missed it.
SENSITIVE_SIFT_CONTRAST = 0.02
# ORB keeps a fixed number of points; 1500 gives SIFT-like counts on the 640x360 frames. Its FAST
# threshold of 20 leaves the low-contrast far walls (the free region) almost bare: 10 triples the
# points there (163 -> 581 in the right third of the golden scene's frame 3).
ORB_FEATURES = 1500
ORB_FAST_THRESHOLD = 10
# AKAZE's default detector threshold (0.001) finds under 100 points on a 640x360 indoor frame;
# 0.0003 gives SIFT-like counts (87 -> 418 on the golden frame 3) at no extra time.
AKAZE_THRESHOLD = 0.0003


@dataclasses.dataclass(frozen=True)
class Features:
    """Keypoints of one frame.

    Attributes
    ----------
    points : ndarray, shape (N, 2), float32
        Keypoint positions (x, y) in pixels.
    sizes : ndarray, shape (N,), float32
        Keypoint scale (OpenCV ``size``, pixels).
    descriptors : ndarray, shape (N, D)
        float32 for SIFT/SURF (L2 norm), uint8 for ORB/AKAZE (Hamming norm).
    detector : str
        The detector that produced them.
    shape : tuple of int
        (H, W) of the frame.
    """

    points: np.ndarray
    sizes: np.ndarray
    descriptors: np.ndarray
    detector: str
    shape: tuple

    def __len__(self) -> int:
        return len(self.points)

    @property
    def binary(self) -> bool:
        """True when descriptors are compared by Hamming distance."""
        return self.descriptors.dtype == np.uint8


@functools.lru_cache(maxsize=None)
def surf_status() -> tuple[bool, str]:
    """Whether SURF can be created in this OpenCV build, and why not.

    Returns
    -------
    available : bool
    message : str
        Empty when available, else a sentence for the user.
    """
    xf = getattr(cv2, "xfeatures2d", None)
    if xf is None or not hasattr(xf, "SURF_create"):
        return False, (f"SURF is not available: this OpenCV {cv2.__version__} has no xfeatures2d "
                       "(contrib) module; SIFT is used instead")
    try:
        xf.SURF_create(SURF_HESSIAN)
    except cv2.error:
        return False, (f"SURF is excluded from this OpenCV {cv2.__version__} build (patented, built "
                       "without OPENCV_ENABLE_NONFREE); SIFT is used instead")
    return True, ""


def _factory(name: str, sensitive: bool = False):
    xf = getattr(cv2, "xfeatures2d", None)
    if name == "sift":
        options = {"contrastThreshold": SENSITIVE_SIFT_CONTRAST} if sensitive else {}
        return cv2.SIFT_create(**options) if hasattr(cv2, "SIFT_create") else xf.SIFT_create(**options)
    if name == "surf":
        return xf.SURF_create(SURF_HESSIAN)
    if name == "orb":
        return cv2.ORB_create(ORB_FEATURES, fastThreshold=ORB_FAST_THRESHOLD)
    if name == "akaze":
        # OpenCV 5 moved AKAZE to xfeatures2d; 4.x has it in the main module.
        create = getattr(cv2, "AKAZE_create", None) or getattr(xf, "AKAZE_create", None)
        if create is None:
            raise ValueError(f"detector: akaze is not available in this OpenCV {cv2.__version__}")
        return create(threshold=AKAZE_THRESHOLD)
    raise ValueError(f"detector: {name!r} is not one of {', '.join(DETECTORS)}")


def resolve_detector(name: str) -> tuple[str, str]:
    """The detector actually used for ``name``, and a note when it differs.

    Parameters
    ----------
    name : {"sift", "surf", "orb", "akaze"}

    Returns
    -------
    used : str
        ``name``, or "sift" when SURF was asked for and is not in this OpenCV build.
    note : str
        Empty, or the reason of the substitution.
    """
    check_choice(name, "detector", DETECTORS)
    if name == "surf":
        ok, message = surf_status()
        if not ok:
            return "sift", message
    return name, ""


def available_detectors() -> list[str]:
    """The detectors that work in this OpenCV build, in :data:`DETECTORS` order."""
    out = []
    for name in DETECTORS:
        try:
            if resolve_detector(name)[0] == name:
                _factory(name)
                out.append(name)
        except (ValueError, cv2.error):
            pass
    return out


@functools.lru_cache(maxsize=None)
def _detector(name: str, sensitive: bool = False):
    return _factory(name, sensitive)


def detect_features(gray: np.ndarray, detector: str = "sift", *, sensitive: bool = False) -> Features:
    """Detect keypoints and compute descriptors.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
        The grey frame (see :func:`groundstation.vision.as_gray`).
    detector : {"sift", "surf", "orb", "akaze"}
        Must be usable in this build (pass it through :func:`resolve_detector` first).
    sensitive : bool
        SIFT only: a lower contrast threshold (:data:`SENSITIVE_SIFT_CONTRAST`), for frames 1
        and 2, whose detection happens before frame 3 arrives (see the module notes).

    Returns
    -------
    Features
    """
    keypoints, descriptors = _detector(detector, bool(sensitive) and detector == "sift").detectAndCompute(gray, None)
    n = len(keypoints)
    if n == 0 or descriptors is None:
        width = 128 if detector in ("sift", "surf") else 32
        dtype = np.float32 if detector in ("sift", "surf") else np.uint8
        return Features(np.zeros((0, 2), np.float32), np.zeros(0, np.float32),
                        np.zeros((0, width), dtype), detector, gray.shape[:2])
    points = cv2.KeyPoint_convert(keypoints).reshape(-1, 2).astype(np.float32, copy=False)
    sizes = np.fromiter((k.size for k in keypoints), np.float32, n)
    # OpenCV's threads may emit the keypoints in a different order from run to run; a fixed
    # order (by row, column, size) makes matching ties, RANSAC samples and K-means reproducible.
    order = np.lexsort((sizes, points[:, 0], points[:, 1]))
    return Features(points[order], sizes[order], np.ascontiguousarray(descriptors[order]), detector,
                    gray.shape[:2])
