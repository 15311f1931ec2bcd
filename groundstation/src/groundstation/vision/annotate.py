"""Pictures of a decision, like the paper's Figures 6, 9 and 10: frame 3 with the points coloured
by class, the obstacle hulls, the free clusters, the chosen path and its bearing."""

from __future__ import annotations

import pathlib

import cv2
import numpy as np

from ..errors import VisionError
from ._checks import as_gray
from .regions import FREE, MIDDLE_FRACTION, OBSTACLE

# BGR colours.
RED, GREEN, GREY, YELLOW, CYAN, WHITE, BLACK = ((0, 0, 255), (0, 200, 0), (160, 160, 160),
                                               (0, 220, 255), (255, 200, 0), (255, 255, 255), (0, 0, 0))
_CLUSTER_COLOURS = ((255, 120, 0), (200, 0, 200), (0, 160, 255), (120, 255, 120), (255, 255, 0))


def annotate(frame3, decision, *, middle_fraction: float = MIDDLE_FRACTION) -> np.ndarray:
    """Draw ``decision`` on frame 3.

    Parameters
    ----------
    frame3 : ndarray, shape (H, W) or (H, W, 3)
        The last frame (grey or BGR).
    decision : Decision
    middle_fraction : float
        Width of the middle section, to draw the section borders.

    Returns
    -------
    ndarray, shape (H + 40, W, 3), uint8
        BGR picture: a caption band on top of the annotated frame.
    """
    img = cv2.cvtColor(as_gray(frame3, "frame3"), cv2.COLOR_GRAY2BGR)
    img = (img * 0.7).astype(np.uint8)  # dimmed so the marks stand out
    h, w = img.shape[:2]
    details = decision.details or {}
    if decision.depth_m is not None:
        return _with_caption(_draw_depth(img, decision), decision, [])
    lo = int(round(w * (1 - middle_fraction) / 2))
    for x in (lo, w - lo):
        cv2.line(img, (x, 0), (x, h - 1), WHITE, 1, cv2.LINE_AA)
    for hull in (details.get("hulls") or {}).values():
        if hull.get("hull"):
            poly = np.round(np.asarray(hull["hull"])).astype(np.int32).reshape(-1, 1, 2)
            colour = RED if hull.get("verdict") == "obstacle" else GREEN
            cv2.polylines(img, [poly], True, colour, 2, cv2.LINE_AA)
    if decision.method == "baseline" and details.get("hull"):
        poly = np.round(np.asarray(details["hull"])).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [poly], True, YELLOW, 2, cv2.LINE_AA)
    clusters = details.get("clusters") or {}
    assignment = {int(k): v for k, v in (clusters.get("assignment") or {}).items()}
    for i, ((x, y), lab) in enumerate(zip(decision.points, decision.labels)):
        centre = (int(round(x)), int(round(y)))
        if i in assignment:
            colour = _CLUSTER_COLOURS[assignment[i] % len(_CLUSTER_COLOURS)]
            cv2.circle(img, centre, 4, colour, -1, cv2.LINE_AA)
            cv2.circle(img, centre, 4, GREEN, 1, cv2.LINE_AA)
        else:
            colour = RED if lab == OBSTACLE else GREEN if lab == FREE else GREY
            cv2.circle(img, centre, 3, colour, -1, cv2.LINE_AA)
    if clusters.get("members"):
        member_pts = decision.points[np.asarray(clusters["members"], int)].astype(np.float32)
        if len(member_pts) >= 3:
            poly = cv2.convexHull(member_pts).astype(np.int32)
            cv2.polylines(img, [poly], True, CYAN, 2, cv2.LINE_AA)
    if decision.target_px is not None:
        tx, ty = (int(round(v)) for v in decision.target_px)
        cv2.arrowedLine(img, (w // 2, h - 10), (tx, ty), YELLOW, 2, cv2.LINE_AA, tipLength=0.05)
        cv2.drawMarker(img, (tx, ty), YELLOW, cv2.MARKER_CROSS, 18, 2, cv2.LINE_AA)
    extra = [("path cluster", CYAN)] if clusters.get("members") else []
    return _with_caption(img, decision, extra)


def _depth_colour(depth_m):
    """BGR of a depth: red near (<= 1 m), through yellow and green, to blue far (>= 8 m)."""
    t = np.clip((1.0 / np.clip(depth_m, 0.1, None) - 1.0 / 8.0) / (1.0 - 1.0 / 8.0), 0.0, 1.0)
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8).reshape(-1, 1), cv2.COLORMAP_TURBO).reshape(-1, 3)
    return [tuple(int(c) for c in lut[int(round(v * 255))]) for v in np.atleast_1d(t)]


