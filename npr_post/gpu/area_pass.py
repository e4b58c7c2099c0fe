"""The area pass (--samples N > 1): each supersample's covered share, from 4x multisampling.

N×N supersampling alone estimates a pixel's covered area from a regular grid of N² points,
which stair-steps along edges near the axes (mean error 0.022 at N = 4 on a sphere's rim).
Here the mesh is drawn once more into a 4x multisampled R32F target — GL's rotated-grid
sample pattern, no depth test: the union of the triangles — and resolved, so every texel of
the supersampled G-buffer knows the share of its 4 samples the surface covers; `gbuffer.coverage`
becomes that share, the alpha the shading nodes premultiply by, and the output resolve then
averages 4N² well-spread samples. A texel covered in part but not at its centre would hold
background data; a second pass (area_spread.frag) gives it its front-most covered neighbour's.
The G-buffer's own 0/1 coverage (the data channel `A`) stays in the packed planes untouched.
"""

from __future__ import annotations

from npr_post.core.camera import GL_FLIP_Y, Camera
from npr_post.core.resources import shader_source
from npr_post.gpu.context import restore_state
from npr_post.gpu.gbuffer_pass import gl_matrix
from npr_post.gpu.pool import MSAA4
from npr_post.gpu.textures import TARGETS


class AreaPass:
    def __init__(self, device):
        self.device = device
        self.ctx = device.ctx
        self.program = self.ctx.program(vertex_shader=shader_source("area.vert"),
                                        fragment_shader=shader_source("area.frag"))

    def release(self) -> None:
        self.program.release()

    def _spread(self, with_albedo: bool):
        source = shader_source("area_spread.frag")
        if with_albedo:
            source = source.replace("#version 450 core\n", "#version 450 core\n#define NPR_ALBEDO\n", 1)
        return self.device.program(source, lambda: self.ctx.program(
            vertex_shader=shader_source("fullscreen.vert"), fragment_shader=source))

    def draw(self, gpu_mesh, camera: Camera, textures: dict, albedo=None):
        """(area texture, spread planes by TARGETS name, spread albedo or None): pooled textures
        the caller owns; `textures` and `albedo` are left as they were."""
        device, ctx, pool = self.device, self.ctx, self.device.pool
        size = (camera.width, camera.height)
        if gpu_mesh.area_vao is None:
            vbo, ibo = gpu_mesh.buffers
            gpu_mesh.area_vao = ctx.vertex_array(self.program, [(vbo, "3f 36x", "in_position")],
                                                 index_buffer=ibo, index_element_size=4)
        multisampled = pool.acquire(size, MSAA4)
        area = pool.acquire(size, 1)
        outputs = [pool.acquire(size, 4) for _ in TARGETS] + ([pool.acquire(size, 4)] if albedo is not None else [])
        try:
            self.program["world_to_camera"].write(gl_matrix(camera.world_to_camera))
            self.program["camera_to_clip"].write(gl_matrix(GL_FLIP_Y @ camera.camera_to_ndc))
            target = device.framebuffer([multisampled])
            target.use()
            ctx.scissor = None
            ctx.viewport = (0, 0, *size)
            target.clear(0.0, 0.0, 0.0, 0.0)
            ctx.enable_only(0)
            gpu_mesh.area_vao.render()
            ctx.copy_framebuffer(device.framebuffer([area]), target)  # the resolve: the mean of each texel's samples
            program, vao = self._spread(albedo is not None)
            inputs = [textures[name] for name in TARGETS] + [area] + ([albedo] if albedo is not None else [])
            names = [*TARGETS, "area"] + (["albedo"] if albedo is not None else [])
            for unit, (name, texture) in enumerate(zip(names, inputs)):
                program[name].value = unit
                texture.use(location=unit)
            program["clip_depth"].value = 0.0
            device.framebuffer(outputs).use()
            vao.render(vertices=3)
            device.check_error("the area pass")
        except BaseException:
            for texture in [area, *outputs]:
                pool.release(texture)
            raise
        finally:
            pool.release(multisampled)
            restore_state(ctx)
        planes = dict(zip(TARGETS, outputs[:len(TARGETS)]))
        return area, planes, (outputs[len(TARGETS)] if albedo is not None else None)
