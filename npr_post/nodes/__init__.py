"""The node types, one module each (declaration + CPU twin); shaders/<type>.glsl is the GPU side."""

from .composite import COMPOSITE
from .gooch import GOOCH
from .hatching import HATCHING
from .sobel_edges import SOBEL_EDGES
from .toon import TOON

REGISTRY = {node.name: node for node in (TOON, GOOCH, HATCHING, COMPOSITE, SOBEL_EDGES)}
