"""The silhouette geometry pass: the `silhouette` channel of the G-buffer (SPEC §2).

The slides' OpenGL recipe — fill the faces, then draw the back faces as lines
and let the depth test keep the parts that peek out around the object — with
the lines expanded into anti-aliased screen-space quads by a geometry shader
(shaders/silhouette.geom). It runs right after the G-buffer pass, against that
pass's depth buffer (both faces of open meshes are filled there), into its own
R32F target, blended with MAX.

Width follows Freestyle's convention by default: `2` means 2 × height / 480
pixels, so lines keep their share of the image at any resolution; `3px` is an
absolute width in pixels.
"""

from __future__ import annotations

import numpy as np

from npr_post.core.camera import GL_FLIP_Y, Camera
from npr_post.core.resources import shader_source
from npr_post.gpu.context import restore_state
from npr_post.gpu.gbuffer_pass import gl_matrix

# NDC depth added to the line quads, so that edges of visible back faces fail against
# their own fill; a few 24-bit depth steps over the pass's tight near/far range.
DEPTH_BIAS = 2e-5


class SilhouettePass:
    """The silhouette pass's program on one device (made by `GpuDevice.silhouette_pass`)."""

    def __init__(self, device):
        self.device = device
        self.ctx = device.ctx
        self.program = self.ctx.program(vertex_shader=shader_source("silhouette.vert"),
                                        geometry_shader=shader_source("silhouette.geom"),
                                        fragment_shader=shader_source("silhouette.frag"))
        # GL_FLIP_Y mirrors screen space: a front (counter-clockwise) face then has negative area.
        self.program["front_sign"].value = float(np.sign(np.linalg.det(GL_FLIP_Y[:2, :2])))
        self.program["depth_bias"].value = DEPTH_BIAS

    def release(self) -> None:
        self.program.release()

    def vertex_array(self, gpu_mesh):
        """The mesh's buffers seen through this pass's program (made once per mesh)."""
        if gpu_mesh.silhouette_vao is None:
            vbo, ibo = gpu_mesh.buffers
            gpu_mesh.silhouette_vao = self.ctx.vertex_array(
                self.program, [(vbo, "3f 36x", "in_position")], index_buffer=ibo, index_element_size=4)
        return gpu_mesh.silhouette_vao

    def draw(self, gpu_mesh, camera: Camera, framebuffer, width_pixels: float) -> None:
        """Draw into `framebuffer` (the silhouette target over the G-buffer pass's depth),
        depth-tested against that depth and never writing it."""
        ctx = self.ctx
        self.program["world_to_camera"].write(gl_matrix(camera.world_to_camera))
        self.program["camera_to_clip"].write(gl_matrix(GL_FLIP_Y @ camera.camera_to_ndc))
        self.program["viewport"].value = (float(camera.width), float(camera.height))
        self.program["width"].value = float(width_pixels)
        self.program["half_width"].value = float(width_pixels) + 1.0
        framebuffer.use()
        framebuffer.depth_mask = False
        try:
            framebuffer.clear(0.0, 0.0, 0.0, 0.0)
            if width_pixels > 0:
                ctx.enable_only(ctx.DEPTH_TEST | ctx.BLEND)
                ctx.depth_func = "<="
                ctx.blend_equation = ctx.MAX
                self.vertex_array(gpu_mesh).render()
        finally:
            framebuffer.depth_mask = True
            restore_state(ctx)
        self.device.check_error("the silhouette pass")
