"""Input checks in one place: each raises ``ValueError`` naming the parameter."""

from __future__ import annotations

import numpy as np


def check_image(image, name: str = "image", *, ndim=(2, 3)) -> np.ndarray:
    """Return ``image`` as an ndarray, or raise ``ValueError`` naming ``name``."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array, got {type(image).__name__}")
    if image.ndim not in ndim:
        raise ValueError(f"{name}: expected {' or '.join(map(str, ndim))} dimensions, got shape {image.shape}")
    if image.size == 0:
        raise ValueError(f"{name}: the image is empty")
    return image


def check_points(points, name: str = "points", *, dims: int = 2) -> np.ndarray:
    """Return ``points`` as a float array of shape (N, dims), or raise ``ValueError``."""
    arr = np.asarray(points, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != dims:
        if arr.size == 0:
            return arr.reshape(0, dims)
        raise ValueError(f"{name}: expected shape (N, {dims}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return arr


def check_range(value, name: str, lo=None, hi=None):
    """Return ``value`` when ``lo <= value <= hi``, or raise ``ValueError`` naming ``name``.

    NaN is refused too: every comparison with it is false, so it would slip through a plain check.
    """
    if value != value:
        raise ValueError(f"{name}: {value!r} is not a number")
    if lo is not None and value < lo or hi is not None and value > hi:
        raise ValueError(f"{name}: {value!r} is outside [{lo}, {hi}]")
    return value


def check_choice(value, name: str, choices):
    """Return ``value`` when it is one of ``choices``, or raise ``ValueError`` naming ``name``."""
    if value not in choices:
        raise ValueError(f"{name}: {value!r} is not one of {', '.join(map(str, choices))}")
    return value


def check_positive(value, name: str) -> float:
    """Return ``value`` as a float when it is a finite number > 0, or raise ``ValueError`` naming ``name``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: {value!r} is not a number") from None
    if not (number == number and number > 0 and number != float("inf")):
        raise ValueError(f"{name}: {value!r} must be a finite number > 0")
    return number
