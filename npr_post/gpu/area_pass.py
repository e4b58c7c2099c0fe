"""The area pass (--samples N > 1): each supersample's covered share, from 4x multisampling.

N×N supersampling alone estimates a pixel's covered area from a regular grid of N² points,
which stair-steps along edges near the axes (mean error 0.022 at N = 4 on a sphere's rim).
Here the mesh is drawn once more into a 4x multisampled R8 texture — GL's rotated-grid
sample pattern, no depth test: the union of the triangles (of the front faces where the
G-buffer pass culls, which cover the same) — and the mean of a texel's 4
samples is the share of it the surface covers (area_common.glsl). `gbuffer.coverage`
(pref_coverage's A) becomes that share, the alpha the shading nodes premultiply by, and the
output resolve then averages 4N² well-spread samples. The G-buffer pass wrote 0 or 1 there, for
the texel's centre, and the same into an R8 flags target (`centre`) that nothing here writes.

Three draws follow, each acting only on the texels whose share is partial — the rim — and
discarding every other fragment:

- `area_spread.frag`: a texel covered in part but not at its centre holds background data; it
  takes, in place, the data of its front-most covered neighbour, so that it is shaded with
  the surface's colour. It reads the planes only at centre-covered texels, which it never
  writes: disjoint texels (GL 4.5 §9.3.1's first exception to the feedback-loop rule).
- `area_lines.frag`: a texel covered at its centre but not wholly lies on the outline against
  the background. The silhouette line, depth-tested at the centre, is hidden there, so its
  uncovered part held neither surface nor line: after the resolve, a pinhole of alpha 0.8–0.95
  between the fill and its outline (857 on spot at 960×540, N = 2). It takes the line coverage
  of its centre-missed neighbours (blended with MAX), so lines over the surface cover it, as at
  N = 1; the line grows inward by at most that texel (1/N output pixels).
- `area_share.frag`: writes the share into A (colour-masked to A), where it differs from the
  centre's 0 or 1. It reads only the multisamples and the flags.

Where the rim is: for a mesh that no clip plane cuts, the outline of the union of its
triangles lies on its contour edges (a front face beside a back face) and its one-face edges
(open boundaries, non-manifold or inconsistently wound edges), so the three draws are quads of
`OUTLINE_REACH` texels around those (SilhouettePass.outline_quads: the edge test's contour
edges, the same when the silhouette pass has just run; silhouette.vert's quads), a few
thousand fragments instead of the mesh's screen box. For a mesh cut by the near or far plane
(or no edge test on this GL) they are full-screen triangles, scissored to that box: each then
shades the whole box, slower than the rim mask that used to let them skip it. Measured on spot
at 1080p with N = 2 (4K supersamples, hand-timed, interleaved), the whole area pass: 32 ms
when the shares were resolved into their own texture over the box (with a rim mask that let
the later draws skip the rest), 14–16 ms with the quads, 11.5 with the multisampled draw
culled (7.6 → 3.8 ms).

All the draws are scissored to the mesh's box on screen (`screen_box`) grown by a texel:
outside it no triangle reaches, and the multisampled texture is left stale there. With the
quads it is cleared only under quads a texel wider (`area_clear.frag`), the only texels the rim
draws read it at: the whole area pass 15.2 → 13.4 ms in a later interleaved run (the machine's
speed drifts between runs, hence its 11.5 above).
"""

from __future__ import annotations

from typing import NamedTuple

from npr_post.core.camera import Camera
from npr_post.core.resources import shader_source, with_define
from npr_post.gpu.context import restore_state, scissoring, show_front_faces
from npr_post.gpu.gbuffer_pass import write_camera
from npr_post.gpu.pool import MSAA4
from npr_post.gpu.textures import TARGETS

# Texels the rim quads reach either side of a contour edge and past its ends. A texel is
# partly covered only where the outline passes within 0.40 texel of its centre under GL's usual
# 4x pattern (samples at (±0.375, ±0.125), (±0.125, ±0.375)), within 0.71 under any pattern;
# 1 also holds an edge-on sliver's far edge, which the edge test may not count as contour.
# (The tests see 0.5 suffice and 0.25 miss texels.)
OUTLINE_REACH = 1.0


class _Draw(NamedTuple):
    """One of the area pass's full-box draws after the union draw."""

    shader: str
    targets: list  # the textures it writes
    reads: dict  # {sampler uniform: texture}, besides the multisampled coverage and centre flags
    mask: tuple | None = None  # colour mask; None: every channel
    reads_albedo: bool = False
    blends: bool = False  # by MAX over what the targets hold


