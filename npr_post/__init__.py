"""npr_post: non-photorealistic rendering as an image-space compositing step.

Render a mesh's G-buffer on a headless OpenGL context, save it as an EXR file
and load it back:

    >>> import npr_post
    >>> mesh = npr_post.load_mesh("spot")                       # bundled mesh
    >>> camera = npr_post.orbit_camera(*mesh.bounding_sphere(), size=(512, 512))
    >>> gbuffer = npr_post.render_gbuffer(mesh, camera)
    >>> npr_post.write_gbuffer(gbuffer, "spot.exr")
    >>> same = npr_post.read_gbuffer("spot.exr")

The names below are loaded on first use, so `import npr_post` (or any one
layer, e.g. `npr_post.graph`) costs no OpenGL, OpenCV or OpenEXR import.
Layers, bottom up: core → graph → nodes → gpu | io → tools → cli.
"""

from __future__ import annotations

from importlib import import_module

from npr_post.core.version import __version__

# Public name → the module that defines it.
_EXPORTS = {
    "Camera": "npr_post.core.camera",
    "orbit_camera": "npr_post.core.camera",
    "GBuffer": "npr_post.core.gbuffer",
    "NprError": "npr_post.core.errors",
    "UsageError": "npr_post.core.errors",
    "InputError": "npr_post.core.errors",
    "GLContextError": "npr_post.core.errors",
    "Mesh": "npr_post.io.mesh",
    "load_mesh": "npr_post.io.mesh",
    "read_gbuffer": "npr_post.io.gbuffer_file",
    "write_gbuffer": "npr_post.io.gbuffer_file",
    "load_pipeline": "npr_post.nodes",
    "GpuDevice": "npr_post.gpu.device",
    "Stylizer": "npr_post.gpu.stylizer",
    "render_gbuffer": "npr_post.gpu.stylizer",
}

__all__ = ["__version__", *sorted(_EXPORTS)]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'npr_post' has no attribute '{name}'")
    value = getattr(import_module(module), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__():
    return __all__
