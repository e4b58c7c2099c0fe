"""toon: cel shading in flat bands (the slides' formula, plus feather and shadow colour).

    x    = clamp(N·L, 0, 1),  s = x · levels
    q    = (floor(s) + ramp(fract(s))) / levels
    ramp = smoothstep over the last `feather` of each band (0 when feather = 0)
    lit  = ambient + (1 − ambient) · q
    color = lit · base_color + (1 − lit) · shadow_color

With feather = 0 and shadow_color = black this is the slides' formula,
base_color · (ambient + (1 − ambient) · floor(max(N·L, 0) · levels) / levels).
GPU: shaders/toon.glsl.
"""

from __future__ import annotations

import numpy as np

from ..node_types import NodeType, Param, Socket
from ._math import F32, clamp, finite, fract


def ramp(f: np.ndarray, feather: float) -> np.ndarray:
    if feather <= 0:
        return np.zeros_like(f)
    t = clamp((f - F32(1 - feather)) / F32(feather), 0.0, 1.0)
    return t * t * (F32(3) - F32(2) * t)


def toon_cpu(inputs, params, frame):
    x = clamp(finite(inputs["ndotl"]), 0.0, 1.0)
    levels = F32(params["levels"])
    s = (x * levels).astype(F32)
    q = (np.floor(s) + ramp(fract(s), params["feather"])) / levels
    ambient = F32(params["ambient"])
    lit = (ambient + (F32(1) - ambient) * q)[..., None]
    base = np.asarray(params["base_color"], dtype=F32)
    shadow = np.asarray(params["shadow_color"], dtype=F32)
    return {"color": (lit * base + (F32(1) - lit) * shadow).astype(F32)}


TOON = NodeType(
    name="toon",
    doc="Cel shading: N·L quantised into flat bands over an ambient floor.",
    inputs=(Socket("ndotl", "float", "signed N·L"),),
    outputs=(Socket("color", "vec3", "linear RGB", color=True),),
    params=(
        Param("levels", "int", 5, "number of bands (the slides use 5)", 1, 64),
        Param("base_color", "color", [0.9, 0.5, 0.3], "colour of the fully lit band"),
        Param("ambient", "float", 0.2, "brightness floor of the darkest band", 0.0, 1.0),
        Param("feather", "float", 0.0, "share of each band over which it blends into the next (soft edges)",
              0.0, 1.0),
        Param("shadow_color", "color", [0.0, 0.0, 0.0], "colour the dark bands lean toward"),
    ),
    cpu=toon_cpu,
)
