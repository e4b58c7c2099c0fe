"""composite: lines over the shaded surface over the background ("over" on premultiplied RGBA).

    S     = base                          premultiplied: a shading node's colour·coverage, coverage
    L     = (line_color · l, l)           l = line coverage
    B     = (background · b, b)           b = background_alpha
    color = L over (S over B) = L + (1 − l) · (S + (1 − S.a) · B)
    then, with `edge_type` connected (sobel_edges' per-type coverages), one more layer a type:
    color = T_t over color for t = id, crease, depth, silhouette (the silhouette on top),
    T_t = (type_color_t · a_t, a_t),  a_t = edge_type_t · type_opacity_t

A line off the surface (S.a = 0, b = 0) is the line colour with the line's coverage as alpha:
no mix with the background colour, so no light halo over a dark plate. `lines` unconnected
reads 0 (no lines), and so does `edge_type`: connect `edge_type` instead of `lines` to colour
each kind of line apart. GPU: shaders/composite.glsl.
"""

from __future__ import annotations

import numpy as np

from npr_post.graph.node_types import NodeType, Param, Socket, Tolerance
from npr_post.nodes._math import F32, clamp, finite


LINE_TYPES = ("silhouette", "depth", "crease", "id")  # sobel_edges' edge_type channels, in order


def composite_cpu(inputs, params, frame):
    surface = clamp(finite(inputs["base"]), -1e30, 1e30)  # Inf·0 would be NaN
    surface[..., 3] = clamp(surface[..., 3], 0.0, 1.0)
    lines = inputs.get("lines")  # unconnected: no lines, as the GPU reads 0
    lines = np.zeros(surface.shape[:2], F32) if lines is None else lines
    lines = clamp(finite(lines), 0.0, 1.0)[..., None]
    b = F32(params["background_alpha"])
    background = np.append(np.asarray(params["background"], dtype=F32) * b, b).astype(F32)
    line = np.append(np.asarray(params["line_color"], dtype=F32), F32(1))
    under = surface + (F32(1) - surface[..., 3:4]) * background
    color = (line * lines + (F32(1) - lines) * under).astype(F32)
    types = inputs.get("edge_type")
    if types is not None:
        types = clamp(finite(types), 0.0, 1.0)
        for channel in (3, 2, 1, 0):  # id, crease, depth, then the silhouette on top
            kind = LINE_TYPES[channel]
            a = (types[..., channel:channel + 1] * F32(params[f"{kind}_opacity"])).astype(F32)
            layer = np.append(np.asarray(params[f"{kind}_color"], dtype=F32), F32(1))
            color = (layer * a + (F32(1) - a) * color).astype(F32)
    return {"color": color}



COMPOSITE = NodeType(
    name="composite",
    doc="Lines over the shaded surface over the background colour: the over operator on premultiplied RGBA.",
    inputs=(
        Socket("base", "vec4", "shaded surface, premultiplied linear RGBA (a shading node's colour)"),
        Socket("lines", "float", "line coverage in [0, 1] (unconnected: no lines)", optional=True),
        Socket("edge_type", "vec4", "per-type line coverages (sobel_edges' edge_type: silhouette, depth, crease, "
               "id), each drawn in its own colour and opacity; connect it instead of lines", optional=True),
    ),
    outputs=(Socket("color", "vec4", "linear RGB, premultiplied by its alpha", color=True),),
    params=(
        Param("line_color", "color", [0.0, 0.0, 0.0], "colour of the lines"),
        Param("background", "color", [1.0, 1.0, 1.0], "colour where there is no surface"),
        Param("background_alpha", "float", 0.0, "alpha where there is no surface (1: opaque background)",
              0.0, 1.0),
        *(Param(f"{kind}_color", "color", [0.0, 0.0, 0.0], f"colour of the {kind} lines (edge_type input)")
          for kind in LINE_TYPES),
        *(Param(f"{kind}_opacity", "float", 1.0, f"opacity of the {kind} lines (edge_type input)", 0.0, 1.0)
          for kind in LINE_TYPES),
    ),
    cpu=composite_cpu,
    tolerance={"color": Tolerance(1e-6, 0.0, 0.0, "llvmpipe, seeds 0-3: at most 2.4e-7 (mix and max only)")},
    example={"base": "gbuffer.beauty", "lines": "gbuffer.ndotl"},
)
