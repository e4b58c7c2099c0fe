"""ink_lines: an ink line style for sobel_edges' lines: width that swells and thins along the line
with pressure from the surface noise, an optional wobble, and darker ink where lines cross.

    Passes:
    fill     p(x) = Pref of x if covered, else of the nearest covered pixel within F along x, then
             along y (offsets 0, +1, −1, +2, −2, …, the first found wins): off the surface (the outer
             half of an outline) the line takes the noise of the surface it outlines.
             F = fill_reach · H / 480 pixels
    field    ν = noise(p · noise_scale),  w = wobble · H / 480 · (noise(p · wobble_scale, seed + 1),
             noise(p · wobble_scale, seed + 2));  ν = 0 and w = 0 where nothing was found
    dilate   ρ = clamp(½ · W · (1 + pressure · ν), 0, ρ_max),  W = width · H / 480,  ρ_max = ½ · W · (1 + pressure)
             d_t(x) = max over |i|, |j| ≤ ceil(ρ_max) of e_t(x + (i, j)) · clamp(ρ + 1 − √(i² + j²), 0, 1)
             for each line type t of edge_type (silhouette, depth, crease, id): each line grows by ρ
             on each side, a round brush. (The GPU first takes, in a pass of its own, the strongest
             line within the reach along x, and skips the brush where its maximum along y is 0:
             every tap would read 0 there. Lines are sparse, so that halves the node's time.)
    ink      c_t = d_t(x + w), bilinear (the wobble)
             lines = 1 − Π_f (1 − opacity · c_f)   one line is `opacity` dark; where two cross, darker;
             over the families f: contours (max of silhouette and depth, which run along each other
             at inner contours), creases, ids

Everything is read from neighbouring pixels and the surface, never from the screen position, so a
shifted G-buffer gives the shifted lines. GPU: shaders/ink_lines.glsl.
"""

from __future__ import annotations

import math

import numpy as np

from npr_post.core.units import REFERENCE_HEIGHT
from npr_post.graph.node_types import NodeType, Param, Socket, Stage, Tolerance
from npr_post.nodes._math import F32, clamp, finite
from npr_post.nodes._sockets import COVERAGE_INPUT
from npr_post.nodes.noise import gradient_noise

MAX_FILL = 32  # pixels the fill looks along each axis, at most
MAX_REACH = 16  # pixels a line may grow on each side, at most


def _pixels(value: float, height: int) -> float:
    return float(F32(value) * F32(height) / F32(REFERENCE_HEIGHT))


def fill_reach(params, height: int) -> int:
    return min(int(math.ceil(_pixels(params["fill_reach"], height))), MAX_FILL)


def growth_limit(params, height: int) -> float:
    """ρ_max in pixels, float32."""
    return float(F32(0.5) * F32(_pixels(params["width"], height)) * (F32(1) + F32(params["pressure"])))


def dilate_reach(params, height: int) -> int:
    return min(int(math.ceil(growth_limit(params, height))), MAX_REACH)


def _offsets(reach: int):
    """0, +1, −1, +2, −2, …: the fill's search order."""
    yield 0
    for k in range(1, reach + 1):
        yield k
        yield -k


