"""GLSL's built-ins in numpy, float32 throughout, for the CPU twins."""

from __future__ import annotations

import numpy as np

F32 = np.float32


def finite(x: np.ndarray) -> np.ndarray:
    """NaN → 0, like npr_finite in shaders/common.glsl (Inf is left to clamp)."""
    x = np.asarray(x, dtype=F32)
    return np.where(np.isnan(x), F32(0), x)


def clamp(x, lo, hi):
    return np.minimum(np.maximum(x, F32(lo)), F32(hi)).astype(F32)


def fract(x):
    return (x - np.floor(x)).astype(F32)


def smoothstep(edge0, edge1, x):
    t = clamp((x - F32(edge0)) / F32(edge1 - edge0), 0.0, 1.0)
    return (t * t * (F32(3) - F32(2) * t)).astype(F32)


def mix(a, b, t):
    return (a * (F32(1) - t) + b * t).astype(F32)


def fwidth(s: np.ndarray) -> np.ndarray:
    """|dFdx s| + |dFdy s| with GL's fine derivatives: differences inside each 2×2 pixel quad.

    Quads start at even columns and rows. An odd trailing column or row pairs with a
    helper pixel outside the image, whose texture reads clamp to the edge: difference 0.
    """
    height, width = s.shape
    pad_w, pad_h = width % 2, height % 2
    padded = np.pad(s, ((0, pad_h), (0, pad_w)), mode="edge") if (pad_w or pad_h) else s
    dx = padded[:, 1::2] - padded[:, 0::2]
    dy = padded[1::2, :] - padded[0::2, :]
    dx = np.repeat(dx, 2, axis=1)[:height, :width]
    dy = np.repeat(dy, 2, axis=0)[:height, :width]
    return (np.abs(dx) + np.abs(dy)).astype(F32)


def premultiply(rgb: np.ndarray, coverage: np.ndarray) -> np.ndarray:
    """(H, W, 3) colour and (H, W) coverage → premultiplied RGBA: (rgb·a, a), a = clamp(coverage, 0, 1).
    Like npr_premultiply in shaders/common.glsl; colour is kept finite first (Inf·0 would be NaN)."""
    a = clamp(finite(coverage), 0.0, 1.0)[..., None]
    return np.concatenate([clamp(finite(rgb), -1e30, 1e30) * a, a], axis=-1).astype(F32)


def opencv():
    """OpenCV, imported when a twin first runs: loading the node registry (to validate a
    pipeline before any image work) must not pay for it."""
    import cv2

    return cv2
