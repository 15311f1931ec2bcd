"""Ground-station vision: where is the obstacle region, where is the free region, which way to go.

The default method ("fused") takes the paper method's side and lets the free-space evidence veto
it (``fused``). The "free-space" method goes beyond the paper, as its conclusion proposes: a metric
depth for every tracked point from the expansion cues, anchored on the LIDAR, a free-space map
per image column band, and the corridor the drone fits through. The first paper's method
(Ramli and Shamsudin, 2023, sections 3.2 to 3.4) stays selectable (``method="paper"``), as plain
functions, one module per stage; :func:`analyze` / :class:`Analyzer` chain them:

=================  ==========================================================================
``camera``         camera model (intrinsics, distortion), AR.Drone 2.0 defaults, calibration
``tracking``       frame 3 by optical flow from the frame-2 points (free-space method)
``fused``          the default decision: the paper's side, vetoed by the free-space map
``depth``          depth and uncertainty of each point from the expansion, LIDAR anchor
``freespace``      per column band: nearest depth, confidence; unknown where featureless
``safepath``       the corridor: side, lateral offset, bearing, confidence; "none" = hover
``watch``          the cruise watch: what lies in the hull's way beside the LIDAR's beam
=================  ==========================================================================

=================  ==========================================================================
``features``       keypoints (SIFT by default; SURF when this OpenCV has it; ORB, AKAZE)
``matching``       verified matches chained 1 -> 2 -> 3, the scale-change cue (Table 2)
``ratios``         the distance-ratio cue, equations 1 to 4
``template``       reference ratios: pinhole geometry, the paper's Table 3, calibration
``regions``        the 40% rule, sections, equations 5-6, reference stepping, 15/30 cm fusion
``path``           convex hull (Table 4) and K-means densest cluster (Figure 9)
``decision``       :class:`Decision`, bearing from the pinhole model
``pipeline``       :class:`Analyzer` (frames processed as they arrive), :func:`analyze`
``baseline``       the second paper's Algorithm 1, for comparison (``method="baseline"``)
``annotate``       pictures of a decision, like the paper's figures
=================  ==========================================================================
"""

from ._checks import as_gray, read_frame
from .annotate import annotate, write_annotation
from .camera import CameraModel, ardrone2_camera, calibrate_camera, get_camera, load_camera, pinhole_camera, save_camera
from .depth import DepthEstimate, depth_from_ratio, estimate_depths, inverse_depth_from_ratio
from .freespace import FreeSpace, free_space_bands
from .safepath import SafePath, choose_path
from .watch import CruiseWatch, Sighting, corridor_sighting
from .decision import HFOV_DEG, Decision, bearing_deg, focal_length_px
from .features import DETECTORS, Features, available_detectors, detect_features, resolve_detector, surf_status
from .matching import chain, geometric_inliers, match_descriptors, match_link, scale_consistent
from .path import apply_hull_rule, densest_cluster
from .pipeline import METHODS, Analyzer, analyze
from .ratios import distance_ratios, pairwise_distances
from .regions import (FREE, LEFT, MIDDLE, OBSTACLE, RIGHT, UNKNOWN, SectionRatios, assign_sections,
                      choose_side, fuse, obstacle_points, region_class, region_ratio)
from .template import (TEMPLATE_NAMES, Template, calibrate_from_frames, calibrate_template, fit_ratio_curve,
                       geometric_template, get_template, load_template, measure_distance_ratio, save_template,
                       table3_template)

__all__ = [
    "CameraModel", "DepthEstimate", "FreeSpace", "SafePath", "ardrone2_camera", "calibrate_camera", "choose_path",
    "depth_from_ratio", "estimate_depths", "free_space_bands", "get_camera", "inverse_depth_from_ratio",
    "load_camera", "pinhole_camera", "save_camera",
    "CruiseWatch", "Sighting", "corridor_sighting",
    "Analyzer", "Decision", "DETECTORS", "Features", "FREE", "HFOV_DEG", "LEFT", "METHODS", "MIDDLE",
    "OBSTACLE", "RIGHT", "SectionRatios", "TEMPLATE_NAMES", "Template", "UNKNOWN", "analyze", "annotate",
    "apply_hull_rule", "as_gray", "assign_sections", "available_detectors", "bearing_deg",
    "calibrate_from_frames", "calibrate_template", "chain", "choose_side", "densest_cluster", "detect_features",
    "distance_ratios", "fit_ratio_curve", "focal_length_px", "fuse", "geometric_inliers",
    "geometric_template", "get_template", "load_template", "match_descriptors", "match_link", "measure_distance_ratio",
    "obstacle_points", "pairwise_distances", "read_frame", "region_class", "region_ratio",
    "resolve_detector", "save_template", "scale_consistent", "surf_status", "table3_template", "write_annotation",
]
