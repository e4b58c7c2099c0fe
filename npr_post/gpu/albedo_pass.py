"""The albedo pass: SPEC §2's `albedo` role, drawn after the G-buffer pass when asked for.

The mesh is drawn again with the same (invariant) transform into one RGBA32F target, the
depth test EQUAL against the G-buffer pass's depth and no depth writes, so exactly its
visible fragments write their colour: the per-vertex factor times, per object, the object's
sRGB texture (mip-mapped, trilinear and anisotropic). The target is cleared to 0 first (the
background). It costs a second geometry pass, so it runs only for pipelines that read
`gbuffer.albedo` and for `render`, which writes every channel.
"""

from __future__ import annotations

import logging

import numpy as np

from npr_post.core.camera import Camera
from npr_post.core.resources import shader_source
from npr_post.gpu.context import restore_state, show_front_faces
from npr_post.gpu.gbuffer_pass import write_camera

GL_SRGB8_ALPHA8 = 0x8C43
log = logging.getLogger("npr_post")


class AlbedoPass:
    def __init__(self, device):
        self.device = device
        self.ctx = device.ctx
        self.program = self.ctx.program(vertex_shader=shader_source("albedo.vert"),
                                        fragment_shader=shader_source("albedo.frag"))
        self.white = self.ctx.texture((1, 1), 4, bytes([255, 255, 255, 255]), internal_format=GL_SRGB8_ALPHA8)

    def release(self) -> None:
        self.program.release()
        self.white.release()

    def _resources(self, gpu_mesh):
        """The mesh's albedo vertex array and textures, uploaded on first use."""
        if gpu_mesh.albedo_vao is None:
            ctx = self.ctx
            vbo, ibo = gpu_mesh.buffers
            colours = ctx.buffer(np.ascontiguousarray(gpu_mesh.albedo, dtype=np.float32))
            gpu_mesh.albedo_vao = ctx.vertex_array(
                self.program, [(vbo, "3f 24x 2f 4x", "in_position", "in_uv"), (colours, "3f", "in_albedo")],
                index_buffer=ibo, index_element_size=4)
            gpu_mesh.albedo_buffers = [colours]
            limit = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
            for index, image in enumerate(gpu_mesh.textures):
                height, width = image.shape[:2]
                if max(width, height) > limit:  # the factor alone, rather than a GPU failure
                    log.warning("warning: a %dx%d texture is over this GL's %d: its material colour is used",
                                width, height, limit)
                    gpu_mesh.object_texture = [-1 if t == index else t for t in gpu_mesh.object_texture]
                    image = np.full((1, 1, 4), 255, np.uint8)
                    height, width = 1, 1
                texture = ctx.texture((width, height), 4, np.ascontiguousarray(image), internal_format=GL_SRGB8_ALPHA8)
                texture.build_mipmaps()
                texture.filter = (ctx.LINEAR_MIPMAP_LINEAR, ctx.LINEAR)
                texture.anisotropy = 16.0
                gpu_mesh.albedo_buffers.append(texture)
        return gpu_mesh.albedo_vao, gpu_mesh.albedo_buffers[1:]

    def draw(self, gpu_mesh, camera: Camera, framebuffer, cull: bool) -> None:
        """Draw into `framebuffer` (the albedo target over the G-buffer pass's depth)."""
        ctx = self.ctx
        vao, textures = self._resources(gpu_mesh)
        write_camera(self.program, camera)
        self.program["base_color_texture"].value = 0
        framebuffer.use()
        framebuffer.depth_mask = False
        try:
            framebuffer.clear(0.0, 0.0, 0.0, 0.0)
            show_front_faces(ctx, cull, ctx.DEPTH_TEST)  # (as the G-buffer pass)
            ctx.depth_func = "=="
            for (first, count), index in zip(gpu_mesh.object_faces, gpu_mesh.object_texture):
                texture = textures[index] if index >= 0 else self.white
                self.program["textured"].value = index >= 0
                texture.use(location=0)
                vao.render(vertices=count * 3, first=first * 3)
        finally:
            framebuffer.depth_mask = True
            restore_state(ctx)
        self.device.check_error("the albedo pass")