class AreaPass:
    """The area pass's programs on one device (made by `GpuDevice.area_pass`)."""

    def __init__(self, device):
        self.device = device
        self.ctx = device.ctx
        self.program = self.ctx.program(vertex_shader=shader_source("area.vert"),
                                        fragment_shader=shader_source("area.frag"))

    def release(self) -> None:
        self.program.release()  # the rim draws' programs belong to the device's table

    def _program(self, name: str, with_albedo: bool, quads: bool):
        """(program, vertex array) of one rim draw, from the device's table: over the outline's
        quads (silhouette.vert's), or a full-screen triangle. The source is built only on the
        first call."""
        def source() -> str:
            text = shader_source(name)
            return with_define(text, "NPR_ALBEDO") if with_albedo else text

        key = f"area {name} albedo={with_albedo} quads={quads}"
        if not quads:
            return self.device.fullscreen_program(source, key)
        return self.device.program(key, lambda: self.ctx.program(vertex_shader=shader_source("silhouette.vert"),
                                                                 fragment_shader=source()))

    def _draw_quads(self, program, vao, camera: Camera, outline, reach: float) -> None:
        """Draw `outline`'s quads reaching `reach` texels with `program` (silhouette.vert's quads)."""
        write_camera(program, camera)
        program["viewport"].value = (float(camera.width), float(camera.height))
        program["half_width"].value = reach
        if "depth_bias" in program:
            program["depth_bias"].value = 0.0
        outline.render(self.ctx, vao)

    def draw(self, gpu_mesh, camera: Camera, textures: dict, centre, culls: bool, albedo=None, box=None,
             silhouette=None, outline=None) -> None:
        """Make `textures["pref_coverage"]`'s A each texel's covered share, and fill the rim
        texels of the planes in `textures` (and `albedo`) and of `silhouette` (the silhouette
        pass's target; None: none) in place. centre: the G-buffer pass's flags target. culls:
        whether that pass culled back faces (GpuMesh.culls), which the union draw does too. box: the
        mesh's `screen_box` grown by a texel (None: the whole image). outline: the quads over
        the edges the mesh's outline lies on (SilhouettePass.outline_quads); None: draw over
        the box."""
        device, ctx, pool = self.device, self.ctx, self.device.pool
        size = (camera.width, camera.height)
        if gpu_mesh.area_vao is None:
            vbo, ibo = gpu_mesh.buffers
            gpu_mesh.area_vao = ctx.vertex_array(self.program, [(vbo, "3f 36x", "in_position")],
                                                 index_buffer=ibo, index_element_size=4)
        multisampled = pool.acquire(size, MSAA4)
        try:
            with scissoring() as scissor:  # (framebuffers are cached: they get the whole image back)
                write_camera(self.program, camera)
                target = scissor(device.framebuffer([multisampled]), box)
                target.use()
                ctx.viewport = (0, 0, *size)
                if outline is None:
                    target.clear(0.0, 0.0, 0.0, 0.0)  # the box only: nothing is drawn outside it
                else:  # only where the rim draws read it, a texel wider than they reach
                    program, vao = self._program("area_clear.frag", False, True)
                    ctx.enable_only(0)
                    self._draw_quads(program, vao, camera, outline, OUTLINE_REACH + 1.0)
                # A closed mesh seen from outside: its front faces cover what all of them do.
                show_front_faces(ctx, culls)
                gpu_mesh.area_vao.render()
                ctx.front_face = "ccw"

                planes = [textures[name] for name in TARGETS] + ([albedo] if albedo is not None else [])
                names = [*TARGETS] + (["albedo"] if albedo is not None else [])
                draws = [_Draw("area_spread.frag", planes, dict(zip(names, planes)),
                               reads_albedo=albedo is not None)]
                if silhouette is not None:  # (the lines by MAX over what is there)
                    draws.append(_Draw("area_lines.frag", [silhouette], {"silhouette": silhouette}, blends=True))
                draws.append(_Draw("area_share.frag", [textures["pref_coverage"]], {}, mask=(False, False, False, True)))
                for draw in draws:
                    program, vao = self._program(draw.shader, draw.reads_albedo, outline is not None)
                    for unit, (uniform, texture) in enumerate([("multisampled", multisampled), ("centre", centre),
                                                              *draw.reads.items()]):
                        program[uniform].value = unit
                        texture.use(location=unit)
                    scissor(device.framebuffer(draw.targets), box, draw.mask).use()
                    ctx.enable_only(ctx.BLEND if draw.blends else 0)
                    ctx.blend_equation = ctx.MAX
                    device.wait_before_draw()  # (it samples the union draw's and the G-buffer pass's targets)
                    if outline is None:
                        vao.render(vertices=3)
                    else:
                        self._draw_quads(program, vao, camera, outline, OUTLINE_REACH)
                device.check_error("the area pass")
        finally:
            pool.release(multisampled)
            restore_state(ctx)
