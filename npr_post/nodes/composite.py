"""composite: lines over a shaded base, the background colour where there is no surface.

    surface = mix(background, base, coverage)
    rgb     = mix(surface, line_color, lines)
    alpha   = max(coverage, lines, background_alpha)

Lines may lie outside the coverage (silhouettes do): they count toward alpha.
`lines` unconnected reads 0 (no lines); `coverage` unconnected reads gbuffer.coverage.
GPU: shaders/composite.glsl.
"""

from __future__ import annotations

import numpy as np

from npr_post.graph.node_types import NodeType, Param, Socket, Tolerance
from npr_post.nodes._math import F32, clamp, finite


def composite_cpu(inputs, params, frame):
    coverage = clamp(finite(inputs["coverage"]), 0.0, 1.0)[..., None]
    lines = clamp(finite(inputs["lines"]), 0.0, 1.0)[..., None]
    base = clamp(finite(inputs["base"]), -1e30, 1e30)  # Inf·0 would be NaN
    background = np.asarray(params["background"], dtype=F32)
    line_color = np.asarray(params["line_color"], dtype=F32)
    surface = background * (F32(1) - coverage) + base * coverage
    rgb = surface * (F32(1) - lines) + line_color * lines
    alpha = np.maximum(np.maximum(coverage, lines), F32(params["background_alpha"]))
    return {"color": np.concatenate([rgb, alpha], axis=-1).astype(F32)}


COMPOSITE = NodeType(
    name="composite",
    doc="Lays a line mask over a base colour and fills the background where coverage is 0.",
    inputs=(
        Socket("base", "vec3", "shaded colour, linear RGB"),
        Socket("lines", "float", "line coverage in [0, 1] (unconnected: no lines)", optional=True),
        Socket("coverage", "float", "surface coverage (unconnected: gbuffer.coverage)", optional=True,
               default="gbuffer.coverage"),
    ),
    outputs=(Socket("color", "vec4", "linear RGB and (straight) alpha", color=True),),
    params=(
        Param("line_color", "color", [0.0, 0.0, 0.0], "colour of the lines"),
        Param("background", "color", [1.0, 1.0, 1.0], "colour where there is no surface"),
        Param("background_alpha", "float", 0.0, "alpha where there is no surface (1: opaque background)",
              0.0, 1.0),
    ),
    cpu=composite_cpu,
    tolerance={"color": Tolerance(1e-6, 0.0, 0.0, "llvmpipe, seeds 0-3: at most 2.4e-7 (mix and max only)")},
    example={"base": "gbuffer.pref", "lines": "gbuffer.ndotl", "coverage": "gbuffer.coverage"},
)
