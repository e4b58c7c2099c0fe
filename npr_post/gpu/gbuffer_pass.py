"""The G-buffer geometry pass: one draw of the mesh into three RGBA32F targets.

Targets (see shaders/gbuffer.frag and `textures.LAYOUT`): normal_depth,
pref_coverage, uv_ndotl_id, plus a depth renderbuffer for visibility and the
silhouette pass's R32F target, all taken from the device's pool. Only the depth
buffer is cleared; the background texels are filled afterwards by one full-screen
triangle that passes the depth test only where no surface was drawn
(shaders/gbuffer_background.frag).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from npr_post.core.camera import DEFAULT_LIGHT, GL_FLIP_Y, Camera, unit_light
from npr_post.core.gbuffer import BACKGROUND_DEPTH, Frame
from npr_post.core.resources import shader_source
from npr_post.gpu.context import restore_state
from npr_post.gpu.textures import TARGETS, GpuGBuffer, check_size, role_values

if TYPE_CHECKING:  # the pass reads a mesh's arrays; it does not load files
    from npr_post.io.mesh import Mesh

_VERTEX_FORMAT = "3f 3f 3f 2f 1f"
_VERTEX_ATTRIBUTES = ("in_position", "in_rest", "in_normal", "in_uv", "in_id")


@dataclass
class GpuMesh:
    """A mesh uploaded once: interleaved vertex buffer, index buffer, vertex array."""

    vao: object
    buffers: tuple
    triangle_count: int
    uv_source: str
    silhouette_vao: object = None  # made by the silhouette pass on first use

    def release(self) -> None:
        self.vao.release()
        if self.silhouette_vao is not None:
            self.silhouette_vao.release()
        for buffer in self.buffers:
            buffer.release()

    def __enter__(self) -> "GpuMesh":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def gl_matrix(matrix: np.ndarray) -> bytes:
    """GLSL mat4 uniforms are column-major: numpy's row-major transpose."""
    return np.ascontiguousarray(matrix.T, dtype=np.float32).tobytes()


class GBufferPass:
    """The G-buffer pass's programs on one device (made by `GpuDevice.gbuffer_pass`)."""

    def __init__(self, device):
        self.device = device
        ctx = device.ctx
        self.program = ctx.program(vertex_shader=shader_source("gbuffer.vert"),
                                   fragment_shader=shader_source("gbuffer.frag"))
        self.background, self.fullscreen = device.program("gbuffer_background", lambda: ctx.program(
            vertex_shader=shader_source("fullscreen.vert"), fragment_shader=shader_source("gbuffer_background.frag")))
        self.background["clip_depth"].value = 1.0
        self.background["background_depth"].value = BACKGROUND_DEPTH

    def release(self) -> None:
        self.program.release()  # the background program belongs to the device's table

    def upload(self, mesh: "Mesh") -> GpuMesh:
        """Copy a mesh to the GPU once; draw it from any camera afterwards. The caller
        releases it (or uses it as a context manager)."""
        ctx = self.device.ctx
        vertices = np.concatenate(
            [mesh.positions, mesh.rest, mesh.normals, mesh.uvs, mesh.object_id[:, None]], axis=1)
        vbo = ctx.buffer(np.ascontiguousarray(vertices, dtype=np.float32))
        ibo = ctx.buffer(np.ascontiguousarray(mesh.faces, dtype=np.uint32))
        vao = ctx.vertex_array(self.program, [(vbo, _VERTEX_FORMAT, *_VERTEX_ATTRIBUTES)],
                               index_buffer=ibo, index_element_size=4)
        return GpuMesh(vao, (vbo, ibo), mesh.triangle_count, mesh.uv_source)

    def draw(self, gpu_mesh: GpuMesh, camera: Camera, light=DEFAULT_LIGHT,
             silhouette_width: float | None = None) -> GpuGBuffer:
        """Render the G-buffer into pooled GPU textures (nothing is read back).

        The caller owns the result until it releases it. silhouette_width: line width in
        pixels for the silhouette pass; None skips it.
        """
        device, ctx = self.device, self.device.ctx
        size = (camera.width, camera.height)
        check_size(ctx, *size)
        light = unit_light(light)
        pool = device.pool
        textures = {name: pool.acquire(size, 4) for name in TARGETS}
        owned = list(textures.values())
        depth = pool.acquire(size, "depth")
        silhouette = None
        try:
            framebuffer = device.framebuffer([textures[n] for n in TARGETS], depth)
            self.program["world_to_camera"].write(gl_matrix(camera.world_to_camera))
            self.program["camera_to_clip"].write(gl_matrix(GL_FLIP_Y @ camera.camera_to_ndc))
            self.program["light"].value = tuple(float(c) for c in light)
            device.framebuffer([], depth).clear(depth=1.0)  # depth only: the background pass fills colour
            framebuffer.use()
            ctx.enable_only(ctx.DEPTH_TEST)  # no culling: open meshes are two-sided
            ctx.front_face = "cw"  # GL_FLIP_Y mirrors the winding of counter-clockwise front faces
            ctx.depth_func = "<"
            gpu_mesh.vao.render()
            # Background: far-plane triangle, passes where depth is still the cleared 1.0.
            ctx.depth_func = "<="
            framebuffer.depth_mask = False
            try:
                self.fullscreen.render(vertices=3)
            finally:
                framebuffer.depth_mask = True
            restore_state(ctx)
            device.check_error("the G-buffer pass")
            if silhouette_width is not None:
                silhouette = pool.acquire(size, 1)
                owned.append(silhouette)
                device.silhouette_pass.draw(gpu_mesh, camera, device.framebuffer([silhouette], depth),
                                            silhouette_width)
        except BaseException:
            for texture in owned:
                pool.release(texture)
            raise
        finally:
            restore_state(ctx)
            pool.release(depth)  # only the passes here test against it
        frame = Frame.from_matrices(camera.width, camera.height, light, camera.world_to_camera, camera.world_to_ndc)
        return GpuGBuffer(frame, role_values(textures, silhouette), camera.world_to_camera.copy(),
                          camera.world_to_ndc.copy(), light, gpu_mesh.uv_source, pool, owned)
