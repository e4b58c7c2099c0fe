"""Edge adjacency of a triangle mesh: which faces meet at each edge (pure numpy).

The silhouette pass draws an edge where a front face meets a back face, so it needs,
for every edge, the two faces on either side; the G-buffer pass culls back faces only
for solids, so it needs to know whether every edge has exactly two faces. One build
answers both, once per mesh upload, in O(F log F) vectorised numpy (about 20 ms for
100k triangles and 0.3 s for 1M on a 2-core machine: one sort of the 3F half-edges
does most of it).

Edges join *welded* vertices: vertices of one object at the same position (up to a
grid 2^-20 of the mesh's size, see `weld`) count as one, so UV and normal seams, which
split vertices, do not turn into open boundaries. Each edge becomes records of four
vertex indices into the mesh's own vertex arrays, (c, a, b, d) in GL_LINES_ADJACENCY's
order:

    a → b   the edge, in the winding of the face (a, b, c)
    d       the third vertex of the other face, (b, a, d)

- an edge with exactly two faces that wind it in opposite directions (the usual,
  consistently oriented manifold edge): one record (c, a, b, d);
- every other edge — an open boundary (one face), a non-manifold edge (three or
  more faces) or two faces that wind it the same way — gives one record per face,
  (c, a, b, a): d = a makes the other "face" degenerate, which the shader counts as
  front-facing (as the brute-force pass counts an edge-on face), so the edge is drawn
  exactly when its own face is back-facing. That is the brute-force pass's rule for
  such edges, face by face: the union over a non-manifold edge's faces is "drawn when
  any of its faces is back-facing". (d = c instead would draw every open boundary
  from both sides, as Freestyle's border lines: lines the brute force never drew.)

`closed` says that culling back faces cannot hide anything seen from outside the
mesh: no record of the second kind (a watertight, consistently oriented surface)
and every object's signed volume positive (outward winding; an inside-out object
would show its far side when culled). Slivers — faces with two corners welded
together — take no part (see `edge_adjacency`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Welding grid, relative to the bounding box's largest extent.
WELD_GRID = 2.0 ** -20
# An odd 64-bit multiplier (Fibonacci hashing): key → key · M mod 2^64 is a bijection
# whose top bits are well mixed.
_MIX = np.uint64(0x9E3779B97F4A7C15)


@dataclass(frozen=True)
class EdgeAdjacency:
    """records (E, 4) uint32: (c, a, b, d) per edge record, the first `paired` joining two
    faces, the other `single` standing for one face each (boundary, non-manifold or
    inconsistently wound edges); closed: back faces may be culled (see the module's doc);
    bounds: (centre (3,), radius) of the sphere around the vertices the faces use, centred
    on their bounding box (`Mesh.bounding_sphere`)."""

    records: np.ndarray
    closed: bool
    paired: int
    single: int
    bounds: tuple


def weld(positions: np.ndarray, object_id: np.ndarray | None = None) -> np.ndarray:
    """(V,) int64 labels, equal for vertices welded together.

    Vertices weld when they belong to the same object and their positions round to the
    same point of a grid of step 2^-20 × the bounding box's largest extent (a few float32
    steps there), the grid's origin at 0: seams split vertices bit-identically or nearly
    (a float32 UV sphere's seam copies differ by sin(2π) ≈ 1.7e-7, and rounding about 0
    keeps such near-zeros together), and points that close are one point at any image
    size. Two vertices either side of a rounding boundary stay apart; that costs a false
    boundary, which only keeps the mesh from counting as closed.
    """
    columns = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 3).T)
    if columns.shape[1] == 0:
        return np.zeros(0, dtype=np.int64)
    extent = float((columns.max(axis=1) - columns.min(axis=1)).max())
    return _weld(columns, extent, object_id)


def _weld(columns: np.ndarray, extent: float, object_id: np.ndarray | None) -> np.ndarray:
    """weld() on (3, V) contiguous coordinates."""
    count = columns.shape[1]
    step = extent * WELD_GRID if extent > 0 else 1.0
    digits = list(np.rint(columns / step).astype(np.int64))
    if object_id is not None:
        ids = np.rint(np.asarray(object_id, dtype=np.float64).reshape(-1)).astype(np.int64)
        if ids.min() != ids.max():
            digits.insert(0, ids)
    # The grid point (and object) as one integer, when it fits in 63 bits.
    key, capacity = np.zeros(count, dtype=np.int64), 1
    for digit in digits:
        low, span = int(digit.min()), int(digit.max() - digit.min()) + 1
        capacity *= span
        if capacity >= 2 ** 63:
            break
        key = key * span + (digit - low)
    else:
        # Grouped by the key's hash with the vertex index packed into the low bits: one
        # plain sort (several times faster than an argsort); a collision of the truncated
        # hash is caught below and grouped exactly instead.
        index_bits = max(int(count - 1).bit_length(), 1)
        hashed = (key.view(np.uint64) * _MIX) >> np.uint64(index_bits + 1)
        packed = np.sort((hashed << np.uint64(index_bits) | np.arange(count, dtype=np.uint64)).view(np.int64))
        index = packed & ((1 << index_bits) - 1)
        starts = np.r_[True, (packed[1:] >> index_bits) != (packed[:-1] >> index_bits)]
        group = np.cumsum(starts) - 1
        labels = np.empty(count, dtype=np.int64)
        labels[index] = group
        if (key[index[starts]][labels] == key).all():
            return labels
        return np.unique(key, return_inverse=True)[1].reshape(-1)
    # Far-flung coordinates: an exact lexicographic grouping.
    order = np.lexsort(digits[::-1])
    ordered = np.stack(digits)[:, order]
    starts = np.r_[True, (ordered[:, 1:] != ordered[:, :-1]).any(axis=0)]
    labels = np.empty(count, dtype=np.int64)
    labels[order] = np.cumsum(starts) - 1
    return labels


def edge_adjacency(positions: np.ndarray, faces: np.ndarray, object_id: np.ndarray | None = None) -> EdgeAdjacency:
    """The edge records and closedness of a mesh: positions (V, 3), faces (F, 3) indices,
    object_id (V,) optional (vertices of different objects never weld)."""
    faces = np.asarray(faces).reshape(-1, 3)
    columns = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 3).T)  # (3, V)
    if columns.shape[1] == 0 or len(faces) == 0:
        return EdgeAdjacency(np.zeros((0, 4), dtype=np.uint32), False, 0, 0, (np.zeros(3), 0.0))
    corners = [np.ascontiguousarray(faces[:, i], dtype=np.intp) for i in range(3)]
    # The bounding sphere of the vertices the faces use, as `Mesh.bounding_sphere` frames it.
    used = np.zeros(columns.shape[1], dtype=bool)
    for corner in corners:
        used[corner] = True
    unused = ~used
    used = columns if not unused.any() else columns[:, used]
    lo, hi = used.min(axis=1), used.max(axis=1)
    centre = (lo + hi) / 2
    radius = float(np.sqrt(((used - centre[:, None]) ** 2).sum(axis=0).max()))
    if unused.any():  # unchecked by the mesh loader (they may be NaN) and welded to nothing used
        columns = columns.copy()
        columns[:, unused] = centre[:, None]
    about_centre = columns - centre[:, None]
    labels = _weld(columns, float((hi - lo).max()), object_id)
    welded = [np.take(labels, corner) for corner in corners]
    # A face with two corners welded together is a sliver under the welding grid (a UV
    # sphere's pole triangles): it bounds nothing, and its edges would lie on its
    # neighbours' edges as third faces. It takes no part in the adjacency.
    sliver = (welded[0] == welded[1]) | (welded[1] == welded[2]) | (welded[2] == welded[0])
    if sliver.any():
        corners, welded = [c[~sliver] for c in corners], [w[~sliver] for w in welded]
    # Half-edge h = i F + f runs from corner i of face f to corner i + 1. Its key: the
    # undirected edge (lo, hi), then one bit for its direction (start > end), then h in the
    # low bits, so that one plain sort (several times faster than an argsort) groups the
    # half-edges of each edge and orders the two directions within a group.
    start, end = np.concatenate(welded), np.concatenate(welded[1:] + welded[:1])
    key = (np.minimum(start, end) * (int(labels.max()) + 1) + np.maximum(start, end)) * 2 + (start > end)
    half_count = len(key)
    half_bits = max(int(half_count - 1).bit_length(), 1)
    if int(key.max()).bit_length() + half_bits <= 63:
        packed = np.sort(key << half_bits | np.arange(half_count, dtype=np.int64))
        order, key = packed & ((1 << half_bits) - 1), packed >> half_bits
    else:
        order = np.argsort(key, kind="stable")
        key = key[order]
    edge = key >> 1
    new = np.r_[True, edge[1:] != edge[:-1], True]
    starts = np.flatnonzero(new[:-1])
    counts = np.diff(np.flatnonzero(new))
    # Exactly two faces, winding the edge in opposite directions (direction bits 0 then 1):
    # one record.
    two = starts[counts == 2]
    two = two[(key[two] & 1) != (key[two + 1] & 1)]
    in_pair = np.zeros(half_count, dtype=bool)
    in_pair[two] = True
    in_pair[two + 1] = True
    first, second = order[two], order[two + 1]
    # Everything else: one record per face, its neighbour left out (d = a).
    lone = order[~in_pair]
    half_a = np.concatenate(corners)
    half_b = np.concatenate(corners[1:] + corners[:1])
    half_c = np.concatenate(corners[2:] + corners[:2])
    paired = len(first)
    records = np.empty((4, paired + len(lone)), dtype=np.uint32)  # transposed below
    records[:, :paired] = [np.take(half_c, first), np.take(half_a, first), np.take(half_b, first),
                           np.take(half_c, second)]
    if len(lone):
        a = np.take(half_a, lone)
        records[:, paired:] = [np.take(half_c, lone), a, np.take(half_b, lone), a]
    closed = len(lone) == 0 and len(corners[0]) > 0 and _outward(about_centre, corners, object_id)
    return EdgeAdjacency(np.ascontiguousarray(records.T), bool(closed), paired, len(lone), (centre, radius))


def _outward(about_centre: np.ndarray, corners: list, object_id: np.ndarray | None) -> bool:
    """Whether every object's signed volume is positive (counter-clockwise faces seen from
    outside). By the divergence theorem with the field (0, 0, z), the volume is
    Σ_faces (z0 + z1 + z2) / 3 · A_z, A_z = ((x1 − x0)(y2 − y0) − (x2 − x0)(y1 − y0)) / 2
    the face's area projected on the xy plane. about_centre: (3, V) positions about the
    bounding box's centre, so that far-off meshes keep their precision (float32 terms,
    a float64 sum: the sign of a solid's volume is not a matter of rounding); corners:
    the faces' three corner index arrays."""
    x, y, z = ([np.take(axis, corner) for corner in corners] for axis in about_centre.astype(np.float32))
    volume = (z[0] + z[1] + z[2]) * ((x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0]))
    if object_id is None:
        return bool(volume.sum(dtype=np.float64) > 0)
    ids = np.rint(np.take(np.asarray(object_id, dtype=np.float64).reshape(-1), corners[0])).astype(np.int64)
    if ids.min() == ids.max():
        return bool(volume.sum(dtype=np.float64) > 0)
    ids -= ids.min()
    return bool((np.bincount(ids, weights=volume)[np.unique(ids)] > 0).all())


