"""Stylise a G-buffer through a pipeline: the library side of `npr-post stylize`.

    >>> import npr_post
    >>> from npr_post.gpu.stylizer import Stylizer
    >>> from npr_post.graph.pipeline import load_pipeline
    >>> stylizer = Stylizer()
    >>> mesh = npr_post.load_mesh("spot")
    >>> with stylizer.render(mesh, npr_post.orbit_camera(*mesh.bounding_sphere(), size=(512, 512))) as gpu:
    ...     images = stylizer.run(load_pipeline("toon"), gpu)     # {"color": (512, 512, 4) float32}

A mesh is rendered straight into GPU textures (no EXR round trip); a G-buffer
from a file is uploaded once. The same GPU G-buffer can run any number of
pipelines or parameter settings; programs compile once per device. A GPU
G-buffer belongs to its caller until released (or its `with` block ends).
"""

from __future__ import annotations

import functools
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from npr_post.core.camera import DEFAULT_LIGHT, Camera, unit_light
from npr_post.core.errors import UsageError
from npr_post.core.gbuffer import GBuffer
from npr_post.core.units import DEFAULT_LINE_WIDTH, line_width_pixels
from npr_post.graph.pipeline import SOURCE, Pipeline
from npr_post.gpu.device import GpuDevice, default_device
from npr_post.gpu.executor import TEXTURE_COMPONENTS, Executor
from npr_post.gpu.fill import fill_all
from npr_post.gpu.gbuffer_pass import GpuMesh
from npr_post.gpu.pool import RGBA8
from npr_post.gpu.resolve import BOX, POINT, resolve
from npr_post.gpu.textures import (GpuGBuffer, check_size, read_gbuffer_back, read_value, upload_gbuffer,
                                   upload_keys)

if TYPE_CHECKING:
    from npr_post.io.mesh import Mesh


