"""The silhouette geometry pass: the `silhouette` channel of the G-buffer (SPEC §2).

The slides' OpenGL recipe — fill the faces, then draw the back faces' edges as
lines and let the depth test keep the parts that peek out around the object —
with the lines expanded into anti-aliased screen-space quads. It runs right
after the G-buffer pass, against that pass's depth buffer (both faces of open
meshes are filled there), into its own R32F target, blended with MAX.

Only the edges that can peek out are drawn: those where a front face meets a
back face (and open boundaries whose face is back-facing). Per frame, one draw of
points with the rasterizer off tests every record of the mesh's edge list, built
once at upload (npr_post/core/adjacency.py), and appends the contour edges to a
storage buffer; one indirect draw expands them into quads (both vertex stages in
shaders/silhouette.vert). On a 100k-triangle sphere at 1080p that is about 500
quads instead of three for each of 73k back faces. `method="brute"` is the
slides' own version, a geometry shader that expands every edge of every back face
(shaders/silhouette.geom); the tests use it as the reference, and it is the
fallback where vertex shaders have no storage blocks (GL allows none) or the
mesh's positions exceed one.

Measured on llvmpipe (1080p, 1M-triangle sphere, 1.5M edge records): the brute
force 1.25 s; a geometry shader on the edge list as GL_LINES_ADJACENCY (the
classic way) 0.15-0.2 s, its vertex and geometry stages being single-threaded
there; one vertex shader expanding every record into a quad 0.65 s; this test-
and-append 0.08 s. (A compute shader doing the same test, on llvmpipe's thread
pool, takes 0.04 s.) From a mesh's second frame on, the test runs only on the
records that can be contour edges for the camera (core.adjacency's
ContourCandidates, from each record's two face planes, on the CPU: 8.5 ms for those
1.5M records, 3,699 kept), which leaves the image bit for bit the same: the pass
with the G-buffer 149 → 93 ms at 1M triangles (hand-timed: per-frame times in one process,
the candidates on and off).

Width follows Freestyle's convention by default: `2` means 2 × height / 480
pixels, so lines keep their share of the image at any resolution; `3px` is an
absolute width in pixels.
"""

from __future__ import annotations

import logging
import weakref
from dataclasses import dataclass

import numpy as np

from npr_post.core.adjacency import ContourCandidates
from npr_post.core.camera import GL_FLIP_Y, Camera
from npr_post.core.resources import shader_source, with_define
from npr_post.gpu.context import restore_state
from npr_post.gpu.gbuffer_pass import quad_reach, write_camera

log = logging.getLogger("npr_post")

# NDC depth added to the line quads, so that edges of visible back faces fail against
# their own fill; a few 24-bit depth steps over the pass's tight near/far range.
DEPTH_BIAS = 2e-5
# A silhouette fragment is drawn only over a surface at least this much farther (relative planar
# depth; under orthographic, this share of the clip planes' depth range) than its edge, or over
# the background. Without it, where a tessellated surface turns
# edge-on (fandisk's curved top seen from the side, Suzanne's eye rims) the contour's capsules
# lie over their own nearly edge-on faces, pass the biased depth test and leave teeth and doubled
# lines inside the outline. 0.001 left fandisk's teeth, 0.003 removed them, 0.01 also cut inner
# contours over close surfaces (Suzanne's eyes) into pieces; judged at 960×720 on the five shared
# meshes.
MIN_GAP = 0.003
METHODS = ("adjacency", "brute")
_RECORD_BYTES = 16  # uvec4 (c, a, b, d)
_DRAWN_BYTES = 8  # uvec2 (a, b)
_FRESH_COMMAND = np.array([0, 1, 0, 0, 0], dtype=np.uint32)  # no vertices, one instance; nothing appended
# The most records whose planes ContourCandidates keeps (80 bytes each: 240 MB here, a mesh of
# about 2M triangles); a larger mesh's frames test every record on the GPU.
MAX_CANDIDATE_RECORDS = 3_000_000


def _vertex_stage(define: str | None) -> str:
    """silhouette.vert as one of its three programs; the define goes right after the
    #version line, which must come first."""
    source = shader_source("silhouette.vert")
    return source if define is None else with_define(source, define)