class ContourCandidates:
    """Which edge records may be contour edges for a camera: a superset, cheap on the CPU.

    The silhouette pass's edge test (shaders/silhouette.vert) decides, for every record, from
    the signs of its two faces' screen-space areas. For vertices in front of the eye that sign
    is the side of the face's plane the eye is on: s = n·(eye − a), n = (b − a) × (c − a) for
    the face (a, b, c) (and n·v, v toward the viewer, in orthographic). A record is kept when
    its two signs differ, or when either |s| is under MARGIN of |n|·(the eye's farthest distance
    to the mesh) — a face within about 0.06° of edge-on, whose float32 screen area may come out
    either way; a boundary record's degenerate face (d = a: n = 0) always is. The GPU test then
    runs on the kept records only and decides exactly as it did on all of them, so the image is
    the same. The planes are computed once, in float64 (80 bytes a record)."""

    MARGIN = 1e-3

    def __init__(self, positions: np.ndarray, records: np.ndarray, bounds: tuple):
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        c, a, b, d = (p[records[:, i]] for i in range(4))
        normals = [np.cross(b - a, c - a), np.cross(a - b, d - b)]
        self.offsets = [np.einsum("ij,ij->i", normals[0], a), np.einsum("ij,ij->i", normals[1], b)]
        self.margins = [self.MARGIN * np.sqrt(np.einsum("ij,ij->i", n, n)) for n in normals]
        self.normals = [tuple(np.ascontiguousarray(n[:, i]) for i in range(3)) for n in normals]  # columns
        self.centre, self.radius = np.asarray(bounds[0], dtype=np.float64), float(bounds[1])
        # Per-frame scratch (the two signs, a product), so a frame allocates only its masks; one
        # caller at a time (the GL thread).
        self._signs = [np.empty(len(records)), np.empty(len(records))]
        self._scratch = np.empty(len(records))

    def __call__(self, world_to_camera: np.ndarray, orthographic: bool) -> np.ndarray | None:
        """Indices (int64, ascending) of the records that may be contour edges; None when some
        vertex may lie at or behind the eye plane (where the test's signs are not the planes')."""
        world_to_camera = np.asarray(world_to_camera, dtype=np.float64)
        rotation, translation = world_to_camera[:3, :3], world_to_camera[:3, 3]
        if not orthographic and -(rotation @ self.centre + translation)[2] <= self.radius * 1.01:
            return None
        # n·x as three scaled columns, not `n @ x`: a matrix product goes to BLAS, whose threads
        # then spin for a while and took the cores from llvmpipe's next pass (the gradients'
        # 42 → 67 ms at 1M triangles, hand-timed with the executor's per-pass timings).
        signs, scratch = self._signs, self._scratch
        if orthographic:  # the camera's +z, toward the viewer, in world space
            point, reach = rotation.T @ np.array([0.0, 0.0, 1.0]), 1.0
        else:
            point = -rotation.T @ translation  # the eye
            reach = float(np.linalg.norm(point - self.centre)) + self.radius
        for n, k, s in zip(self.normals, self.offsets, signs):
            _dot_into(n, point, s, scratch)
            if not orthographic:
                s -= k
        keep = (signs[0] < 0) != (signs[1] < 0)
        for s, m in zip(signs, self.margins):
            np.abs(s, out=s)
            np.multiply(m, reach, out=scratch)
            keep |= s <= scratch
        return np.flatnonzero(keep)


def _dot_into(columns: tuple, x: np.ndarray, out: np.ndarray, scratch: np.ndarray) -> None:
    """out = Σ columns[i]·x[i], (R,) dot products with one vector, by numpy's own loops, in place."""
    np.multiply(columns[0], x[0], out=out)
    for column, value in zip(columns[1:], x[1:]):
        np.multiply(column, value, out=scratch)
        out += scratch
