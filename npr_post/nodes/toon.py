"""toon: cel shading in flat bands (the slides' formula, plus feather and shadow colour).

    x    = clamp(N·L, 0, 1),  s = x · levels
    q    = (floor(s) + ramp(fract(s))) / levels
    ramp = smoothstep over the last `feather` of each band (0 when feather = 0); with
           `antialias`, over at least one pixel's worth of s (fwidth), so band edges are smooth
    lit  = ambient + (1 − ambient) · q
    color = lit · base_color + (1 − lit) · shadow_color

With feather = 0, antialias off and shadow_color = black this is the slides' formula,
base_color · (ambient + (1 − ambient) · floor(max(N·L, 0) · levels) / levels).

With a `ramp` (Blender's ColorRamp: stops [position, r, g, b], positions rising), the ramp
replaces the bands: color = ramp(x) · base_color (or the albedo input), with ramp(x) the stop
colours interpolated linearly between positions, or each held until the next stop with
`ramp_constant` (with antialias, each step blended over one pixel's worth of x); below the
first stop its colour, above the last the last's. levels, ambient, feather and shadow_color
then do not apply. GPU: shaders/toon.glsl.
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


def color_ramp(x: np.ndarray, stops, constant: bool, blur: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3): the ramp's colour at each x, as the shader computes it. blur: a constant
    ramp's steps blend over that much x (smoothstep; None or 0: hard steps)."""
    stops = np.asarray(stops, dtype=F32)
    out = np.broadcast_to(stops[0, 1:], x.shape + (3,)).astype(F32)
    if constant:
        blur = np.zeros_like(x) if blur is None else blur
        safe = np.where(blur > 0, blur, F32(1))
        for stop in stops[1:]:
            u = clamp((x - (stop[0] - F32(0.5) * blur)) / safe, 0.0, 1.0)
            t = np.where(blur > 0, u * u * (F32(3) - F32(2) * u), (x >= stop[0]).astype(F32))[..., None]
            out = (out * (F32(1) - t) + stop[1:] * t).astype(F32)
        return out
    for previous, stop in zip(stops[:-1], stops[1:]):
        above = (x >= stop[0])[..., None]
        span = max(F32(stop[0] - previous[0]), F32(1e-9))
        t = clamp((x - previous[0]) / span, 0.0, 1.0)[..., None]
        between = previous[1:] + (stop[1:] - previous[1:]) * t
        inside = ((x >= previous[0]) & (x < stop[0]))[..., None]
        out = np.where(above, stop[1:], np.where(inside, between, out)).astype(F32)
    return out


def toon_cpu(inputs, params, frame):
    x = clamp(finite(inputs["ndotl"]), 0.0, 1.0)
    if params["ramp"]:
        base = albedo_or(inputs, params, "base_color")
        blur = np.minimum(fwidth(x), F32(1)) if params["antialias"] else None
        return {"color": premultiply(color_ramp(x, params["ramp"], params["ramp_constant"], blur) * base,
                                     inputs["coverage"])}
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
        Param("ramp", "ramp", [], "a colour ramp over N·L replacing the bands: stops [position, r, g, b] "
              "(empty: the bands); the colour is ramp(N·L) times base_color (or the albedo input)"),
        Param("ramp_constant", "bool", False, "hold each ramp stop's colour until the next (off: linear)"),
    ),
    cpu=toon_cpu,
    # Without a ramp its code is compiled out: llvmpipe runs the ramp's loop even when the
    # uniform branch around it is not taken (+15 ms at 1080p).
    specialize=lambda params, height, objects: {"NPR_TOON_RAMP": int(bool(params["ramp"]))},
    tolerance={"color": Tolerance(1e-5, 0.0, 0.002, "llvmpipe, seeds 0-3: 0 everywhere; floor(N·L·levels) may round "
                                                "either way exactly on a band edge, hence the budget")},
    example={"ndotl": "gbuffer.ndotl", "coverage": "gbuffer.coverage"},
    zero_where="coverage",  # (its colour is premultiplied by it)
)