@dataclass
class OutlineQuads:
    """silhouette.vert's quads over the edges a mesh's outline lies on (the area pass's rim):
    the contour edges the edge test appended (drawn by `command`), and the `boundary_count`
    edges of one face each (open boundaries, non-manifold and inconsistently wound edges),
    which can be on the outline whatever their face's facing."""

    positions: object
    command: object
    contours: object
    boundaries: object
    boundary_count: int

    def render(self, ctx, vao) -> None:
        """Draw the quads with `vao` (a program whose vertex stage is silhouette.vert's quads)."""
        self.positions.bind_to_storage_buffer(0)
        self.contours.bind_to_storage_buffer(3)
        vao.render_indirect(self.command, mode=ctx.TRIANGLES, count=1)
        if self.boundary_count:
            self.boundaries.bind_to_storage_buffer(3)
            vao.render(mode=ctx.TRIANGLES, vertices=6 * self.boundary_count)


class SilhouettePass:
    """The silhouette pass's programs on one device (made by `GpuDevice.silhouette_pass`):
    the edge test and the quad expansion, and the brute-force program compiled on first use."""

    def __init__(self, device):
        self.device = device
        ctx = self.ctx = device.ctx
        # GL_FLIP_Y mirrors screen space: a front (counter-clockwise) face then has negative area.
        self.front_sign = float(np.sign(np.linalg.det(GL_FLIP_Y[:2, :2])))
        self.max_block = int(ctx.info.get("GL_MAX_SHADER_STORAGE_BLOCK_SIZE", 0))
        # The edge test reads and writes four storage blocks from a vertex shader, which GL
        # allows but does not promise (the minimum is 0); without them, the brute force.
        self.edge_test = self.records = self.program = self.quads = self.command = None
        if int(ctx.info.get("GL_MAX_VERTEX_SHADER_STORAGE_BLOCKS", 0)) >= 4:
            self.edge_test = ctx.program(vertex_shader=_vertex_stage("EDGE_TEST"))  # rasterizer off
            self.records = ctx.vertex_array(self.edge_test, [])  # one point per record, from gl_VertexID
            self.program = ctx.program(vertex_shader=_vertex_stage(None),
                                       fragment_shader=shader_source("silhouette.frag"))
            self.quads = ctx.vertex_array(self.program, [])  # corners from gl_VertexID
            self.command = ctx.buffer(_FRESH_COMMAND)
            self.edge_test["front_sign"].value = self.front_sign
            self.program["depth_bias"].value = DEPTH_BIAS
        self._drawn = None  # the appended edges, grown to the largest edge list drawn
        # Weak references to the mesh and camera whose contour edges `_drawn` holds (a mesh
        # released since is not kept alive for them: its CPU arrays can be large).
        self._appended = None
        self._candidates = None  # the records a frame tests (ContourCandidates), grown likewise
        self._brute = None

    def release(self) -> None:
        for thing in (self.records, self.edge_test, self.quads, self.program, self.command, self._drawn,
                      self._candidates, self._brute):
            if thing is not None:
                thing.release()
        self.edge_test = self.records = self.program = self.quads = self.command = None
        self._drawn = self._candidates = self._brute = self._appended = None

    def brute_program(self):
        """The slides' geometry-shader program (silhouette.vert with BRUTE_FORCE, silhouette.geom)."""
        if self._brute is None:
            self._brute = self.ctx.program(vertex_shader=_vertex_stage("BRUTE_FORCE"),
                                           geometry_shader=shader_source("silhouette.geom"),
                                           fragment_shader=shader_source("silhouette.frag"))
            self._brute["front_sign"].value = self.front_sign
            self._brute["depth_bias"].value = DEPTH_BIAS
        return self._brute

    def brute_vertex_array(self, gpu_mesh):
        """The mesh's triangles seen through the brute-force program (made once per mesh)."""
        if gpu_mesh.silhouette_vao is None:
            vbo, ibo = gpu_mesh.buffers
            gpu_mesh.silhouette_vao = self.ctx.vertex_array(
                self.brute_program(), [(vbo, "3f 36x", "in_position")], index_buffer=ibo, index_element_size=4)
        return gpu_mesh.silhouette_vao

    def fits(self, gpu_mesh) -> bool:
        """Whether the edge method runs here and can bind this mesh's positions as one
        storage block (the records go in chunks)."""
        return self.edge_test is not None and 12 * gpu_mesh.vertex_count <= self.max_block

    def draw(self, gpu_mesh, camera: Camera, framebuffer, surface, width_pixels: float, method: str = "adjacency",
             reach: float = 0.0, by_depth: tuple[float, float, float] | None = None) -> None:
        """Draw into `framebuffer` (the silhouette target over the G-buffer pass's depth),
        depth-tested against that depth and never writing it. method: `adjacency` (the
        contour edges of the mesh's edge list) or `brute` (every edge of every back face).
        reach > 0: the framebuffer's second target gets the proximity 1 / (1 + distance) to the
        nearest contour edge out to `reach` pixels (the quads grow to reach that far).
        by_depth: (near_depth, far_depth, far_width), sobel_edges' width by depth: the line is
        far_width times as wide at far_depth, linearly from near_depth (None: one width).
        surface: the G-buffer pass's normal_depth target; the line is drawn only over what lies
        at least MIN_GAP (relative) behind its edge (see silhouette.frag)."""
        if method not in METHODS:
            raise ValueError(f"unknown silhouette method {method!r} (use one of {', '.join(METHODS)})")
        if method == "adjacency" and not self.fits(gpu_mesh):
            log.warning("this GL cannot bind the mesh's %d vertex positions as a vertex shader's storage "
                        "block (%d bytes at most): drawing the silhouette by brute force",
                        gpu_mesh.vertex_count, self.max_block)
            method = "brute"
        ctx = self.ctx
        framebuffer.use()
        framebuffer.depth_mask = False
        try:
            framebuffer.clear(0.0, 0.0, 0.0, 0.0)
            if width_pixels > 0 and gpu_mesh.edge_count:
                program = self.brute_program() if method == "brute" else self.program
                write_camera(program, camera)
                program["viewport"].value = (float(camera.width), float(camera.height))
                near, far, far_width = by_depth if by_depth is not None else (0.0, 0.0, 1.0)
                program["width"].value = float(width_pixels)
                program["reach"].value = float(reach)
                program["half_width"].value = quad_reach(width_pixels, reach, by_depth)
                surface.use(location=0)
                # Orthographic: the eye's distance changes nothing in the picture, so the gap is a
                # share of the depth range the clip planes hold (about the scene's size) instead.
                gap = (0.0, MIN_GAP * (camera.far - camera.near)) if camera.orthographic else (MIN_GAP, 0.0)
                for name, value in (("by_depth", (float(near), float(far), float(far_width))),
                                    ("perspective", not camera.orthographic), ("surface", 0), ("min_gap", gap)):
                    if name in program:  # (a compiler may drop what cannot change the result)
                        program[name].value = value
                if method == "adjacency":
                    self._append_contour_edges(gpu_mesh, camera)
                ctx.enable_only(ctx.DEPTH_TEST | ctx.BLEND)
                ctx.depth_func = "<="
                ctx.blend_equation = ctx.MAX
                if method == "brute":
                    self.brute_vertex_array(gpu_mesh).render()
                else:
                    self.quads.render_indirect(self.command, mode=ctx.TRIANGLES, count=1)
        finally:
            framebuffer.depth_mask = True
            restore_state(ctx)
        self.device.check_error("the silhouette pass")

    def outline_quads(self, gpu_mesh, camera: Camera) -> "OutlineQuads | None":
        """The edges the outline of the mesh's picture lies on, seen from `camera` when no clip
        plane cuts the mesh (GpuMesh.unclipped): its contour edges and every one-face edge; None
        where the edge test cannot run here. The contour edges the silhouette pass appended for
        the same mesh and camera object are drawn again, else the test runs now."""
        if not self.fits(gpu_mesh) or gpu_mesh.edge_count == 0:
            return None
        if self._appended is None or self._appended[0]() is not gpu_mesh or self._appended[1]() is not camera:
            self._append_contour_edges(gpu_mesh, camera)
        single = gpu_mesh.edge_count - gpu_mesh.paired
        if single and gpu_mesh.boundaries is None:
            edges = gpu_mesh.records[gpu_mesh.paired:, 1:3]  # (a, b) of each one-face record
            gpu_mesh.boundaries = self.ctx.buffer(np.ascontiguousarray(edges))
        return OutlineQuads(gpu_mesh.positions, self.command, self._drawn, gpu_mesh.boundaries, single)

    def _append_contour_edges(self, gpu_mesh, camera: Camera) -> None:
        """Test every edge record (silhouette.vert's EDGE_TEST): the contour edges land in
        `_drawn` and their vertex count in `command`, ready for the indirect draw."""
        ctx, test = self.ctx, self.edge_test
        capacity = min(gpu_mesh.edge_count, self.max_block // _DRAWN_BYTES)
        if self._drawn is None or self._drawn.size < capacity * _DRAWN_BYTES:
            if self._drawn is not None:
                self._drawn.release()  # GL keeps it until queued draws that read it are done
            self._drawn = ctx.buffer(reserve=capacity * _DRAWN_BYTES)
        write_camera(test, camera)
        test["viewport"].value = (float(camera.width), float(camera.height))
        test["capacity"].value = capacity
        self.command.write(_FRESH_COMMAND)
        self._appended = None  # (until the test below is in)
        records, total = self._tested_records(gpu_mesh, camera)
        if total == 0:
            self._appended = (weakref.ref(gpu_mesh), weakref.ref(camera))
            return  # no record can be a contour edge: the command draws nothing
        gpu_mesh.positions.bind_to_storage_buffer(0)
        self.command.bind_to_storage_buffer(2)
        self._drawn.bind_to_storage_buffer(3)
        # Records in chunks that fit a storage block, each offset a multiple of 64 KiB
        # (any GL's SSBO offset alignment divides it).
        chunk = max(self.max_block // _RECORD_BYTES // 4096 * 4096, 4096)
        ctx.enable_only(ctx.RASTERIZER_DISCARD)
        for first in range(0, total, chunk):
            count = min(chunk, total - first)
            records.bind_to_storage_buffer(1, offset=first * _RECORD_BYTES, size=count * _RECORD_BYTES)
            self.records.render(mode=ctx.POINTS, vertices=count)
        ctx.enable_only(0)
        ctx.memory_barrier(ctx.SHADER_STORAGE_BARRIER_BIT | ctx.COMMAND_BARRIER_BIT)
        self._appended = (weakref.ref(gpu_mesh), weakref.ref(camera))

    def _tested_records(self, gpu_mesh, camera: Camera) -> tuple[object, int]:
        """The buffer of records the edge test runs on this frame and their count: from a mesh's
        second frame on (the planes cost more than one GPU test: a one-frame render never
        builds them), only those ContourCandidates keeps, uploaded; else all of them."""
        gpu_mesh.silhouette_draws += 1
        if (gpu_mesh.records is None or gpu_mesh.points is None or gpu_mesh.silhouette_draws < 2
                or gpu_mesh.edge_count > MAX_CANDIDATE_RECORDS):
            return gpu_mesh.edges, gpu_mesh.edge_count
        if gpu_mesh.contour_candidates is None:
            gpu_mesh.contour_candidates = ContourCandidates(gpu_mesh.points, gpu_mesh.records, gpu_mesh.bounds)
        kept = gpu_mesh.contour_candidates(camera.world_to_camera, camera.orthographic)
        if kept is None:
            return gpu_mesh.edges, gpu_mesh.edge_count
        if len(kept) == 0:
            return None, 0
        selected = np.ascontiguousarray(gpu_mesh.records[kept])
        if self._candidates is None or self._candidates.size < selected.nbytes:
            if self._candidates is not None:
                self._candidates.release()  # GL keeps it until queued draws that read it are done
            self._candidates = self.ctx.buffer(reserve=max(selected.nbytes, 1 << 16))
        self._candidates.write(selected)
        return self._candidates, len(kept)
