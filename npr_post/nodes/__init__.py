"""The bundled node types, one module each (declaration + CPU twin; shaders/<type>.glsl is the
GPU side), and the pipelines built from them.

`REGISTRY` is the one table of node types; `load_pipeline` and `parse_pipeline` are the
graph's functions bound to it.
"""

from __future__ import annotations

from npr_post.graph import pipeline as _graph
from npr_post.nodes.anisotropic_kuwahara import ANISOTROPIC_KUWAHARA
from npr_post.nodes.clean_strokes import CLEAN_STROKES
from npr_post.nodes.composite import COMPOSITE
from npr_post.nodes.gooch import GOOCH
from npr_post.nodes.hatching import HATCHING
from npr_post.nodes.highlights import HIGHLIGHTS
from npr_post.nodes.ink_lines import INK_LINES
from npr_post.nodes.kuwahara import KUWAHARA
from npr_post.nodes.paper import PAPER
from npr_post.nodes.sobel_edges import SOBEL_EDGES
from npr_post.nodes.toon import TOON
from npr_post.nodes.xdog import XDOG

REGISTRY = {node.name: node for node in (TOON, GOOCH, HATCHING, HIGHLIGHTS, COMPOSITE, SOBEL_EDGES, PAPER, INK_LINES,
                                         XDOG, KUWAHARA, ANISOTROPIC_KUWAHARA, CLEAN_STROKES)}


def load_pipeline(name: str, overrides: list[str] = ()) -> _graph.Pipeline:
    """A pipeline file by path or bundled name, validated against the bundled node types."""
    return _graph.load_pipeline(name, REGISTRY, overrides)


def parse_pipeline(text: str, source: str = "<pipeline>", overrides: list[str] = ()) -> _graph.Pipeline:
    """Pipeline TOML text, validated against the bundled node types."""
    return _graph.parse_pipeline(text, REGISTRY, source, overrides)
