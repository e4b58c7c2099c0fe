"""Seeded 3D gradient noise, the CPU twin of shaders/noise.glsl (same hash, same gradients)."""

from __future__ import annotations

import numpy as np

from npr_post.nodes._math import F32, mix

GRADIENTS = np.array([
    [1, 1, 0], [-1, 1, 0], [1, -1, 0], [-1, -1, 0],
    [1, 0, 1], [-1, 0, 1], [1, 0, -1], [-1, 0, -1],
    [0, 1, 1], [0, -1, 1], [0, 1, -1], [0, -1, -1]], dtype=F32)


def hash3(cell: np.ndarray, seed: int) -> np.ndarray:
    """uint32 hash of integer lattice points (..., 3): wrapping multiplies, as in GLSL."""
    u = cell.astype(np.int32).view(np.uint32)
    with np.errstate(over="ignore"):  # uint32 arithmetic wraps, as in GLSL
        h = (np.uint32(seed) * np.uint32(0x9E3779B9)) ^ (u[..., 0] * np.uint32(0x85EBCA6B)) \
            ^ (u[..., 1] * np.uint32(0xC2B2AE35)) ^ (u[..., 2] * np.uint32(0x27D4EB2F))
        h ^= h >> np.uint32(16)
        h *= np.uint32(0x7FEB352D)
        h ^= h >> np.uint32(15)
        h *= np.uint32(0x846CA68B)
        h ^= h >> np.uint32(16)
    return h


def _lattice(p):
    """(cell, f, u) of points p, bounded to ±1e6: the integer cell, the fraction within it and
    its quintic fade 6f⁵ − 15f⁴ + 10f³ (Perlin's improved noise)."""
    p = np.clip(np.asarray(p, dtype=F32), F32(-1e6), F32(1e6))
    i = np.floor(p)
    f = (p - i).astype(F32)
    return i.astype(np.int32), f, f * f * f * (f * (f * F32(6) - F32(15)) + F32(10))


def gradient_noise(p: np.ndarray, seed: int) -> np.ndarray:
    """Noise at points p (..., 3), about [−1, 1]."""
    with np.errstate(over="ignore"):
        cell, f, u = _lattice(p)

        def corner(dx, dy, dz):
            offset = np.array([dx, dy, dz], dtype=np.int32)
            g = GRADIENTS[hash3(cell + offset, seed) % np.uint32(12)]
            return np.sum(g * (f - offset.astype(F32)), axis=-1)

        x00 = mix(corner(0, 0, 0), corner(1, 0, 0), u[..., 0])
        x10 = mix(corner(0, 1, 0), corner(1, 1, 0), u[..., 0])
        x01 = mix(corner(0, 0, 1), corner(1, 0, 1), u[..., 0])
        x11 = mix(corner(0, 1, 1), corner(1, 1, 1), u[..., 0])
        return mix(mix(x00, x10, u[..., 1]), mix(x01, x11, u[..., 1]), u[..., 2]).astype(F32)


# 2D gradients: the four axes and the four diagonals, unit length.
DIAGONAL = F32(0.70710678)
GRADIENTS_2D = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [DIAGONAL, DIAGONAL], [-DIAGONAL, DIAGONAL],
                         [DIAGONAL, -DIAGONAL], [-DIAGONAL, -DIAGONAL]], dtype=F32)
SCALE_2D = F32(1.41421356)  # unit gradients reach about ±1/√2 in 2D: scaled to about [−1, 1]


def gradient_noise_2d(p: np.ndarray, plane: int, seed: int) -> np.ndarray:
    """2D noise at points p (..., 2), about [−1, 1]; `plane` picks one of many independent
    fields (it is the hash's third coordinate). Half the cost of the 3D noise."""
    with np.errstate(over="ignore"):
        cell, f, u = _lattice(p)

        def corner(dx, dy):
            offset = np.array([dx, dy], dtype=np.int32)
            at = cell + offset
            lattice = np.stack([at[..., 0], at[..., 1], np.full_like(at[..., 0], plane)], axis=-1)
            g = GRADIENTS_2D[hash3(lattice, seed) % np.uint32(8)]
            return np.sum(g * (f - offset.astype(F32)), axis=-1)

        bottom = mix(corner(0, 0), corner(1, 0), u[..., 0])
        top = mix(corner(0, 1), corner(1, 1), u[..., 0])
        return (SCALE_2D * mix(bottom, top, u[..., 1])).astype(F32)
