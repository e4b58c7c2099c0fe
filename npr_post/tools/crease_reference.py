"""tune's `silhouette+creases` reference: the mesh's crease edges as the camera sees them.

A crease is an edge between two faces whose normals differ by more than an angle (the
dihedral angle's supplement: 0° for a flat pair). Each is sampled every half pixel on screen;
a sample counts where nothing lies in front of it, i.e. its planar depth is at most the
G-buffer's deepest covered depth among the 3×3 pixels around it (an edge lies between pixel
centres, so its own pixel may hold either face's depth or the farther one's), plus a
relative margin. The drawing is one pixel wide, like the silhouette reference it joins.
"""

from __future__ import annotations

import math

import numpy as np

DEFAULT_ANGLE = 40.0  # degrees between face normals; --crease-angle overrides it
DEPTH_MARGIN = 2e-3  # relative: a sample this much behind the surface still counts as on it
MAX_SAMPLES = 20_000_000  # samples over all edges, at most (a 1-px drawing never needs more)


def crease_segments(positions: np.ndarray, faces: np.ndarray, angle: float = DEFAULT_ANGLE) -> np.ndarray:
    """(E, 2, 3) float64 end points of the edges whose two faces' normals are more than
    `angle` degrees apart; vertices at the same position count as one (hard edges and UV
    seams split them), so an edge between split faces is found too."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(positions, np.float64), np.asarray(faces, np.int64), process=True)
    if len(mesh.face_adjacency) == 0:
        return np.zeros((0, 2, 3))
    creased = mesh.face_adjacency_angles > math.radians(angle)
    return mesh.vertices[mesh.face_adjacency_edges[creased]]


def draw_visible_creases(segments: np.ndarray, world_to_camera: np.ndarray, world_to_ndc: np.ndarray,
                         depth: np.ndarray, coverage: np.ndarray) -> np.ndarray:
    """(H, W) float32: 1 on the pixels the visible parts of `segments` cross, else 0. depth:
    the G-buffer's planar depth (−z in camera space), coverage its 0/1 coverage."""
    height, width = depth.shape
    drawing = np.zeros((height, width), np.float32)
    if len(segments) == 0:
        return drawing
    ends = np.concatenate([segments, np.ones(segments.shape[:2] + (1,))], axis=-1)  # (E, 2, 4)
    clip = ends @ np.asarray(world_to_ndc, np.float64).T
    w = clip[..., 3]
    in_front = (w > 1e-9).all(axis=1)  # an edge crossing the eye plane is left out (it is off screen)
    ends, clip, w = ends[in_front], clip[in_front], w[in_front]
    pixels = np.stack([(clip[..., 0] / w * 0.5 + 0.5) * width, (-clip[..., 1] / w * 0.5 + 0.5) * height], axis=-1)
    length = np.linalg.norm(pixels[:, 1] - pixels[:, 0], axis=-1)
    length = np.where(np.isfinite(length), np.minimum(length, 4.0 * (width + height)), 0.0)
    counts = np.ceil(2.0 * length).astype(np.int64) + 1  # a sample every half pixel, both ends
    if counts.sum() > MAX_SAMPLES:
        counts = np.maximum((counts * (MAX_SAMPLES / counts.sum())).astype(np.int64), 2)
    edge = np.repeat(np.arange(len(counts)), counts)
    first = np.cumsum(counts) - counts
    t = (np.arange(counts.sum()) - first[edge]) / np.maximum(counts[edge] - 1, 1)
    points = ends[edge, 0] + (ends[edge, 1] - ends[edge, 0]) * t[:, None]  # world, homogeneous
    sample_clip = points @ np.asarray(world_to_ndc, np.float64).T
    sample_depth = -(points @ np.asarray(world_to_camera, np.float64).T)[:, 2]
    col = np.floor((sample_clip[:, 0] / sample_clip[:, 3] * 0.5 + 0.5) * width).astype(np.int64)
    row = np.floor((-sample_clip[:, 1] / sample_clip[:, 3] * 0.5 + 0.5) * height).astype(np.int64)
    on_screen = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    col, row, sample_depth = col[on_screen], row[on_screen], sample_depth[on_screen]
    # The deepest covered depth of each 3×3 neighbourhood: a sample in front of it is visible.
    covered_depth = np.where(coverage > 0, depth, -np.inf)
    padded = np.pad(covered_depth, 1, constant_values=-np.inf)
    deepest = np.max([padded[1 + dy:1 + dy + height, 1 + dx:1 + dx + width]
                      for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
    visible = sample_depth <= deepest[row, col] * (1.0 + DEPTH_MARGIN)
    drawing[row[visible], col[visible]] = 1.0
    return drawing
