"""The area pass (--samples N > 1): each supersample's covered share, from 4x multisampling.

N×N supersampling alone estimates a pixel's covered area from a regular grid of N² points,
which stair-steps along edges near the axes (mean error 0.022 at N = 4 on a sphere's rim).
Here the mesh is drawn once more into a 4x multisampled R8 texture — GL's rotated-grid
sample pattern, no depth test: the union of the triangles — and `area_resolve.frag` averages
each texel's 4 samples, so every texel of the supersampled G-buffer knows the share of the
surface it covers; `gbuffer.coverage` becomes that share, the alpha the shading nodes
premultiply by, and the output resolve then averages 4N² well-spread samples.

A texel covered in part but not at its centre holds background data; `area_spread.frag`
gives it, in place, the data of its front-most covered neighbour. That draw writes only such
rim texels and reads only covered ones, and the flags it tests come from the resolve's own
target, so its reads and writes touch disjoint texels (GL 4.5 §9.3.1's first exception to
the feedback-loop rule). The G-buffer's 0/1 coverage (the data channel `A`) stays 0 there.

A texel covered at its centre but not wholly lies on the outline against the background. The
silhouette line, depth-tested at the centre, is hidden there, so its uncovered part would hold
neither surface nor line: after the resolve, a pinhole of alpha 0.8–0.95 between the fill and
its outline (857 on spot at 960×540, N = 2). `area_lines.frag` gives such a texel
the line coverage of its centre-missed neighbours, blended with MAX into the silhouette target:
lines over the surface then cover it, as they do at N = 1. The line grows inward by at most
that texel (1/N output pixels); its reads and writes are disjoint as the rim fill's are.

All four draws are scissored to the mesh's box on screen (`screen_box`) grown by a texel:
outside it no triangle reaches, the share would be 0 and there is no rim. The share is left
stale there, as the G-buffer's planes are (gbuffer_pass.py); its reads clamp to the box, whose
edge holds 0. On llvmpipe a full-screen draw pays for
every tile of its targets even where the depth test rejects each fragment, so this matters most
to the rim fill, whose targets are the four float planes.
"""

from __future__ import annotations

from npr_post.core.camera import Camera
from npr_post.core.resources import shader_source, with_define
from npr_post.gpu.context import restore_state
from npr_post.gpu.gbuffer_pass import write_camera
from npr_post.gpu.pool import DEPTH, MSAA4, RG16F
from npr_post.gpu.textures import TARGETS


class AreaPass:
    def __init__(self, device):
        self.device = device
        self.ctx = device.ctx
        self.program = self.ctx.program(vertex_shader=shader_source("area.vert"),
                                        fragment_shader=shader_source("area.frag"))

    def release(self) -> None:
        self.program.release()

    def _fullscreen(self, name: str, with_albedo: bool = False):
        source = shader_source(name)
        if with_albedo:
            source = with_define(source, "NPR_ALBEDO")
        return self.device.program(source, lambda: self.ctx.program(
            vertex_shader=shader_source("fullscreen.vert"), fragment_shader=source))

    def draw(self, gpu_mesh, camera: Camera, textures: dict, albedo=None, box=None, silhouette=None):
        """The covered-share texture (RG16F, exact for its k/4 and 0/1: share, centre covered),
        a pooled texture the caller owns. The planes in `textures` (and `albedo`) get their rim
        texels filled in place, and `silhouette` (the silhouette pass's target, None: none) its
        line at the outline's partly covered texels. box: the mesh's `screen_box` grown by a
        texel (None: the whole image); the share is stale outside it."""
        device, ctx, pool = self.device, self.ctx, self.device.pool
        size = (camera.width, camera.height)
        if gpu_mesh.area_vao is None:
            vbo, ibo = gpu_mesh.buffers
            gpu_mesh.area_vao = ctx.vertex_array(self.program, [(vbo, "3f 36x", "in_position")],
                                                 index_buffer=ibo, index_element_size=4)
        multisampled = pool.acquire(size, MSAA4)
        share = pool.acquire(size, RG16F)
        rim_mask = pool.acquire(size, DEPTH)  # depth 1: rim fill, 0.75: rim line, 0 elsewhere (area_resolve.frag)
        scissored = []  # framebuffers are cached: each gets its scissor back in `finally`

        def use(framebuffer, scissor):
            framebuffer.scissor = scissor
            scissored.append(framebuffer)
            framebuffer.use()

        masked = []  # framebuffers drawn over the rim mask without writing it
        try:
            write_camera(self.program, camera)
            target = device.framebuffer([multisampled])
            use(target, box)
            ctx.viewport = (0, 0, *size)
            target.clear(0.0, 0.0, 0.0, 0.0)  # the box only: nothing is drawn outside it
            ctx.enable_only(0)
            gpu_mesh.area_vao.render()

            program, vao = self._fullscreen("area_resolve.frag")
            program["multisampled"].value = 0
            program["pref_coverage"].value = 1
            multisampled.use(location=0)
            textures["pref_coverage"].use(location=1)
            program["clip_depth"].value = 0.0
            # Outside the box the share is left stale, and the rim mask: nothing here draws there.
            use(device.framebuffer([share], rim_mask), box)
            ctx.enable_only(ctx.DEPTH_TEST)
            ctx.depth_func = "1"  # always: the resolve writes the rim mask as its depth
            vao.render(vertices=3)

            program, vao = self._fullscreen("area_spread.frag", albedo is not None)
            planes = [textures[name] for name in TARGETS] + ([albedo] if albedo is not None else [])
            names = [*TARGETS] + (["albedo"] if albedo is not None else [])
            for unit, (name, texture) in enumerate(zip([*names, "share"], [*planes, share])):
                program[name].value = unit
                texture.use(location=unit)
            # The triangle at depth 0.875 passes `<` only over the rim mask's 1s, so llvmpipe
            # skips shading and storing the four float targets everywhere else.
            program["clip_depth"].value = 0.75
            spread_target = device.framebuffer(planes, rim_mask)
            spread_target.depth_mask = False
            masked.append(spread_target)
            use(spread_target, box)
            ctx.depth_func = "<"
            vao.render(vertices=3)

            if silhouette is not None:
                # At depth 0.25 over the mask's 0.75s and 1s; the shader keeps the 0.75s.
                program, vao = self._fullscreen("area_lines.frag")
                program["share"].value = 0
                program["silhouette"].value = 1
                share.use(location=0)
                silhouette.use(location=1)
                program["clip_depth"].value = -0.5
                lines_target = device.framebuffer([silhouette], rim_mask)
                lines_target.depth_mask = False
                masked.append(lines_target)
                use(lines_target, box)
                ctx.enable_only(ctx.DEPTH_TEST | ctx.BLEND)
                ctx.blend_equation = ctx.MAX
                vao.render(vertices=3)
            device.check_error("the area pass")
        except BaseException:
            pool.release(share)
            raise
        finally:
            for framebuffer in masked:
                framebuffer.depth_mask = True
            for framebuffer in scissored:
                framebuffer.scissor = None
            pool.release(multisampled)
            pool.release(rim_mask)
            restore_state(ctx)
        return share
