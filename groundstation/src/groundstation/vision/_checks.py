"""Input checks of the vision package: each raises ``ValueError`` or ``VisionError`` naming the input.

The generic checks live in :mod:`groundstation.checks`; these are the ones only vision needs
(frames, frame sets, a file that should hold an image).
"""

from __future__ import annotations

import pathlib

import cv2
import numpy as np

from ..checks import check_image
from ..errors import VisionError


def as_gray(frame, name: str = "frame") -> np.ndarray:
    """Return ``frame`` as a 2-D uint8 grey image.

    Parameters
    ----------
    frame : ndarray, shape (H, W) or (H, W, 3) or (H, W, 4)
        A grey or BGR(A) image, uint8 or float in [0, 1].
    name : str
        The parameter name used in error messages.

    Raises
    ------
    ValueError
        Naming ``name`` when the array is not an image.
    """
    image = check_image(frame, name)
    if image.ndim == 3 and image.shape[2] not in (1, 3, 4):
        raise ValueError(f"{name}: expected 1, 3 or 4 channels, got shape {image.shape}")
    if image.dtype != np.uint8:
        if np.issubdtype(image.dtype, np.floating):
            if not np.all(np.isfinite(image)):
                raise ValueError(f"{name}: contains NaN or infinite values")
            image = np.clip(image * 255.0 + 0.5, 0, 255).astype(np.uint8)
        elif np.issubdtype(image.dtype, np.integer):
            image = np.clip(image, 0, 255).astype(np.uint8)
        else:
            raise ValueError(f"{name}: unsupported dtype {image.dtype}")
    if image.ndim == 3:
        if image.shape[2] == 1:
            image = image[:, :, 0]
        elif image.shape[2] == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        else:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    if min(image.shape) < 16:
        raise ValueError(f"{name}: image of shape {image.shape} is too small to analyse (min 16x16)")
    return np.ascontiguousarray(image)


def read_frame(path) -> np.ndarray:
    """Read an image file as a BGR uint8 array, or raise ``VisionError`` saying why not."""
    p = pathlib.Path(path)
    if not p.exists():
        raise VisionError(f"{p}: no such file")
    if p.is_dir():
        raise VisionError(f"{p}: is a directory, expected an image file")
    image = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if image is None:
        raise VisionError(f"{p}: cannot be read as an image (unknown format or corrupt file)")
    return image
