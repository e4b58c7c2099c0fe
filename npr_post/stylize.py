"""Stylise a G-buffer through a pipeline: the library side of `npr-post stylize`.

    >>> import npr_post
    >>> from npr_post.stylize import Stylizer
    >>> from npr_post.pipeline import load_pipeline
    >>> stylizer = Stylizer()
    >>> mesh = npr_post.load_mesh("spot")
    >>> gpu = stylizer.render(mesh, npr_post.orbit_camera(*mesh.bounding_sphere(), size=(512, 512)))
    >>> images = stylizer.run(load_pipeline("toon"), gpu)     # {"color": (512, 512, 4) float32}

A mesh is rendered straight into GPU textures (no EXR round trip); a G-buffer
from a file is uploaded once. The same GPU G-buffer can run any number of
pipelines or parameter settings; programs compile once per process.
"""

from __future__ import annotations

import numpy as np

from .camera import DEFAULT_LIGHT, Camera
from .executor import Executor, GpuGBuffer, from_targets, read_value, upload_gbuffer
from .gbuffer import Frame, GBuffer
from .gbuffer_pass import gbuffer_pass, unit_light
from .gl_context import get_context
from .mesh import Mesh
from .pipeline import Pipeline
from .silhouette_pass import line_width_pixels


class Stylizer:
    def __init__(self, ctx=None):
        self.ctx = ctx or get_context()
        self.executor = Executor(self.ctx)

    def render(self, mesh: Mesh, camera: Camera, light=DEFAULT_LIGHT, silhouette_width=None) -> GpuGBuffer:
        """The mesh's G-buffer as GPU textures: the G-buffer pass's own targets, so valid
        until this context's next render.

        silhouette_width: '2' (2 × height / 480 px) or '3px' runs the silhouette pass.
        """
        gpass = gbuffer_pass(self.ctx)
        gpu_mesh = gpass.upload(mesh)
        width = None if silhouette_width is None else line_width_pixels(silhouette_width, camera.height)
        try:
            targets = gpass.draw(gpu_mesh, camera, light, width)
        finally:
            gpu_mesh.release()  # GL keeps the buffers until the queued draw has used them
        frame = Frame.from_matrices(camera.width, camera.height, unit_light(light), camera.world_to_camera,
                                    camera.world_to_ndc)
        return from_targets(targets, frame)

    def upload(self, gbuffer: GBuffer, light=None) -> GpuGBuffer:
        """Upload a CPU G-buffer; `light` re-lights it: N·L is recomputed from its normals."""
        if light is not None:
            gbuffer = relight(gbuffer, light)
        return upload_gbuffer(self.ctx, gbuffer)

    def run(self, pipeline: Pipeline, gbuffer: GpuGBuffer, names=None) -> dict[str, np.ndarray]:
        """Execute the pipeline and read back the named outputs (all by default)."""
        outputs = self.executor.run(pipeline.plan(), gbuffer)
        try:
            return {name: read_value(value, pipeline.output_format(name))
                    for name, value in outputs.items() if names is None or name in names}
        finally:
            self.executor.release_outputs()

    def coverage(self, gbuffer: GpuGBuffer) -> np.ndarray:
        return read_value(gbuffer.roles["coverage"], "float")

    def close(self) -> None:
        self.executor.close()


def relight(gbuffer: GBuffer, light) -> GBuffer:
    """A copy with N·L = dot(N, L) for a new camera-space light (0 off the surface)."""
    from dataclasses import replace

    direction = unit_light(light)
    ndotl = (gbuffer.normal.astype(np.float64) @ direction).astype(np.float32)
    ndotl = np.where(gbuffer.coverage > 0, ndotl, np.float32(0))
    return replace(gbuffer, ndotl=ndotl, light=direction)
