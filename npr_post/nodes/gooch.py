"""gooch: warm-to-cool technical-illustration shading (Gooch et al. 1998) with Phong highlights.

    k_cool = (0, 0, b) + alpha · k_d,   k_warm = (y, y, 0) + beta · k_d
    t      = (1 + N·L) / 2
    color  = t · k_warm + (1 − t) · k_cool                  the lit side is warm
           + specular · max(R·V, 0)^shininess   where N·L > 0,  R = 2 (N·L) N − L

V is the per-pixel unit vector toward the camera (`gbuffer.view`). The slides
print the blend with k_cool weighted by t; their text, Gooch et al. and
Real-Time Rendering all put warm on the lit side, as here. GPU: shaders/gooch.glsl.
"""

from __future__ import annotations

import numpy as np

from npr_post.graph.node_types import NodeType, Param, Socket, Tolerance
from npr_post.nodes._math import F32, clamp, finite, premultiply
from npr_post.nodes._sockets import COVERAGE_INPUT, NORMAL_INPUT, VIEW_INPUT, albedo_or


def gooch_cpu(inputs, params, frame):
    x = clamp(finite(inputs["ndotl"]), -1.0, 1.0)[..., None]
    kd = albedo_or(inputs, params, "diffuse_color")
    k_cool = np.array([0, 0, params["b"]], dtype=F32) + F32(params["alpha"]) * kd
    k_warm = np.array([params["y"], params["y"], 0], dtype=F32) + F32(params["beta"]) * kd
    t = (F32(1) + x) * F32(0.5)
    color = (t * k_warm + (F32(1) - t) * k_cool).astype(F32)
    if params["specular"] > 0:
        n = clamp(finite(inputs["normal"]), -1.0, 1.0)  # unit normals lie in [-1, 1]; tames Inf
        length = np.linalg.norm(n, axis=-1, keepdims=True)
        n = n / np.where(length > 0, length, F32(1))
        light = np.asarray(frame.light, dtype=F32)
        r = F32(2) * x * n - light
        rv = np.maximum(np.sum(r * clamp(finite(inputs["view"]), -1.0, 1.0), axis=-1, keepdims=True), F32(0))
        highlight = F32(params["specular"]) * np.power(rv, F32(params["shininess"]))
        color = color + np.where((x > 0) & (length > 0), highlight, F32(0))
    return {"color": premultiply(color, inputs["coverage"])}


GOOCH = NodeType(
    name="gooch",
    doc="Gooch warm/cool shading: lit side warm, dark side cool, with an optional Phong highlight.",
    inputs=(
        NORMAL_INPUT,
        Socket("ndotl", "float", "signed N·L"),
        VIEW_INPUT,
        COVERAGE_INPUT,
        Socket("albedo", "vec3", "surface colour per pixel, e.g. gbuffer.albedo (unconnected: diffuse_color)",
               optional=True, fallback="diffuse_color"),
    ),
    outputs=(Socket("color", "vec4", "linear RGB (a highlight may exceed 1), premultiplied by the coverage",
                    color=True),),
    params=(
        Param("b", "float", 0.55, "blue of the cool colour", 0.0, 1.0),
        Param("y", "float", 0.3, "yellow of the warm colour", 0.0, 1.0),
        Param("alpha", "float", 0.25, "share of the diffuse colour in the cool colour", 0.0, 1.0),
        Param("beta", "float", 0.5, "share of the diffuse colour in the warm colour", 0.0, 1.0),
        Param("diffuse_color", "color", [0.55, 0.55, 0.55], "the surface's own colour, k_d"),
        Param("specular", "float", 0.5, "highlight strength; 0 turns it off", 0.0, 10.0),
        Param("shininess", "float", 32.0, "Phong exponent: higher is a smaller highlight", 1.0, 1024.0),
    ),
    cpu=gooch_cpu,
    tolerance={"color": Tolerance(2e-5, 1e-5, 0.0, "llvmpipe, seeds 0-3: at most 5.5e-6; GLSL's pow() in the "
                                              "highlight may be several ULPs off (GLSL 4.50 §4.7.1)")},
    example={"normal": "gbuffer.normal", "ndotl": "gbuffer.ndotl", "view": "gbuffer.view",
             "coverage": "gbuffer.coverage"},
    zero_where="coverage",  # (its colour is premultiplied by it, the view vector's specular too)
)
