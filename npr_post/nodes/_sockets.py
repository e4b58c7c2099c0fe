"""Sockets several node types declare alike."""

import numpy as np

from npr_post.graph.node_types import Socket

# Shading nodes premultiply their colour by it: colour sockets carry premultiplied RGBA.
COVERAGE_INPUT = Socket("coverage", "float", "surface coverage, the colour's alpha (unconnected: gbuffer.coverage)",
                        optional=True, default="gbuffer.coverage")


# What a line node outputs (sobel_edges, and clean_strokes after it): the line coverage, and
# each line type's own, which composite and ink_lines style apart.
LINE_OUTPUTS = (
    Socket("edges", "float", "line coverage in [0, 1]"),
    Socket("edge_type", "vec4", "per line type coverage: silhouette, depth, normal (crease), id"),
)


# The shading inputs of the nodes that light by the view: gooch's highlight, highlights' rim and band.
NORMAL_INPUT = Socket("normal", "vec3", "unit camera-space normal (gbuffer.normal)")
VIEW_INPUT = Socket("view", "vec3", "unit vector toward the camera (gbuffer.view)")


def albedo_or(inputs: dict, params: dict, fallback: str) -> np.ndarray:
    """The CPU twins' side of an `albedo` input with a fallback parameter: the per-pixel colour
    (H, W, 3) when connected, else the parameter's colour; finite and at least 0, like the GLSL."""
    albedo = inputs.get("albedo")
    if albedo is None:
        return np.asarray(params[fallback], dtype=np.float32)
    albedo = np.where(np.isnan(albedo), np.float32(0), np.asarray(albedo, dtype=np.float32))
    return np.minimum(np.maximum(albedo, np.float32(0)), np.float32(1e30))
