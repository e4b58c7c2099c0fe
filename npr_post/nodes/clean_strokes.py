"""clean_strokes: removes the specks and short dashes of a line map, keeping every stroke at least
min_length long, and optionally smooths toothed and stair-stepped lines.

    stroke = an 8-connected component of the ink: the pixels whose coverage is above
             min(ink_level, ½·the map's highest coverage) (ink_level 0.25: what reads as a mark;
             the second keeps a map of lines all under 2·ink_level px wide, a small image's,
             from being all fringe), so a speck joined to a line by a faint haze is a speck,
             not part of the line
    length = the diagonal of the stroke's bounding box, in pixels: √(w² + h²), how far it reaches
    L      = min_length · H / 480 pixels (the line widths' convention: a look keeps its
             proportions at any size); 0: every stroke is kept
    keep   = 1 on the ink of strokes with length ≥ L, else 0 on ink; a fainter covered pixel (an
             anti-aliased or soft-threshold fringe, a haze) that is within r = max(1, round(H/480)) px
             (chessboard) of removed ink and not of kept ink is 0 (a removed speck takes its
             fringe along); the other fainter pixels keep 1 where they are 8-connected to kept
             ink through pixels that keep 1 (a kept line keeps its haze) or, with no ink, form a
             faint stroke at least L long themselves, else 0. So every 8-connected component of
             what is left is at least L long.
    smooth = with smooth > 0, a grey-scale opening (the minimum, then the maximum, over a disc of
             radius ρ = smooth · H / 480 px, OpenCV's elliptic kernel of 2·round(ρ) + 1 px) of the
             kept lines: teeth and stair steps narrower than the disc go, lines wider than it keep
             their shape (a line narrower than the disc goes too: keep ρ under half the width)
    keep  ·= opened / lines where lines > 0 (the opening never adds coverage, so this is ≤ 1)
    edges  = lines · keep;  edge_type = line_type · keep

Connected components have no per-pixel form a fragment shader could evaluate in a few passes
(a label crosses the image in as many steps as the stroke is long), so the first pass runs on
the host: `lines` is read back (one float per pixel), OpenCV labels the ink and the covered
pixels, and the keep mask goes up again; the second pass applies it on the GPU, where the
composite after it joins. Measured with benchmarks/bench_nodes.py. The CPU twin is the same
labelling; the tests check it against SciPy's.
"""

from __future__ import annotations

import numpy as np

from npr_post.core.units import REFERENCE_HEIGHT
from npr_post.graph.node_types import NodeType, Param, Socket, Stage, Tolerance
from npr_post.nodes._math import F32, clamp, finite, opencv
from npr_post.nodes._sockets import LINE_OUTPUTS


def min_length_pixels(params, height: int) -> float:
    return float(params["min_length"]) * height / REFERENCE_HEIGHT


def fringe_reach(height: int) -> int:
    """r: how far (pixels) a stroke's anti-aliased fringe reaches past its ink: H / 480 rounded, at least 1."""
    return max(1, round(height / REFERENCE_HEIGHT))


def smooth_kernel(params, height: int) -> int:
    """The opening's kernel size in pixels, 2·round(ρ) + 1 (1: no smoothing)."""
    return 2 * round(float(params["smooth"]) * height / REFERENCE_HEIGHT) + 1


def keep_mask(inputs, params, frame) -> dict:
    """Host pass: the factor each pixel's lines are kept at, (H, W) float32: 1 on the strokes at
    least L long, 0 elsewhere, times the opening's share where smooth > 0."""
    lines = np.asarray(inputs["lines"], dtype=F32)
    keep = stroke_mask(lines, params, frame.height)
    size = smooth_kernel(params, frame.height)
    if size > 1:
        cv2 = opencv()
        kept = clamp(finite(lines), 0.0, 1.0) * keep
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        opened = cv2.morphologyEx(kept, cv2.MORPH_OPEN, disc, borderType=cv2.BORDER_REPLICATE)
        keep = np.where(kept > 0, opened / np.where(kept > 0, kept, F32(1)), F32(0)).astype(F32)
    return {"keep": keep}