class Stylizer:
    """Renders or uploads G-buffers and runs pipelines on one `GpuDevice`."""

    def __init__(self, device: GpuDevice | None = None, fuse: bool = True):
        """fuse=False runs one GPU pass per node pass (`--no-fuse`: debugging, benchmarks)."""
        self.device = device or default_device()
        self.ctx = self.device.ctx
        self.executor = Executor(self.device, fuse)

    def upload_mesh(self, mesh: "Mesh") -> GpuMesh:
        """The mesh on the GPU, to render from many cameras (a turntable, a benchmark) without
        uploading it again; the caller releases it (or uses it as a context manager)."""
        return self.device.gbuffer_pass.upload(mesh)

    def render(self, mesh: "Mesh | GpuMesh", camera: Camera, light=DEFAULT_LIGHT, silhouette_width=None,
               samples: int = 1, albedo: bool = False, silhouette_reach: float = 0.0,
               silhouette_by_depth: tuple[float, float, float] | None = None) -> GpuGBuffer:
        """The mesh's G-buffer as GPU textures, owned by the caller until released.

        mesh: a Mesh (uploaded for this render) or a GpuMesh from upload_mesh.
        silhouette_width: '2' (2 × height / 480 px) or '3px' runs the silhouette pass.
        samples: N renders N×N samples per output pixel (the camera's size × N); `run` resolves
        the outputs back to the camera's size. Widths stay the same in output pixels.
        albedo: also draw `gbuffer.albedo` (a second geometry pass; pipelines that read it).
        silhouette_reach: with the silhouette pass, also draw `gbuffer.silhouette_proximity`
        that many output pixels out (render does, for saved files).
        silhouette_by_depth: (near_depth, far_depth, far_width): the silhouette far_width times as
        wide at planar depth far_depth, linearly from near_depth (sobel_edges' width by depth).
        """
        gpass = self.device.gbuffer_pass
        width = None if silhouette_width is None else line_width_pixels(silhouette_width, camera.height) * samples
        if samples > 1:
            camera = replace(camera, width=camera.width * samples, height=camera.height * samples)
        reach = float(silhouette_reach) * samples
        if isinstance(mesh, GpuMesh):
            gpu = gpass.draw(mesh, camera, light, width, albedo=albedo, samples=samples, silhouette_reach=reach,
                             silhouette_by_depth=silhouette_by_depth)
        else:
            with gpass.upload(mesh) as gpu_mesh:  # GL keeps the buffers until the queued draw has used them
                gpu = gpass.draw(gpu_mesh, camera, light, width, albedo=albedo, samples=samples,
                                 silhouette_reach=reach, silhouette_by_depth=silhouette_by_depth)
        return gpu

    def upload(self, gbuffer: GBuffer, light=None) -> GpuGBuffer:
        """Upload a CPU G-buffer; `light` re-lights it: N·L is recomputed from its normals."""
        if light is not None:
            gbuffer = relight(gbuffer, light)
        return upload_gbuffer(self.device, gbuffer, functools.partial(fill_all, self.device))

    def reserve(self, pipeline: Pipeline, size: tuple[int, int], names=None, encoded=frozenset(), *,
                upload_roles=None, render: dict | None = None) -> None:
        """Allocate ahead the textures that making a G-buffer of `size` (the output size) and
        then `run(pipeline, …, names, encoded)` on it will take, so that their first touch
        overlaps other work (the EXR decode, the mesh load); the pool keeps them. The G-buffer
        is either a file's, uploaded with the optional roles `upload_roles` (`upload`), or a
        mesh's, drawn with `render` = {samples, silhouette, proximity, albedo} (`render`). A
        size the context or the memory budget refuses reserves nothing (the upload says why)."""
        samples = int((render or {}).get("samples", 1))
        drawn = (size[0] * samples, size[1] * samples)
        try:
            check_size(self.ctx, *drawn)
        except UsageError:
            return
        if names is not None:
            pipeline = pipeline.only(sorted(set(names) & set(pipeline.outputs)))
        encoded = {name for name in encoded if name in pipeline.outputs and pipeline.output_is_color(name)}
        if render is None:
            held = upload_keys(upload_roles or ())
        else:
            shape = {key: bool(value) for key, value in render.items() if key != "samples"}
            held = self.device.gbuffer_pass.keys(**shape, area=samples > 1)
        plan = pipeline.plan()
        self.executor.reserve(plan, drawn, encoded, held=held, resolve=samples)
        if samples > 1:  # _run_supersampled's separately resolved node outputs, one at a time
            passes, resolved = self.executor.resolving_passes(plan, encoded, drawn[1], samples)
            in_shader = set() if resolved is None else (
                {key for key, _ in passes[resolved].writes} | {key for _, key, _ in passes[resolved].encodes})
            for name, ref in pipeline.outputs.items():
                # (a G-buffer role's resolve takes its plane's kind: left to the run)
                if ref.node != SOURCE and str(ref) not in in_shader:
                    key = RGBA8 if name in encoded else TEXTURE_COMPONENTS[pipeline.output_format(name)]
                    self.device.pool.reserve(size, [key])

    def run(self, pipeline: Pipeline, gbuffer: GpuGBuffer, names=None, encoded=frozenset()) -> dict[str, np.ndarray]:
        """Execute the pipeline and read back the named outputs (all by default); the nodes
        that feed none of them do not run. Colour outputs named in `encoded` come back as
        8-bit sRGB with straight alpha, (H, W, 4) uint8, computed in the last shader."""
        if names is not None:
            pipeline = pipeline.only(sorted(set(names) & set(pipeline.outputs)))
        encoded = {name for name in encoded if name in pipeline.outputs and pipeline.output_is_color(name)}
        if gbuffer.samples > 1:
            return self._run_supersampled(pipeline, gbuffer, names, encoded)
        with self.executor.run(pipeline.plan(), gbuffer, encoded=encoded) as outputs:
            return {name: read_value(value, pipeline.output_format(name))
                    for name, value in outputs.items() if names is None or name in names}

    def _run_supersampled(self, pipeline: Pipeline, gbuffer: GpuGBuffer, names, encoded) -> dict[str, np.ndarray]:
        """Run at N× and resolve each output to the output size: node outputs (colour, line
        coverage) by the box filter, G-buffer roles by the centre sample. The last pass
        resolves its own outputs in its shader (Executor.resolving_passes); the rest here."""
        images = {}
        samples = gbuffer.samples
        output_size = (gbuffer.size[0] // samples, gbuffer.size[1] // samples)
        with self.executor.run(pipeline.plan(), gbuffer, encoded=encoded, resolve=samples) as outputs:
            for name, value in outputs.items():
                if names is not None and name not in names:
                    continue
                if tuple(value.texture.size) == output_size:  # resolved (and encoded) in its shader
                    images[name] = read_value(value, pipeline.output_format(name))
                    continue
                mode = POINT if pipeline.outputs[name].node == SOURCE else BOX
                resolved = resolve(self.device, value, gbuffer.samples, mode, encode=name in encoded)
                try:
                    images[name] = read_value(resolved, pipeline.output_format(name))
                finally:
                    self.device.pool.release(resolved.texture)
        return images

    def read(self, gbuffer: GpuGBuffer) -> GBuffer:
        """The GPU G-buffer back on the CPU."""
        return read_gbuffer_back(gbuffer)

    def coverage(self, gbuffer: GpuGBuffer) -> np.ndarray:
        """The coverage role at the texture size (N× the output size when supersampled): 0/1, or
        with samples > 1 each supersample's covered share of its 4 multisamples (the area pass)."""
        return read_value(gbuffer.complete(["coverage"]).roles["coverage"], "float")

    def close(self) -> None:
        """Nothing to release of its own: the device owns the GPU objects (GpuDevice.close)."""


def relight(gbuffer: GBuffer, light) -> GBuffer:
    """A copy with N·L = dot(N, L) for a new camera-space light (0 off the surface)."""
    direction = unit_light(light)
    ndotl = (gbuffer.normal.astype(np.float64) @ direction).astype(np.float32)
    ndotl = np.where(gbuffer.coverage > 0, ndotl, np.float32(0))
    return replace(gbuffer, ndotl=ndotl, light=direction)


# How far a saved G-buffer's silhouette proximity reaches (pixels): its silhouette can be drawn
# again at any width up to this (sobel_edges' silhouette_width).
SAVED_SILHOUETTE_REACH = 32.0


def render_gbuffer(mesh: "Mesh | GpuMesh", camera: Camera, light=DEFAULT_LIGHT, device: GpuDevice | None = None,
                   silhouette_width=DEFAULT_LINE_WIDTH) -> GBuffer:
    """Render `mesh` (or one uploaded already) seen by `camera` and return the G-buffer on the
    CPU, as `render` saves it: with albedo, and with the silhouette's proximity out to
    SAVED_SILHOUETTE_REACH pixels.

    silhouette_width: '2' (2 × height / 480 px), '3px', or None for no silhouette pass.
    """
    stylizer = Stylizer(device)
    with stylizer.render(mesh, camera, light, silhouette_width, albedo=True,
                         silhouette_reach=SAVED_SILHOUETTE_REACH) as gpu:
        gbuffer = stylizer.read(gpu)
    return gbuffer
