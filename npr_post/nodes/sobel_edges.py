"""sobel_edges: image-space lines from depth and normal discontinuities, plus object-id
boundaries, widened to a resolution-independent width and merged with the silhouette.

    ℓ     = ln(clamp(Z, 1e-30, 1e10))          Sobel relative to depth: far creases keep their
                                               weight, the 1e10 background stays finite
    g_d   = |Sobel(ℓ)| / 8                      a depth step Z → k·Z gives ln(k)/2 beside it
    g_n   = |Sobel(N)| / 8,  θ = 2·asin(min(g_n, 1))     a crease of angle θ between normals
    e     = soft threshold of g_d at depth_threshold and of θ at normal_threshold (degrees),
            from threshold·(1 − softness) to threshold·(1 + softness): anti-aliased lines
    core  = (outline, e_depth, e_normal, e_id),   e_id = 1 where the 3×3 neighbourhood's id changes;
            at outline pixels the depth and crease lines go to `outline` instead (below)
            Passes: the 3×3 responses (g_d, θ, id change, ±z_near), which read no parameter (a
            threshold sweep keeps them); each pixel's core, thresholded and scaled (below);
            widening along x; widening along y and the merge. z_near = the 3×3 neighbourhood's
            smallest depth, negative at an outline pixel. The core is a pass of its own, which
            reads the responses at its pixel only, so it shares the first pass's shader: the
            widening along x would compute it again for each of its 2R + 1 taps. Where the
            widening reads fewer than CORE_PASS_REACH taps each side (the default width up to
            1080p), and in a sweep (which keeps the first pass alone), the core is left to
            the widening, which thresholds its taps itself.
    wide_t = max over |i|, |j| ≤ R_t of e_t(x + i, y + j) · w_t(i) · w_t(j)   for t = outline, depth,
            crease, id (the outline as wide as the depth lines)
            w_t(k) = clamp(R_t + 1 − |k|, 0, 1): separable, so widened along x, then along y
    W_t   = line_width · scale_t · H / 480 · f(z) pixels      Freestyle's width convention, with
            scale_t = depth_width, crease_width or id_width (1: every type at line_width)
    f(z)  = 1 + (far_width − 1) · clamp((z − near_depth) / (far_depth − near_depth), 0, 1) when
            far_depth > near_depth (width by depth, Freestyle's "distance from camera"), else 1;
            z = z_near of the core pixel: along x each tap's own, along y the z_near of the tap's
            row in the output pixel's column (exact for a line's body; its caps and diagonal
            steps take the depth a few pixels aside)
    R_t   = max(0, (W_t − 2) / 2); below 2 px e_t is scaled by W_t / 2: each of the two pixels
            beside the edge takes its covered share, so a line covers W_t pixels at any size
    edges = max(silhouette, wide_depth, wide_crease, wide_id)
    outline: the depth and crease lines of pixels whose 3×3 neighbourhood reaches the background
            (Z ≥ 1e9) or the silhouette (coverage > 0: an inner contour, an ear over the head, whose
            silhouette the pass draws on the far surface) are the outline; with merge_outline and
            a silhouette input that holds one, they are left to the silhouette (drawn outward from
            the contour, they would sit half a line inward of it and bulge where the two are
            offset); else they join the depth lines. The GPU reads the silhouette's 3×3 with four
            textureGathers at the pixel's corners
    silhouette: as rendered, or with silhouette_width > 0 drawn again from its proximity p (a saved
            G-buffer's `silhouette_proximity`, 1 / (1 + d) within its reach) where p > 0:
            clamp(R_s + 1/2 − (1/p − 1), 0, 1), R_s = silhouette_width · H / 480, as the silhouette
            pass draws a line of that width

edge_type is (silhouette, depth, normal, id): each detector's own coverage, so each kind
of line can get its own colour or width downstream. Defaults find a depth jump of a third
of the depth (ln(4/3)/2 = 0.14 > 0.1) and a 60° crease (> 40°), and ignore gently sloped
planes. CPU twin: cv2.Sobel with BORDER_REPLICATE (GL's clamp-to-edge); GPU:
shaders/sobel_edges.glsl.
"""

