"""hatching: black-and-white pencil strokes that follow the UVs and stick to the surface.

    x      = clamp(N·L, 0, 1)
    wobble = noise_amount · noise(Pref · noise_scale, seed)       3D noise: strokes do not swim
    s_i    = frequency · (uv · d_i) + wobble,  d_1 at `angle`, d_2 at angle + cross_angle
    width_1 = stroke_width · (1 − x)                              wider as the surface darkens
    width_2 = stroke_width · clamp((cross_tone − x) / cross_tone, 0, 1)   crossing strokes in the darkest tones
    ink_i  = box filter, over w_i = fwidth(s_i), of a pulse train of strokes width_i wide centred on integers
    ink    = 1 − (1 − ink_1)(1 − ink_2),   color = mix(paper_color, ink_color, ink)

The pulse train is filtered analytically: with I(t) = floor(t)·width + min(fract(t), width)
its integral, coverage = (I(s + w/2 + width/2) − I(s − w/2 + width/2)) / w. Strokes thinner
than a pixel fade to their mean ink instead of aliasing, and never moiré. GPU: shaders/hatching.glsl.
"""

from __future__ import annotations

import numpy as np

from npr_post.graph.node_types import NodeType, Param, Socket, Tolerance
from npr_post.nodes._math import F32, clamp, finite, fwidth, premultiply
from npr_post.nodes._sockets import COVERAGE_INPUT
from npr_post.nodes.noise import gradient_noise

MIN_FILTER_WIDTH = 1e-4


def stroke_integral(t, width):
    return np.floor(t) * width + np.minimum(t - np.floor(t), width)


def stroke_coverage(s, width, w):
    shift = F32(0.5) * width
    return ((stroke_integral(s + F32(0.5) * w + shift, width)
             - stroke_integral(s - F32(0.5) * w + shift, width)) / w).astype(F32)


def hatching_cpu(inputs, params, frame):
    x = clamp(finite(inputs["ndotl"]), 0.0, 1.0)
    uv = clamp(finite(inputs["uv"]), -1e6, 1e6)  # bounded, so Inf inputs stay finite
    pref = clamp(finite(inputs["pref"]), -1e6, 1e6)
    wobble = F32(params["noise_amount"]) * gradient_noise(pref * F32(params["noise_scale"]), params["seed"])
    inks = []
    for angle, width in (
        (params["angle"], F32(params["stroke_width"]) * (F32(1) - x)),
        (params["angle"] + params["cross_angle"], _cross_width(x, params)),
    ):
        a = np.radians(F32(angle)).astype(F32)
        s = (F32(params["frequency"]) * (uv[..., 0] * np.cos(a) + uv[..., 1] * np.sin(a)) + wobble).astype(F32)
        w = np.maximum(fwidth(s), F32(MIN_FILTER_WIDTH))
        inks.append(stroke_coverage(s, width, w))
    ink = (F32(1) - (F32(1) - inks[0]) * (F32(1) - inks[1]))[..., None]
    paper = np.asarray(params["paper_color"], dtype=F32)
    pencil = np.asarray(params["ink_color"], dtype=F32)
    return {"color": premultiply(paper * (F32(1) - ink) + pencil * ink, inputs["coverage"])}


def _cross_width(x, params):
    tone = F32(params["cross_tone"])
    if tone <= 0:
        return np.zeros_like(x)
    return F32(params["stroke_width"]) * clamp((tone - x) / tone, 0.0, 1.0)


HATCHING = NodeType(
    name="hatching",
    doc="Pencil hatching: UV-aligned strokes, wider where darker, crossed in the darkest tones, "
        "wobbled by 3D noise of the rest position, anti-aliased by screen-space derivatives.",
    inputs=(
        Socket("uv", "vec2", "texture coordinates the strokes follow"),
        Socket("ndotl", "float", "signed N·L: the tone"),
        Socket("pref", "vec3", "rest position: where the noise sticks"),
        COVERAGE_INPUT,
    ),
    outputs=(Socket("color", "vec4", "linear RGB, premultiplied by the coverage", color=True),),
    params=(
        Param("frequency", "float", 150.0, "strokes per UV unit", 0.0, 10000.0),
        Param("angle", "float", 45.0, "stroke direction in UV space, degrees", -360.0, 360.0),
        Param("stroke_width", "float", 0.7, "stroke width at full darkness, as a share of the spacing", 0.0, 1.0),
        Param("cross_tone", "float", 0.35, "N·L below which crossing strokes appear (0: never)", 0.0, 1.0),
        Param("cross_angle", "float", 90.0, "angle between the two stroke directions, degrees", -180.0, 180.0),
        Param("noise_amount", "float", 0.35, "stroke wobble, in stroke spacings", 0.0, 100.0),
        Param("noise_scale", "float", 4.0, "noise frequency per unit of rest position", 0.0, 1.0e6),
        Param("seed", "int", 1, "noise seed", 0, 2**31 - 1),
        Param("ink_color", "color", [0.08, 0.08, 0.1], "pencil colour"),
        Param("paper_color", "color", [1.0, 1.0, 1.0], "paper colour"),
    ),
    cpu=hatching_cpu,
    tolerance={"color": Tolerance(1e-4, 0.0, 0.01, "llvmpipe, seeds 0-3: 2.7e-5 away from stroke edges, 2.2e-4 on "
                                               "them (the noise's exp2/fract and the box filter's slope)")},
    example={"uv": "gbuffer.uv", "ndotl": "gbuffer.ndotl", "pref": "gbuffer.pref", "coverage": "gbuffer.coverage"},
)
