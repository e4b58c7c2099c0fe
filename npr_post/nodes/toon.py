"""toon: cel shading in flat bands (the slides' formula, plus feather and shadow colour).

    x    = clamp(N·L, 0, 1),  s = x · levels
    q    = (floor(s) + ramp(fract(s))) / levels
    ramp = smoothstep over the last `feather` of each band (0 when feather = 0); with
           `antialias`, over at least one pixel's worth of s (fwidth), so band edges are smooth
    lit  = ambient + (1 − ambient) · q
    color = lit · base_color + (1 − lit) · shadow_color

With feather = 0, antialias off and shadow_color = black this is the slides' formula,
base_color · (ambient + (1 − ambient) · floor(max(N·L, 0) · levels) / levels).
GPU: shaders/toon.glsl.
"""

from __future__ import annotations

import numpy as np

from npr_post.graph.node_types import NodeType, Param, Socket, Tolerance
from npr_post.nodes._math import F32, clamp, finite, fract, fwidth, premultiply
from npr_post.nodes._sockets import COVERAGE_INPUT, albedo_or


def ramp(f: np.ndarray, width: np.ndarray) -> np.ndarray:
    width = np.asarray(width, dtype=F32)
    safe = np.where(width > 0, width, F32(1))
    t = clamp((f - (F32(1) - safe)) / safe, 0.0, 1.0)
    return np.where(width > 0, t * t * (F32(3) - F32(2) * t), F32(0)).astype(F32)


def toon_cpu(inputs, params, frame):
    x = clamp(finite(inputs["ndotl"]), 0.0, 1.0)
    levels = F32(params["levels"])
    s = (x * levels).astype(F32)
    width = np.full_like(s, F32(params["feather"]))
    if params["antialias"]:
        width = np.maximum(width, np.minimum(fwidth(s), F32(1)))
    q = (np.floor(s) + ramp(fract(s), width)) / levels
    ambient = F32(params["ambient"])
    lit = (ambient + (F32(1) - ambient) * q)[..., None]
    base = albedo_or(inputs, params, "base_color")
    shadow = np.asarray(params["shadow_color"], dtype=F32)
    return {"color": premultiply(lit * base + (F32(1) - lit) * shadow, inputs["coverage"])}


TOON = NodeType(
    name="toon",
    doc="Cel shading: N·L quantised into flat bands over an ambient floor.",
    inputs=(Socket("ndotl", "float", "signed N·L"), COVERAGE_INPUT,
            Socket("albedo", "vec3", "surface colour per pixel, e.g. gbuffer.albedo (unconnected: base_color)",
                   optional=True, fallback="base_color")),
    outputs=(Socket("color", "vec4", "linear RGB, premultiplied by the coverage", color=True),),
    params=(
        Param("levels", "int", 5, "number of bands (the slides use 5)", 1, 64),
        Param("base_color", "color", [0.9, 0.5, 0.3], "colour of the fully lit band"),
        Param("ambient", "float", 0.2, "brightness floor of the darkest band", 0.0, 1.0),
        Param("feather", "float", 0.0, "share of each band over which it blends into the next (soft edges)",
              0.0, 1.0),
        Param("shadow_color", "color", [0.0, 0.0, 0.0], "colour the dark bands lean toward"),
        Param("antialias", "bool", False, "smooth each band edge over at least a pixel (off: the exact formula)"),
    ),
    cpu=toon_cpu,
    tolerance={"color": Tolerance(1e-5, 0.0, 0.002, "llvmpipe, seeds 0-3: 0 everywhere; floor(N·L·levels) may round "
                                                "either way exactly on a band edge, hence the budget")},
    example={"ndotl": "gbuffer.ndotl", "coverage": "gbuffer.coverage"},
)