from __future__ import annotations

import numpy as np

from npr_post.graph.node_types import NodeType, Param, Socket, Stage, Tolerance
from npr_post.core.units import REFERENCE_HEIGHT
from npr_post.nodes._math import F32, clamp, finite, opencv
from npr_post.nodes._sockets import LINE_OUTPUTS

MAX_RADIUS = 32  # widening reach cap, pixels: lines up to 2 + 2·32 = 66 px wide
OUTLINE_DEPTH = 1e9  # planar depth from which a pixel is background (BACKGROUND_DEPTH is 1e10)


def soft_threshold(x: np.ndarray, threshold: float, softness: float) -> np.ndarray:
    lo, hi = F32(threshold * (1 - softness)), F32(threshold * (1 + softness))
    if hi <= lo:
        return (x >= F32(threshold)).astype(F32)
    t = clamp((x - lo) / (hi - lo), 0.0, 1.0)
    return (t * t * (F32(3) - F32(2) * t)).astype(F32)


def _sobel(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cv2 = opencv()
    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    return gx, gy


def gradient(inputs) -> np.ndarray:
    """Pass 1, (H, W, 4): (g_d, θ in degrees, id change, ±z_near); no parameter touches it."""
    cv2 = opencv()
    kernel = np.ones((3, 3), np.uint8)
    z = clamp(np.where(np.isnan(inputs["depth"]), F32(1e10), inputs["depth"]), 1e-30, 1e10).astype(F32)
    near = cv2.erode(z, kernel, borderType=cv2.BORDER_REPLICATE)  # the 3×3 minimum
    gx, gy = _sobel(np.log(z).astype(F32))
    g_depth = np.sqrt(gx * gx + gy * gy) / F32(8)
    normal = clamp(finite(inputs["normal"]), -1.0, 1.0)
    g_normal_sq = np.zeros(normal.shape[:2], dtype=F32)
    for c in range(3):
        nx, ny = _sobel(np.ascontiguousarray(normal[..., c]))
        g_normal_sq += nx * nx + ny * ny
    angle = np.degrees(F32(2) * np.arcsin(np.minimum(np.sqrt(g_normal_sq) / F32(8), F32(1)))).astype(F32)
    id_change = np.zeros_like(g_depth)
    if inputs.get("id") is not None:
        # A boundary between two objects: both ids non-zero and different (the boundary with
        # the background, id 0, is the silhouette, which depth and the silhouette pass draw).
        ids = finite(inputs["id"])
        padded = np.pad(ids, 1, mode="edge")  # BORDER_REPLICATE, GL's clamp-to-edge
        height, width = ids.shape
        change = np.zeros(ids.shape, bool)
        for dy in range(3):
            for dx in range(3):
                other = padded[dy:dy + height, dx:dx + width]
                change |= (np.abs(other - ids) > 0.5) & (other > 0.5) & (ids > 0.5)
        id_change = change.astype(F32)
    # Whether the 3×3 neighbourhood reaches the background or the silhouette (an inner contour,
    # the silhouette drawn on the far surface beside it): a line there is the outline.
    beyond = clamp(np.where(np.isnan(inputs["depth"]), F32(0), inputs["depth"]), 0.0, 1e30) >= F32(OUTLINE_DEPTH)
    if inputs.get("silhouette") is not None:
        beyond |= finite(inputs["silhouette"]) > 0
    outline = cv2.dilate(beyond.astype(np.uint8), kernel, borderType=cv2.BORDER_REPLICATE) > 0
    return np.stack([g_depth, angle, id_change, np.where(outline, -near, near)], axis=-1).astype(F32)


def detect(g: np.ndarray, params) -> np.ndarray:
    """The thresholded 3×3 core of pass 1's responses `g`, (H, W, 4): (outline, e_depth,
    e_normal, e_id), where the depth and crease lines of outline pixels go to the outline
    channel instead."""
    zero = np.zeros(g.shape[:2], F32)
    soft = params["softness"]
    e_depth = soft_threshold(g[..., 0], params["depth_threshold"], soft) if params["depth_edges"] else zero
    e_normal = soft_threshold(g[..., 1], params["normal_threshold"], soft) if params["normal_edges"] else zero
    e_id = g[..., 2] if params["id_edges"] else zero
    at_outline = g[..., 3] < 0
    outline = np.where(at_outline, np.maximum(e_depth, e_normal), F32(0))
    return np.stack([outline, np.where(at_outline, F32(0), e_depth), np.where(at_outline, F32(0), e_normal), e_id],
                    axis=-1).astype(F32)


TYPE_WIDTHS = ("depth_width", "crease_width", "id_width")  # edge_type channels 1, 2, 3
DEPTH_WIDTH = ("near_depth", "far_depth", "far_width")  # width by depth


def by_depth(params) -> bool:
    return params["far_depth"] > params["near_depth"]


def depth_scale(z: np.ndarray, params) -> np.ndarray:
    """f(z), float32: 1 at near_depth and nearer, far_width at far_depth and beyond, linear between."""
    if not by_depth(params):
        return np.ones_like(z, dtype=F32)
    t = clamp((z - F32(params["near_depth"])) / (F32(params["far_depth"]) - F32(params["near_depth"])), 0.0, 1.0)
    return (F32(1) + (F32(params["far_width"]) - F32(1)) * t).astype(F32)


def line_widths(params, height: int) -> np.ndarray:
    """W per core channel in pixels (outline, depth, crease, id) at f = 1, float32; the outline
    is drawn as wide as the depth lines."""
    scales = [params["depth_width"]] + [params[name] for name in TYPE_WIDTHS]
    return np.array([np.float32(params["line_width"]) * np.float32(scale) * np.float32(height)
                     / np.float32(REFERENCE_HEIGHT) for scale in scales], dtype=F32)


def pixel_widths(g: np.ndarray, params, height: int) -> np.ndarray:
    """W per pixel and core channel, (H, W, 4): line_widths · f(z_near)."""
    return (line_widths(params, height) * depth_scale(np.abs(g[..., 3]), params)[..., None]).astype(F32)


def widen_radius(widths: np.ndarray) -> np.ndarray:
    """R = max(0, (W − 2) / 2), float32, for widths W in pixels."""
    return np.maximum(F32(0), (widths - F32(2)) * F32(0.5)).astype(F32)


def widen_reach(params, height: int) -> int:
    """How many pixels the widening reads on each side: ceil(max R), capped at MAX_RADIUS."""
    widest = line_widths(params, height)[1:].max() * F32(max(1.0, params["far_width"]) if by_depth(params) else 1.0)
    return min(int(np.ceil(widen_radius(np.asarray(widest)))), MAX_RADIUS)


def widen(image: np.ndarray, radius: np.ndarray, reach: int) -> np.ndarray:
    """max over |i|, |j| ≤ reach of image(x + i, y + j) · w(i) · w(j), w(k) = clamp(R + 1 − |k|, 0, 1),
    with R per pixel and channel (an (H, W, C) array): one pass along x, with each tap's own R,
    then one along y, with R at the tap's row in the output's column (the product weight makes
    the maximum separable; with one R everywhere it is exact); clamped borders."""
    out = image
    for axis in (1, 0):
        pad = [(0, 0)] * image.ndim
        pad[axis] = (reach, reach)
        padded, padded_radius = np.pad(out, pad, mode="edge"), np.pad(radius, pad, mode="edge")
        length = image.shape[axis]
        result = np.zeros_like(image)
        for k in range(-reach, reach + 1):
            taps = np.arange(reach + k, reach + k + length)
            weight = np.clip(np.take(padded_radius, taps, axis=axis) + F32(1) - F32(abs(k)), 0.0, 1.0)
            result = np.maximum(result, np.take(padded, taps, axis=axis) * weight.astype(F32))
        out = result
    return out


def thin_share(widths: np.ndarray) -> np.ndarray:
    """The coverage of each of the two pixels the 3×3 core marks beside an edge, for widths W:
    min(1, W/2), so a line narrower than 2 px covers W pixels (a 1-px line is two
    half-covered pixels, as an anti-aliased line on the boundary between them)."""
    return np.minimum(F32(1), widths * F32(0.5)).astype(F32)


def redrawn_silhouette(silhouette: np.ndarray, proximity, params, height: int) -> np.ndarray:
    """The silhouette at `silhouette_width` from its proximity where there is one (see above)."""
    if params["silhouette_width"] <= 0 or proximity is None:
        return silhouette
    p = clamp(finite(proximity), 0.0, 1.0)
    distance = F32(1) / np.where(p > 0, p, F32(1)) - F32(1)
    radius = F32(params["silhouette_width"]) * F32(height) / F32(REFERENCE_HEIGHT)
    return np.where(p > 0, clamp(radius + F32(0.5) - distance, 0.0, 1.0), silhouette).astype(F32)


def sobel_edges_cpu(inputs, params, frame):
    g = gradient(inputs)
    widths = pixel_widths(g, params, frame.height)
    core = detect(g, params) * thin_share(widths)
    widened = widen(core, widen_radius(widths), widen_reach(params, frame.height))
    silhouette = inputs.get("silhouette")
    silhouette = np.zeros(widened.shape[:2], F32) if silhouette is None else clamp(finite(silhouette), 0.0, 1.0)
    silhouette = redrawn_silhouette(silhouette, inputs.get("silhouette_proximity"), params, frame.height)
    outline = widened[..., 0]
    if params["merge_outline"] and inputs.get("silhouette") is not None:
        outline = np.zeros_like(outline)  # the silhouette draws the outline: no second line beside it
    widened[..., 1] = np.maximum(widened[..., 1], outline)
    edges = np.maximum(widened[..., 1:].max(axis=-1), silhouette)
    widened[..., 0] = silhouette
    return {"edges": edges.astype(F32), "edge_type": widened.astype(F32)}


OUTPUTS = LINE_OUTPUTS
# The least widening reach (taps each side) at which the core is worth its own pass: the x widening
# computed it again for each of its 2R + 1 taps. Hand-timed with the executor's per-pass timings,
# comic on llvmpipe: at 1080p (reach 2) a core pass cost what it saved or more (1M-triangle sphere:
# gradient + core 47 → 70 ms, widening 17 → 9); on the 2×2-sampled 1080p frame (reach 4) gradient
# + x widening 302 → 202 ms.
CORE_PASS_REACH = 3

SOBEL_EDGES = NodeType(
    name="sobel_edges",
    doc="Lines from Sobel on log depth and on normal angles (plus object-id boundaries), widened to "
        "line_width x height / 480 pixels and merged with the silhouette channel.",
    inputs=(
        Socket("depth", "float", "planar depth (gbuffer.depth)", sampled=True),
        Socket("normal", "vec3", "unit normals (gbuffer.normal)", sampled=True),
        Socket("id", "float", "object ids (gbuffer.id); unconnected: no id lines", optional=True, sampled=True),
        Socket("silhouette", "float", "silhouette lines to merge (gbuffer.silhouette)", optional=True, sampled=True),
        Socket("silhouette_proximity", "float", "how near each pixel is to the silhouette's contour "
               "(gbuffer.silhouette_proximity, in saved G-buffers): lets silhouette_width redraw it", optional=True),
    ),
    outputs=OUTPUTS,
    params=(
        Param("depth_edges", "bool", True, "draw lines at depth discontinuities"),
        Param("depth_threshold", "float", 0.1, "Sobel of log depth (per pixel) above which a line is drawn",
              0.0, 100.0),
        Param("normal_edges", "bool", True, "draw lines at creases"),
        Param("normal_threshold", "float", 40.0, "crease angle in degrees above which a line is drawn",
              0.0, 180.0),
        Param("id_edges", "bool", True, "draw lines where the object id changes"),
        Param("softness", "float", 0.25, "width of the soft threshold, as a share of each threshold", 0.0, 1.0),
        Param("line_width", "float", 2.0, "line width: line_width x height / 480 pixels (Freestyle's convention; "
              f"at most {2 + 2 * MAX_RADIUS} px)", 0.0, 100.0),
        Param("depth_width", "float", 1.0, "width of the depth lines, times line_width", 0.0, 10.0),
        Param("crease_width", "float", 1.0, "width of the crease (normal) lines, times line_width", 0.0, 10.0),
        Param("id_width", "float", 1.0, "width of the object-id lines, times line_width", 0.0, 10.0),
        Param("merge_outline", "bool", True, "where the silhouette input holds a silhouette, leave the outline "
              "(depth and crease lines beside the background) to it, so the two do not draw offset lines side by side"),
        Param("silhouette_width", "float", 0.0, "draw the silhouette again at this width (x height / 480 px, "
              "as --silhouette-width) from a saved G-buffer's silhouette_proximity, up to its reach of 32 px; "
              "0: as rendered", 0.0, 100.0),
        Param("near_depth", "float", 0.0, "width by depth: lines at this planar depth or nearer keep their width "
              "(scene units)", 0.0, 1e9),
        Param("far_depth", "float", 0.0, "width by depth: lines at this depth or farther are far_width times as "
              "wide, linearly between; at most near_depth: off", 0.0, 1e9),
        Param("far_width", "float", 0.3, "width by depth: the width at far_depth, times the width", 0.0, 10.0),
    ),
    cpu=sobel_edges_cpu,
    tolerance={name: Tolerance(1e-3, 0.0, 0.002, "llvmpipe, seeds 0-3: 6e-4 away from line edges, 1e-3 at most: "
                                                "log/asin/sqrt ULPs magnified by the soft threshold's slope")
               for name in ("edges", "edge_type")},
    example={"depth": "gbuffer.depth", "normal": "gbuffer.normal", "id": "gbuffer.id",
             "silhouette": "gbuffer.silhouette"},
    defines={"NPR_MAX_RADIUS": MAX_RADIUS, "NPR_REFERENCE_HEIGHT": f"{REFERENCE_HEIGHT:.1f}",
             "NPR_OUTLINE_DEPTH": f"{OUTLINE_DEPTH:.1e}"},
    # One object: no id boundary can exist, so the id taps are compiled out.
    line_widths=lambda params, height: line_widths(params, height)[1:],  # the outline's is the depth's
    silhouette=lambda params: (f"{params['silhouette_width']:g}" if params["silhouette_width"] > 0 else None,
                               tuple(params[name] for name in DEPTH_WIDTH) if by_depth(params) else None),
    specialize=lambda params, height, objects: {"NPR_REACH": widen_reach(params, height),
                                                "NPR_ID_EDGES": int(objects > 1),
                                                "NPR_WIDTH_BY_DEPTH": int(by_depth(params))},
    stages=(
        Stage("sobel_edges_gradient", ("depth", "normal", "id", "silhouette"),
              (Socket("gradient", "vec4", "3x3 response: g_d, crease angle, id change, nearest depth "
                      "(negative beside the background or the silhouette)", sampled=True),),
              params=(), reach=lambda params, height: 1),
        Stage("sobel_edges_core", ("gradient",),
              (Socket("core", "vec4", "thresholded core, scaled by the thin share", sampled=True),),
              params=("depth_edges", "depth_threshold", "normal_edges", "normal_threshold", "id_edges", "softness",
                      "line_width") + TYPE_WIDTHS + DEPTH_WIDTH, at_pixel=("gradient",),
              left_out=lambda params, height: widen_reach(params, height) < CORE_PASS_REACH),
        Stage("sobel_edges_widen_x", ("core", "gradient"),
              (Socket("partial", "vec4", "the core, widened along x", sampled=True),),
              params=("depth_edges", "depth_threshold", "normal_edges", "normal_threshold", "id_edges", "softness",
                      "line_width") + TYPE_WIDTHS + DEPTH_WIDTH, reach=widen_reach),
        Stage("sobel_edges", ("silhouette", "silhouette_proximity", "partial", "gradient"), OUTPUTS,
              params=("line_width",) + TYPE_WIDTHS + ("merge_outline", "silhouette_width") + DEPTH_WIDTH,
              reach=widen_reach),
    ),
)