def stroke_mask(lines: np.ndarray, params, height: int) -> np.ndarray:
    """1 on the strokes at least L long, 0 elsewhere (no line included), (H, W) float32."""
    shortest = min_length_pixels(params, height)
    covered = lines > 0  # (NaN is not)
    if shortest <= 0:
        return covered.astype(F32)
    cv2 = opencv()
    # clamp(finite(x), 0, 1) > level exactly: NaN is no ink, +Inf is. Lines all thinner than
    # 2·ink_level px (a small image: 2 × 100/480 = 0.42 px lines cover 0.21) would be all fringe,
    # so the level is at most half the map's highest coverage.
    level = F32(params["ink_level"])
    if not (lines > 2 * level).any():  # (the usual map has full-coverage lines: no scan for the highest)
        highest = float(np.nanmax(np.minimum(lines, F32(1)), initial=0.0))
        level = F32(min(float(level), 0.5 * highest))
    ink = lines > level
    _, labels, stats, _ = cv2.connectedComponentsWithStats(ink.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    box_w, box_h = stats[:, cv2.CC_STAT_WIDTH].astype(np.float64), stats[:, cv2.CC_STAT_HEIGHT].astype(np.float64)
    long_enough = np.hypot(box_w, box_h) >= shortest
    long_enough[0] = False  # label 0: no ink
    faint = covered & ~ink
    square = np.ones((3, 3), np.uint8)
    if long_enough[1:].all() and not (faint & (cv2.dilate(ink.view(np.uint8), square) == 0)).any():
        return covered.astype(F32)  # the usual frame: all ink long, every faint pixel beside it
    kept_ink = np.take(long_enough, labels)
    # A fainter covered pixel (a fringe, a haze) within the fringe reach of removed ink and not of
    # kept ink goes with the removed ink. The others stay where they are joined to kept ink through
    # pixels that stay, or form on their own a faint stroke at least L long.
    kernel = np.ones((2 * fringe_reach(height) + 1,) * 2, np.uint8)
    near_kept = cv2.dilate(kept_ink.view(np.uint8), kernel) > 0
    near_removed = cv2.dilate((ink & ~kept_ink).view(np.uint8), kernel) > 0
    candidate = kept_ink | (faint & (near_kept | ~near_removed))
    _, regions, region_stats, _ = cv2.connectedComponentsWithStats(candidate.view(np.uint8), connectivity=8,
                                                                   ltype=cv2.CV_32S)
    stays = np.hypot(region_stats[:, cv2.CC_STAT_WIDTH].astype(np.float64),
                     region_stats[:, cv2.CC_STAT_HEIGHT].astype(np.float64)) >= shortest
    stays[regions[kept_ink]] = True
    stays[0] = False
    return np.take(stays, regions).astype(F32)


def clean_strokes_cpu(inputs, params, frame):
    keep = keep_mask(inputs, params, frame)["keep"]
    lines = clamp(finite(inputs["lines"]), 0.0, 1.0)
    line_type = inputs.get("line_type")
    line_type = np.zeros(lines.shape + (4,), F32) if line_type is None else clamp(finite(line_type), 0.0, 1.0)
    return {"edges": lines * keep, "edge_type": (line_type * keep[..., None]).astype(F32)}


OUTPUTS = LINE_OUTPUTS  # of the strokes kept

CLEAN_STROKES = NodeType(
    name="clean_strokes",
    doc="Removes line specks and dashes: strokes (connected line pixels) whose bounding box is less "
        "than min_length x height / 480 pixels across go; optionally smooths toothed lines (an opening).",
    inputs=(
        Socket("lines", "float", "line coverage (sobel_edges.edges)"),
        Socket("line_type", "vec4", "per-type line coverage (sobel_edges.edge_type); unconnected: 0", optional=True),
    ),
    outputs=OUTPUTS,
    params=(
        Param("min_length", "float", 4.0, "shortest stroke kept, as the diagonal of its bounding box: "
              "min_length x height / 480 pixels (the line widths' convention); 0 keeps all", 0.0, 1000.0),
        Param("ink_level", "float", 0.25, "coverage above which a pixel is ink when strokes are measured "
              "(at most half the map's highest coverage); fainter pixels go with the ink they are joined "
              "to (0: every covered pixel is ink)", 0.0, 1.0),
        Param("smooth", "float", 0.0, "radius of an opening that smooths stair-stepped and toothed lines, "
              "x height / 480 px; keep it under half the narrowest line's width (narrower lines go); 0: off",
              0.0, 20.0),
    ),
    cpu=clean_strokes_cpu,
    tolerance={name: Tolerance(1e-6, 0.0, 0.0, "the mask is the twin's own labelling; applying it is one product")
               for name in ("edges", "edge_type")},
    example={"lines": "gbuffer.silhouette", "line_type": "gbuffer.beauty"},
    stages=(
        Stage("clean_strokes_keep", ("lines",), (Socket("keep", "float", "the share of each pixel's lines kept"),),
              params=("min_length", "ink_level", "smooth"), host=keep_mask),
        Stage("clean_strokes", ("lines", "line_type", "keep"), OUTPUTS, params=()),
    ),
)
