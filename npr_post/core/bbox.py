"""Bounding boxes of an image's active part, as in Nuke: outside its bbox every texel of an
image holds one and the same value (a G-buffer's background; a pass's result there).

A pass whose inputs all hold their background value outside boxes B_i, that reads them at
most r texels away and does not look at the pixel's position, gives one value outside
union(B_i) grown by r: it runs inside that box grown by MARGIN more (a scissor), so that the
box's outermost texels hold that value; reads of its result are clamped to its box
(clamp-to-edge at the box), which is exact outside it, and a run's outputs get the texels
outside their box copied from its edge. Boxes are (x, y, width, height) in
texels, as GL's scissor and gl_FragCoord count them (the textures' own rows: no flip).
"""

from __future__ import annotations

import numpy as np

BBox = tuple[int, int, int, int]

# Texels a box is grown past its pass's reach. Its edge holds the background value already
# at 0: a texel r from its inputs' box reads no further in than their edge, which does (by
# induction from the G-buffer's, whose box is a pixel wider than the mesh's fragments). 1
# keeps the texels just inside the edge there too, for a clamped 2×2 textureGather.
MARGIN = 1


def grow(box: BBox, pixels: int, size: tuple[int, int]) -> BBox | None:
    """`box` grown by `pixels` on each side and cut to the image; None where that is the
    whole image (nothing to gain: the pass runs everywhere, its reads unclamped)."""
    x, y, width, height = box
    left, bottom = min(max(x - pixels, 0), size[0]), min(max(y - pixels, 0), size[1])
    right, top = max(min(x + width + pixels, size[0]), left), max(min(y + height + pixels, size[1]), bottom)
    if left == 0 and bottom == 0 and right >= size[0] and top >= size[1]:
        return None
    return left, bottom, max(right - left, 0), max(top - bottom, 0)


def edge_texels(box: BBox) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1): the first and last texel of `box`, inclusive, where reads outside it
    clamp to (an empty box reads its corner texel)."""
    x, y, width, height = box
    return x, y, x + max(width, 1) - 1, y + max(height, 1) - 1


def union(boxes) -> BBox:
    """The smallest box holding every one of `boxes` (at least one)."""
    boxes = list(boxes)
    left = min(b[0] for b in boxes)
    bottom = min(b[1] for b in boxes)
    right = max(b[0] + b[2] for b in boxes)
    top = max(b[1] + b[3] for b in boxes)
    return left, bottom, right - left, top - bottom


def downscaled(box: BBox, samples: int, size: tuple[int, int]) -> BBox | None:
    """The box, in output pixels, of a resolve of N×N samples a pixel (`size` the output's):
    each output pixel holds the mean of its samples, so those of pixels outside it are all
    outside `box`; one pixel more each side keeps its edge at the background's value."""
    x, y, width, height = box
    left, bottom = x // samples, y // samples
    right, top = -(-(x + width) // samples), -(-(y + height) // samples)
    return grow((left, bottom, right - left, top - bottom), 1, size)


def outside(box: BBox, size: tuple[int, int]) -> list[BBox]:
    """The image outside `box` as at most four non-empty strips (below, above, left, right)."""
    x, y, width, height = box
    full_width, full_height = size
    strips = [(0, 0, full_width, y), (0, y + height, full_width, full_height - y - height),
              (0, y, x, height), (x + width, y, full_width - x - width, height)]
    return [strip for strip in strips if strip[2] > 0 and strip[3] > 0]


def differing_extent(bits: np.ndarray, reference, channels: int = 1) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1), inclusive array indices, of the texels of `bits` ((H, W·channels)
    uint32: float arrays' bit patterns, so NaN and −0 compare as bits) where any channel
    differs from `reference` (one value, or a row of W·channels); None where none does."""
    differs = bits != reference
    rows = np.flatnonzero(differs.any(axis=1))
    if rows.size == 0:
        return None
    columns = np.flatnonzero(differs[rows[0]:rows[-1] + 1].any(axis=0)) // channels
    return int(columns[0]), int(rows[0]), int(columns[-1]), int(rows[-1])


def united(extents) -> tuple[int, int, int, int] | None:
    """The smallest (x0, y0, x1, y1), inclusive, holding every one of `extents` (None ones
    skipped); None where there is none."""
    extents = [extent for extent in extents if extent is not None]
    if not extents:
        return None
    x0, y0, x1, y1 = zip(*extents)
    return min(x0), min(y0), max(x1), max(y1)


def of_arrays(arrays, size: tuple[int, int], known: tuple[int, int, int, int] | None = None) -> BBox | None:
    """The bbox of images uploaded as they are: outside it each of `arrays` ((H, W) or
    (H, W, C) float32, rows = texel y) holds the value of its first texel, bit for bit (NaN
    and −0 included), and one texel more each side keeps its edge at that value; None where
    that is the whole image (a frame whose corner is on the surface, a beauty pass).

    known: (x0, y0, x1, y1), inclusive array indices, outside which every array is known to
    hold one value a channel (GBuffer.known_foreground: an autocropped file's data window,
    already tight). When the first texel lies outside it, the box is it grown by a texel,
    without a search."""
    width, height = size
    if known is not None and not (known[0] <= 0 <= known[2] and known[1] <= 0 <= known[3]):
        extent = max(known[0], 0), max(known[1], 0), min(known[2], width - 1), min(known[3], height - 1)
    else:
        extents = []
        for array in arrays:
            flat = np.ascontiguousarray(array, dtype=np.float32).reshape(height, -1).view(np.uint32)
            channels = flat.shape[1] // width
            extents.append(differing_extent(flat, np.tile(flat[0, :channels], width), channels))
        extent = united(extents)
    if extent is None or extent[3] < extent[1] or extent[2] < extent[0]:  # every texel the background's
        return grow((0, 0, 0, 0), 1, size)
    left, bottom, right, top = extent
    return grow((left, bottom, right - left + 1, top - bottom + 1), 1, size)