def _draw_depth(img, decision):
    """The free-space method's picture: points coloured by depth (rejected ones grey), the band
    map along the bottom (nearest depth of each band; grey = unknown), and the corridor."""
    h, w = img.shape[:2]
    details = decision.details or {}
    z = decision.depth_m
    ok = np.isfinite(z)
    colours = _depth_colour(np.where(ok, z, 1.0))
    for (x, y), good, colour, lab in zip(decision.points, ok, colours, decision.labels):
        centre = (int(round(x)), int(round(y)))
        cv2.circle(img, centre, 3 if lab != -1 else 2, colour if good else GREY, -1, cv2.LINE_AA)
    fs = details.get("free_space")
    if isinstance(fs, dict) and "edges_tan" in fs:   # the fused method's details carry its own summary
        edges = np.asarray(fs["edges_tan"], float)
        left, right = edges[0], edges[-1]
        xs = np.round((left - edges) / (left - right) * (w - 1)).astype(int)
        for b, (status, near) in enumerate(zip(fs["status"], fs["nearest_m"])):
            x0, x1 = xs[b], xs[b + 1]
            colour = GREY if status == "unknown" or near is None else _depth_colour(near)[0]
            cv2.rectangle(img, (x0, h - 18), (x1, h - 1), colour, -1)
            cv2.rectangle(img, (x0, h - 18), (x1, h - 1), BLACK, 1)
            label = "?" if status == "unknown" or near is None else f"{near:.1f}"
            cv2.putText(img, label, (x0 + 3, h - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.35, BLACK, 1, cv2.LINE_AA)
    if decision.target_px is not None:
        tx, ty = (int(round(v)) for v in decision.target_px)
        cv2.arrowedLine(img, (w // 2, h - 24), (tx, ty), YELLOW, 2, cv2.LINE_AA, tipLength=0.05)
        cv2.drawMarker(img, (tx, ty), YELLOW, cv2.MARKER_CROSS, 18, 2, cv2.LINE_AA)
    return img


def _with_caption(img, decision, extra):
    h, w = img.shape[:2]
    band = np.zeros((40, w, 3), np.uint8)
    bearing = "-" if decision.bearing_deg is None else f"{decision.bearing_deg:+.1f} deg"
    counts = decision.counts()
    offset = "" if decision.lateral_offset_m is None else f"  offset {decision.lateral_offset_m:+.2f} m"
    line1 = (f"{decision.method}/{decision.detector}: side {decision.side.upper()}  bearing {bearing}{offset}  "
             f"conf {decision.confidence:.2f}")
    cv2.putText(band, line1, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, WHITE, 1, cv2.LINE_AA)
    # The second line doubles as the legend: each count is written in its points' colour.
    legend = [(f"obstacle {counts['obstacle']}", RED), (f"free {counts['free']}", GREEN),
              (f"unknown {counts['unknown']}", GREY)]
    if decision.depth_m is not None:
        legend = [("depth: near", _depth_colour(1.0)[0]), ("2 m", _depth_colour(2.0)[0]),
                  ("far", _depth_colour(8.0)[0]), (f"rejected {int((~np.isfinite(decision.depth_m)).sum())}", GREY)]
    legend.extend(extra)
    if decision.target_px is not None:
        legend.append(("target", YELLOW))
    legend.append((f"after frame 3: {decision.timings_ms.get('after_frame3', float('nan')):.0f} ms", GREY))
    x = 6
    for text, colour in legend:
        cv2.putText(band, text, (x, 34), cv2.FONT_HERSHEY_SIMPLEX, 0.42, colour, 1, cv2.LINE_AA)
        x += cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.42, 1)[0][0] + 12
    return np.vstack([band, img])


def write_annotation(path, frame3, decision, **options) -> pathlib.Path:
    """Write :func:`annotate` as a PNG file.

    Raises
    ------
    VisionError
        When the file cannot be written.
    """
    p = pathlib.Path(path)
    if p.suffix.lower() != ".png":
        raise ValueError(f"annotate: {p} should end in .png")
    if p.parent and not p.parent.exists():
        raise VisionError(f"{p.parent}: no such directory for the annotated image")
    ok = cv2.imwrite(str(p), annotate(frame3, decision, **options))
    if not ok:
        raise VisionError(f"{p}: cannot write the annotated image")
    return p
