"""Sockets several node types declare alike."""

from npr_post.graph.node_types import Socket

# Shading nodes premultiply their colour by it: colour sockets carry premultiplied RGBA.
COVERAGE_INPUT = Socket("coverage", "float", "surface coverage, the colour's alpha (unconnected: gbuffer.coverage)",
                        optional=True, default="gbuffer.coverage")
