"""highlights: a toon rim light and a stylised specular band over a shaded colour.

    r     = 1 − clamp(N·V, 0, 1)                   0 facing the camera, 1 at the silhouette
    h     = clamp(N·H, 0, 1),  H = normalize(L + V)  (Blinn's half vector; N where L = −V)
    band(x, edge, soft) = smoothstep(edge − soft/2, edge + soft/2, x), a step at soft = 0;
          with `antialias`, soft is at least one pixel's worth of x (fwidth), so edges do not alias
    rim   = rim_strength · band(r, 1 − rim_width, rim_softness)        (rim_width 0: none)
    spec  = band(h, 1 − spec_size, spec_softness)                        (spec_size 0: none)
    color = mix(base.rgb + a · rim · rim_color, a · spec_color, spec),  alpha a = base.a

`base` is premultiplied (a shading node's colour), so the rim adds light in proportion to the
coverage and the band replaces the colour with a flat highlight, as cel artists paint it; the
alpha is the base's. L is the frame's light, V `gbuffer.view`. GPU: shaders/highlights.glsl.
"""

from __future__ import annotations

import numpy as np

from npr_post.graph.node_types import NodeType, Param, Socket, Tolerance
from npr_post.nodes._math import F32, clamp, finite, fwidth
from npr_post.nodes._sockets import NORMAL_INPUT, VIEW_INPUT


def band(x: np.ndarray, edge: float, softness: np.ndarray) -> np.ndarray:
    """GLSL's smoothstep(edge − s/2, edge + s/2, x), or step(edge, x) where s = 0."""
    soft = np.asarray(softness, dtype=F32)
    safe = np.where(soft > 0, soft, F32(1))
    t = clamp((x - (F32(edge) - F32(0.5) * soft)) / safe, 0.0, 1.0)
    return np.where(soft > 0, t * t * (F32(3) - F32(2) * t), (x >= F32(edge)).astype(F32)).astype(F32)


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(v, axis=-1, keepdims=True).astype(F32)
    return np.where(length > 0, v / np.where(length > 0, length, F32(1)), fallback).astype(F32)


def _rim_and_half(normal: np.ndarray, view: np.ndarray, light) -> tuple[np.ndarray, np.ndarray]:
    """(r, h) per pixel, as the shader computes them."""
    n = _unit(clamp(finite(normal), -1.0, 1.0), np.array([0, 0, 1], dtype=F32))
    v = clamp(finite(view), -1.0, 1.0)
    r = (F32(1) - clamp(np.sum(n * v, axis=-1), 0.0, 1.0)).astype(F32)
    h = _unit(np.asarray(light, dtype=F32) + v, n)
    return r, clamp(np.sum(n * h, axis=-1), 0.0, 1.0).astype(F32)


def _quad_padded(normal: np.ndarray, view: np.ndarray):
    """The inputs grown to even sizes as the GPU's 2×2 quads see them: a helper pixel past an odd
    last column or row reads the normal texture clamped to the edge, but its view vector is its
    own (computed from its position), continued here linearly from the last two."""
    height, width = normal.shape[:2]
    pad = ((0, height % 2), (0, width % 2), (0, 0))
    normal = np.pad(normal, pad, mode="edge")
    grown = np.pad(view, pad, mode="edge")
    if width % 2:
        grown[:, -1] = 2 * grown[:, -2] - grown[:, -3] if width > 1 else grown[:, -1]
    if height % 2:
        grown[-1] = 2 * grown[-2] - grown[-3] if height > 1 else grown[-1]
    return normal, grown


def highlights_cpu(inputs, params, frame):
    base = clamp(finite(inputs["base"]), -1e30, 1e30)
    alpha = clamp(base[..., 3:4], 0.0, 1.0)
    r, s = _rim_and_half(inputs["normal"], inputs["view"], frame.light)
    rim_soft = np.full_like(r, F32(params["rim_softness"]))
    spec_soft = np.full_like(s, F32(params["spec_softness"]))
    if params["antialias"]:
        height, width = r.shape
        r_quads, s_quads = _rim_and_half(*_quad_padded(inputs["normal"], inputs["view"]), frame.light)
        rim_soft = np.maximum(rim_soft, fwidth(r_quads)[:height, :width])
        spec_soft = np.maximum(spec_soft, fwidth(s_quads)[:height, :width])
    rim = (F32(params["rim_strength"]) * band(r, F32(1) - F32(params["rim_width"]), rim_soft)
           if params["rim_width"] > 0 else np.zeros_like(r))[..., None]
    spec = (band(s, F32(1) - F32(params["spec_size"]), spec_soft)
            if params["spec_size"] > 0 else np.zeros_like(s))[..., None]
    lit = base[..., :3] + alpha * rim * np.asarray(params["rim_color"], dtype=F32)
    rgb = lit + (alpha * np.asarray(params["spec_color"], dtype=F32) - lit) * spec
    return {"color": np.concatenate([rgb, base[..., 3:4]], axis=-1).astype(F32)}


HIGHLIGHTS = NodeType(
    name="highlights",
    doc="Toon highlights over a shaded colour: a rim light from N·V and a hard-edged specular band from N·H.",
    inputs=(
        Socket("base", "vec4", "shaded surface, premultiplied linear RGBA (e.g. toon.color)"),
        NORMAL_INPUT,
        VIEW_INPUT,
    ),
    outputs=(Socket("color", "vec4", "linear RGB (the rim may exceed 1), premultiplied by the base's alpha",
                    color=True),),
    params=(
        Param("rim_width", "float", 0.3, "how far in from the silhouette the rim reaches, in 1 − N·V; 0 turns it off",
              0.0, 1.0),
        Param("rim_softness", "float", 0.05, "width of the rim's inner edge blend, in 1 − N·V", 0.0, 1.0),
        Param("rim_strength", "float", 0.6, "light the rim adds, times rim_color", 0.0, 10.0),
        Param("rim_color", "color", [1.0, 1.0, 1.0], "colour of the rim light"),
        Param("spec_size", "float", 0.03, "size of the highlight, in 1 − N·H; 0 turns it off", 0.0, 1.0),
        Param("spec_softness", "float", 0.01, "width of the highlight's edge blend, in N·H", 0.0, 1.0),
        Param("spec_color", "color", [1.0, 1.0, 1.0], "flat colour of the highlight"),
        Param("antialias", "bool", True, "blend each edge over at least a pixel (off: the exact formula)"),
    ),
    cpu=highlights_cpu,
    tolerance={"color": Tolerance(1e-5, 1e-5, 0.01, "llvmpipe, seeds 0-3: at most 3e-6 away from the rim and band "
                                               "edges; a step's edge may round either way, hence the budget")},
    example={"base": "gbuffer.beauty", "normal": "gbuffer.normal", "view": "gbuffer.view"},
    # A base of 0 gives mix(0 + 0·rim, 0·spec_color, spec) = 0 and alpha 0, whatever N·V.
    zero_where="base",
)
