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
CHUNK_SAMPLES = 1_000_000  # samples made at once (memory: about 100 bytes each)
NEAR_W = 1e-6  # clip-space w below which a point is at or behind the eye


def crease_segments(positions: np.ndarray, faces: np.ndarray, angle: float = DEFAULT_ANGLE) -> np.ndarray:
    """(E, 2, 3) float64 end points of the edges whose two faces' normals are more than
    `angle` degrees apart; vertices at the same position count as one (hard edges and UV
    seams split them), so an edge between split faces is found too. A face of no area (a
    sliver) has no normal and makes no crease."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(positions, np.float64), np.asarray(faces, np.int64), process=True)
    if len(mesh.face_adjacency) == 0:
        return np.zeros((0, 2, 3))
    scale = float(np.ptp(mesh.vertices, axis=0).max()) if len(mesh.vertices) else 0.0
    solid = mesh.area_faces > 1e-12 * scale * scale
    creased = (mesh.face_adjacency_angles > math.radians(angle)) & solid[mesh.face_adjacency].all(axis=1)
    return mesh.vertices[mesh.face_adjacency_edges[creased]]


def _clip_to_view(clip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t0, t1) per segment of clip-space end points (E, 2, 4): the part of each inside the view
    (w ≥ NEAR_W, |x| ≤ w, |y| ≤ w), Liang–Barsky in homogeneous coordinates; t0 > t1 where
    none is."""
    start, delta = clip[:, 0], clip[:, 1] - clip[:, 0]
    t0, t1 = np.zeros(len(clip)), np.ones(len(clip))
    # Each plane keeps f(t) = f0 + t·df ≥ 0.
    for f0, df in ((start[:, 3] - NEAR_W, delta[:, 3]),
                   (start[:, 3] - start[:, 0], delta[:, 3] - delta[:, 0]),
                   (start[:, 3] + start[:, 0], delta[:, 3] + delta[:, 0]),
                   (start[:, 3] - start[:, 1], delta[:, 3] - delta[:, 1]),
                   (start[:, 3] + start[:, 1], delta[:, 3] + delta[:, 1])):
        with np.errstate(divide="ignore", invalid="ignore"):
            cross = -f0 / df
        entering, leaving = df > 0, df < 0
        t0 = np.where(entering, np.maximum(t0, cross), t0)
        t1 = np.where(leaving, np.minimum(t1, cross), t1)
        t1 = np.where((df == 0) & (f0 < 0), -1.0, t1)  # parallel to the plane and outside it
    return t0, t1


def draw_visible_creases(segments: np.ndarray, world_to_camera: np.ndarray, world_to_ndc: np.ndarray,
                         depth: np.ndarray, coverage: np.ndarray) -> np.ndarray:
    """(H, W) float32: 1 on the pixels the visible parts of `segments` cross, else 0. depth:
    the G-buffer's planar depth (−z in camera space), coverage its 0/1 coverage. Each segment
    is clipped to the view and sampled every half pixel on screen (perspective-correct, so a
    receding edge is as dense at its near end as at its far end)."""
    height, width = depth.shape
    drawing = np.zeros((height, width), np.float32)
    segments = np.asarray(segments, np.float64)
    segments = segments[np.isfinite(segments).all(axis=(1, 2))]
    if len(segments) == 0:
        return drawing
    to_ndc = np.asarray(world_to_ndc, np.float64)
    to_camera = np.asarray(world_to_camera, np.float64)
    ends = np.concatenate([segments, np.ones(segments.shape[:2] + (1,))], axis=-1)  # (E, 2, 4)
    clip = ends @ to_ndc.T
    t0, t1 = _clip_to_view(clip)
    kept = t1 > t0
    along = np.stack([t0[kept], t1[kept]], axis=-1)[..., None]  # (E, 2, 1)
    ends = ends[kept, 0][:, None] + (ends[kept, 1] - ends[kept, 0])[:, None] * along
    if len(ends) == 0:
        return drawing
    clip = ends @ to_ndc.T
    w = clip[..., 3]  # ≥ NEAR_W after clipping
    pixels = np.stack([(clip[..., 0] / w * 0.5 + 0.5) * width, (-clip[..., 1] / w * 0.5 + 0.5) * height], axis=-1)
    length = np.linalg.norm(pixels[:, 1] - pixels[:, 0], axis=-1)  # inside the view: at most its diagonal
    counts = np.ceil(2.0 * length).astype(np.int64) + 1  # a sample every half pixel, both ends
    # The deepest covered depth of each 3×3 neighbourhood: a sample in front of it is visible.
    covered_depth = np.where(coverage > 0, depth, -np.inf)
    padded = np.pad(covered_depth, 1, constant_values=-np.inf)
    deepest = np.max([padded[1 + dy:1 + dy + height, 1 + dx:1 + dx + width]
                      for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
    # Chunks of whole segments, about CHUNK_SAMPLES samples each (at least one segment).
    total = np.cumsum(counts)
    first = 0
    while first < len(counts):
        done = total[first - 1] if first else 0
        last = max(int(np.searchsorted(total, done + CHUNK_SAMPLES, side="right")), first + 1)
        part, n = slice(first, last), counts[first:last]
        first = last
        edge = np.repeat(np.arange(len(n)), n)
        s = (np.arange(n.sum()) - (np.cumsum(n) - n)[edge]) / np.maximum(n[edge] - 1, 1)  # even on screen
        w0, w1 = w[part][edge, 0], w[part][edge, 1]
        t = s * w0 / ((1.0 - s) * w1 + s * w0)  # the world parameter of screen parameter s
        points = ends[part][edge, 0] + (ends[part][edge, 1] - ends[part][edge, 0]) * t[:, None]
        sample_clip = points @ to_ndc.T
        sample_depth = -(points @ to_camera[2])
        col = np.floor((sample_clip[:, 0] / sample_clip[:, 3] * 0.5 + 0.5) * width).astype(np.int64)
        row = np.floor((-sample_clip[:, 1] / sample_clip[:, 3] * 0.5 + 0.5) * height).astype(np.int64)
        col, row = np.clip(col, 0, width - 1), np.clip(row, 0, height - 1)  # the view's own edge
        visible = sample_depth <= deepest[row, col] * (1.0 + DEPTH_MARGIN)
        drawing[row[visible], col[visible]] = 1.0
    return drawing
