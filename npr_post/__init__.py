"""npr_post: non-photorealistic rendering as an image-space compositing step.

Render a mesh's G-buffer on a headless OpenGL context, save it as an EXR file
and load it back:

    >>> import npr_post
    >>> mesh = npr_post.load_mesh("spot")                       # bundled mesh
    >>> camera = npr_post.orbit_camera(*mesh.bounding_sphere(), size=(512, 512))
    >>> gbuffer = npr_post.render_gbuffer(mesh, camera)
    >>> npr_post.write_gbuffer(gbuffer, "spot.exr")
    >>> same = npr_post.read_gbuffer("spot.exr")
"""

__version__ = "0.1.0"

from .camera import Camera, orbit_camera  # noqa: E402
from .errors import GLContextError, InputError, NprError, UsageError  # noqa: E402
from .gbuffer import GBuffer  # noqa: E402
from .gbuffer_file import read_gbuffer, write_gbuffer  # noqa: E402
from .gbuffer_pass import render_gbuffer  # noqa: E402
from .mesh import Mesh, load_mesh  # noqa: E402

__all__ = [
    "Camera", "GBuffer", "GLContextError", "InputError", "Mesh", "NprError", "UsageError",
    "load_mesh", "orbit_camera", "read_gbuffer", "render_gbuffer", "write_gbuffer",
]