def _shift(image: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """image(x + dx, y + dy) with clamped borders (GL's clamp-to-edge)."""
    height, width = image.shape[:2]
    rows = np.clip(np.arange(height) + dy, 0, height - 1)
    cols = np.clip(np.arange(width) + dx, 0, width - 1)
    return image[rows][:, cols]


def fill(pref: np.ndarray, covered: np.ndarray, reach: int) -> np.ndarray:
    """(H, W, 4): (p, found) by the fill rule, along x then along y."""
    values = np.concatenate([pref, covered[..., None].astype(F32)], axis=-1).astype(F32)
    for axis in (1, 0):
        out = np.zeros_like(values)
        for k in _offsets(reach):
            shifted = _shift(values, k, 0) if axis == 0 else _shift(values, 0, k)
            take = (out[..., 3] == 0) & (shifted[..., 3] > 0)
            out[take] = shifted[take]
        values = out
    return values


def field(filled: np.ndarray, params, height: int) -> np.ndarray:
    """(H, W, 4): (ν, w_x, w_y, found)."""
    seed = int(params["seed"])
    p = filled[..., :3]
    found = filled[..., 3] > 0
    nu = gradient_noise(p * F32(params["noise_scale"]), seed)
    out = np.zeros(filled.shape, F32)
    out[..., 0] = nu
    if params["wobble"] > 0:
        amplitude = F32(params["wobble"]) * F32(height) / F32(REFERENCE_HEIGHT)
        q = (p * F32(params["wobble_scale"])).astype(F32)
        out[..., 1] = amplitude * gradient_noise(q, seed + 1)
        out[..., 2] = amplitude * gradient_noise(q, seed + 2)
    out[..., 3] = 1
    return np.where(found[..., None], out, F32(0)).astype(F32)


def dilate(edge_type: np.ndarray, nu: np.ndarray, params, height: int) -> np.ndarray:
    limit = F32(growth_limit(params, height))
    width = F32(_pixels(params["width"], height))
    rho = clamp(F32(0.5) * width * (F32(1) + F32(params["pressure"]) * nu), 0.0, limit)
    lines = clamp(finite(edge_type), 0.0, 1.0)
    out = np.zeros_like(lines)
    reach = dilate_reach(params, height)
    for i in range(-reach, reach + 1):
        for j in range(-reach, reach + 1):
            distance = F32(math.sqrt(float(i * i + j * j)))
            weight = clamp(rho + F32(1) - distance, 0.0, 1.0)
            out = np.maximum(out, _shift(lines, j, i) * weight[..., None])
    return out.astype(F32)


def bilinear_shift(image: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """image(x + offset(x)), bilinear between the four texels around it, clamped borders."""
    height, width = image.shape[:2]
    base = np.floor(offset)
    t = (offset - base).astype(F32)
    rows0, cols0 = np.mgrid[0:height, 0:width]
    bx, by = base[..., 0].astype(np.int64), base[..., 1].astype(np.int64)

    def tap(dx, dy):
        rows = np.clip(rows0 + by + dy, 0, height - 1)
        cols = np.clip(cols0 + bx + dx, 0, width - 1)
        return image[rows, cols]

    tx, ty = t[..., :1], t[..., 1:2]
    top = tap(0, 0) * (F32(1) - tx) + tap(1, 0) * tx
    bottom = tap(0, 1) * (F32(1) - tx) + tap(1, 1) * tx
    return (top * (F32(1) - ty) + bottom * ty).astype(F32)


def ink_lines_cpu(inputs, params, frame):
    height = frame.height
    pref = clamp(finite(inputs["pref"]), -1e6, 1e6)
    covered = finite(inputs["coverage"]) > 0
    noise_field = field(fill(pref, covered, fill_reach(params, height)), params, height)
    grown = dilate(inputs["edge_type"], noise_field[..., 0], params, height)
    c = bilinear_shift(grown, noise_field[..., 1:3])
    families = np.stack([np.maximum(c[..., 0], c[..., 1]), c[..., 2], c[..., 3]], axis=-1)
    keep = F32(1) - clamp(F32(params["opacity"]) * families, 0.0, 1.0)
    return {"lines": (F32(1) - keep[..., 0] * keep[..., 1] * keep[..., 2]).astype(F32)}


OUTPUT = Socket("lines", "float", "ink line coverage in [0, 1] (composite's lines input)")

INK_LINES = NodeType(
    name="ink_lines",
    doc="Ink line style: lines swell and thin with pressure from the surface noise, wobble, and darken "
        "where they cross.",
    inputs=(
        Socket("edge_type", "vec4", "per-type line coverages (sobel_edges' edge_type)", sampled=True),
        Socket("pref", "vec3", "rest position: where the pressure noise sticks", sampled=True),
        Socket(COVERAGE_INPUT.name, "float", COVERAGE_INPUT.doc, optional=True, default=COVERAGE_INPUT.default,
               sampled=True),
    ),
    outputs=(OUTPUT,),
    params=(
        Param("width", "float", 1.5, "how much the lines grow, at mean pressure (× image height / 480 pixels; "
              f"at most {MAX_REACH} px a side)", 0.0, 30.0),
        Param("pressure", "float", 0.8, "how much the growth varies along a line (0: even)", 0.0, 1.0),
        Param("noise_scale", "float", 3.0, "pressure noise frequency per unit of rest position", 0.0, 1.0e6),
        Param("wobble", "float", 0.0, "how far lines wander (× image height / 480 pixels; 0: off)", 0.0, 16.0),
        Param("wobble_scale", "float", 1.5, "wobble noise frequency per unit of rest position", 0.0, 1.0e6),
        Param("opacity", "float", 0.85, "ink of one line; where lines cross, 1 − (1 − opacity)²", 0.0, 1.0),
        Param("fill_reach", "float", 6.0, "how far off the surface a line still takes the surface's noise "
              f"(× image height / 480 pixels; at most {MAX_FILL} px)", 0.0, 100.0),
        Param("seed", "int", 3, "noise seed", 0, 2**31 - 1),
    ),
    cpu=ink_lines_cpu,
    specialize=lambda params, height, objects: {"NPR_INK_FILL": fill_reach(params, height),
                                                "NPR_INK_REACH": dilate_reach(params, height)},
    stages=(
        Stage("ink_lines_fill_x", ("pref", "coverage"),
              (Socket("filled", "vec4", "nearest covered Pref along x, and whether one was found", sampled=True),),
              params=(), reach=fill_reach),
        Stage("ink_lines_field", ("filled",),
              (Socket("noise_field", "vec4", "pressure noise, wobble offset, found", sampled=True),),
              params=("noise_scale", "wobble", "wobble_scale", "seed"), reach=fill_reach),
        Stage("ink_lines_near", ("edge_type",),
              (Socket("near", "float", "the strongest line within the brush's reach along x (the GPU's "
                      "shortcut: where none is near, the brush reads only zeros)", sampled=True),),
              params=(), reach=dilate_reach),
        Stage("ink_lines_dilate", ("edge_type", "noise_field", "near"),
              (Socket("grown", "vec4", "each line type grown by its pressure", sampled=True),),
              params=("width", "pressure"), reach=dilate_reach),
        # (no reach: it reads `grown` at offsets its wobble noise sets, so it runs over the whole image)
        Stage("ink_lines", ("noise_field", "grown"), (OUTPUT,), params=("opacity",)),
    ),
    tolerance={"lines": Tolerance(2e-3, 0.0, 0.002, "llvmpipe, seeds 0-3: measured below")},
    example={"edge_type": "gbuffer.beauty", "pref": "gbuffer.pref", "coverage": "gbuffer.coverage"},
)
