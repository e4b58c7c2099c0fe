"""The G-buffer geometry pass: one draw of the mesh into three RGBA32F targets.

Targets (see shaders/gbuffer.frag and `textures.LAYOUT`): normal_depth,
pref_coverage, uv_ndotl_id, plus a depth renderbuffer for visibility, the
silhouette pass's R32F target and, with --samples > 1, the R8 centre flags the
area pass reads, all taken from the device's pool. Only the depth
buffer is cleared; the background texels are filled afterwards by one full-screen
triangle that passes the depth test only where no surface was drawn
(shaders/gbuffer_background.frag).

Every draw here is scissored to the G-buffer's bbox (npr_post.core.bbox: the mesh's
screen box grown by the silhouette quads' reach) grown by a texel, whose edge then
holds the background: the texels outside are left stale, as a pass's result outside
its box is, so pipeline passes read the roles clamped to that box and read-backs fill
them first (GpuGBuffer.complete). The background triangle over three RGBA32F targets
cost 55 ms of a 4K frame's G-buffer (1080p, --samples 2; spot covers half of it).

Back faces are culled when the mesh is closed (every edge between two faces wound
in opposite directions, every object's volume positive: npr_post/core/adjacency.py)
and the whole mesh lies beyond the near plane: then every surface point the camera
sees is front-facing, so culling changes no pixel and saves rasterising half of the
triangles. Open meshes, and cameras inside or clipping a closed one, keep two-sided
rendering: back faces are drawn with their normals flipped toward the camera.
"""

from __future__ import annotations

import functools
import math
import zlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from npr_post.core.adjacency import EdgeAdjacency, edge_adjacency
from npr_post.core.bbox import MARGIN, grow
from npr_post.core.camera import DEFAULT_LIGHT, GL_FLIP_Y, Camera, box_points, screen_box, unit_light
from npr_post.core.gbuffer import BACKGROUND_DEPTH, Frame
from npr_post.core.resources import shader_source
from npr_post.gpu.context import restore_state, scissoring, show_front_faces
from npr_post.gpu.fill import fill_all
from npr_post.gpu.pool import DEPTH, MSAA4, R8
from npr_post.gpu.textures import TARGETS, GpuGBuffer, check_size, role_values

if TYPE_CHECKING:  # the pass reads a mesh's arrays; it does not load files
    from npr_post.io.mesh import Mesh

_VERTEX_FORMAT = "3f 3f 3f 2f 1f"
_VERTEX_ATTRIBUTES = ("in_position", "in_rest", "in_normal", "in_uv", "in_id")


@dataclass
class GpuMesh:
    """A mesh uploaded once: interleaved vertex buffer, index buffer, vertex array, and
    for the silhouette pass its edge records (`EdgeAdjacency.records`, edge_count of them)
    and packed float32 positions (xyz per vertex), as storage buffers.

    closed: back faces may be culled (`EdgeAdjacency.closed`); bounds: (centre, radius)
    of a sphere around the vertices its faces use, for culling's near-plane test."""

    vao: object
    buffers: tuple  # (vertex buffer, index buffer)
    triangle_count: int
    uv_source: str
    vertex_count: int
    positions: object
    edges: object
    edge_count: int
    closed: bool
    bounds: tuple
    silhouette_vao: object = None  # the brute-force silhouette's, made on first use
    # For the albedo pass (uploaded by it on first use): Mesh.albedo, textures, object_texture,
    # object_faces and albedo_source, as the mesh gave them.
    albedo: object = None
    textures: list = field(default_factory=list)
    object_texture: list = field(default_factory=list)
    object_faces: list = field(default_factory=list)
    albedo_source: str = "default"
    objects: int = 2  # 1 when every vertex has the same object id
    albedo_vao: object = None
    albedo_buffers: list = field(default_factory=list)  # its colour buffer, then its textures
    area_vao: object = None  # the area pass's, made on first use
    points: object = None  # (V, 3) float32 vertex positions on the CPU: the contour candidates
    # Points whose screen box holds the mesh's (core.camera.box_points): the G-buffer's
    # bbox and the area pass's scissor. None: the whole image.
    box_points: object = None
    records: object = None  # the edge records on the CPU, (edge_count, 4) uint32: the contour candidates
    paired: int = 0  # records joining two faces (the first ones; the rest stand for one face each)
    boundaries: object = None  # the one-face records' edges (a, b) on the GPU, made on first use
    silhouette_draws: int = 0  # frames the silhouette pass drew of it
    contour_candidates: object = None  # core.adjacency.ContourCandidates, made on its second frame

    def release(self) -> None:
        self.vao.release()
        for vao in (self.silhouette_vao, self.albedo_vao, self.area_vao):
            if vao is not None:
                vao.release()
        for buffer in (*self.buffers, self.positions, self.edges, *self.albedo_buffers):
            buffer.release()
        if self.boundaries is not None:
            self.boundaries.release()

    def depth_span(self, camera: Camera) -> tuple[float, float]:
        """The planar depths (camera space, −z) of the bounding sphere's nearest and farthest points."""
        centre, radius = self.bounds
        depth = -float((camera.world_to_camera @ np.append(centre, 1.0))[2])
        return depth - radius, depth + radius

    def unclipped(self, camera: Camera) -> bool:
        """Whether no clip plane cuts the mesh (its bounding sphere lies between the near and
        far planes): then the outline of its picture lies on its contour edges (where a front
        face meets a back face) and its one-face edges (open boundaries and the like)."""
        nearest, farthest = self.depth_span(camera)
        return camera.near <= nearest and farthest <= camera.far

    def culls(self, camera: Camera) -> bool:
        """Whether the G-buffer pass culls back faces from this camera: the mesh is closed
        and its bounding sphere lies wholly beyond the near plane, so the camera is outside
        the mesh and no opening clipped by the near plane shows its inside."""
        return self.closed and self.depth_span(camera)[0] >= camera.near

    def __enter__(self) -> "GpuMesh":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _per_object_adjacency(mesh: "Mesh") -> EdgeAdjacency | None:
    """The adjacency built object by object, once per distinct geometry: the instances of a
    scene (100 copies of one mesh) share one build, offset to their own vertices. Objects never
    weld together, so the union is the whole mesh's adjacency. Welding and closedness are judged
    in object space (`rest`), which instances share. None when the mesh's objects are not
    contiguous vertex blocks in face order (then the whole mesh is built at once)."""
    ids = np.asarray(mesh.object_id)
    if len(mesh.object_faces) < 2 or len(ids) == 0:
        return None
    breaks = np.flatnonzero(np.diff(ids)) + 1
    starts, ends = np.r_[0, breaks], np.r_[breaks, len(ids)]
    if len(starts) != len(mesh.object_faces):
        return None
    built: dict = {}
    paired, single, closed = [], [], True
    for (v0, v1), (f0, count) in zip(zip(starts, ends), mesh.object_faces):
        faces = np.asarray(mesh.faces[f0:f0 + count], dtype=np.int64) - v0
        if len(faces) and (faces.min() < 0 or faces.max() >= v1 - v0):
            return None  # a face reaches into another object's vertices
        rest = np.ascontiguousarray(mesh.rest[v0:v1])
        key = (zlib.crc32(memoryview(rest).cast("B")), zlib.crc32(memoryview(np.ascontiguousarray(faces)).cast("B")),
               rest.shape, faces.shape)
        if key not in built:
            built[key] = edge_adjacency(rest, faces)
        part = built[key]
        paired.append(part.records[:part.paired] + np.uint32(v0))
        single.append(part.records[part.paired:] + np.uint32(v0))
        closed &= part.closed
    records = np.ascontiguousarray(np.concatenate(paired + single), dtype=np.uint32)
    return EdgeAdjacency(records, bool(closed), sum(len(r) for r in paired), sum(len(r) for r in single),
                         mesh.bounding_sphere())


def gl_matrix(matrix: np.ndarray) -> bytes:
    """GLSL mat4 uniforms are column-major: numpy's row-major transpose."""
    return np.ascontiguousarray(matrix.T, dtype=np.float32).tobytes()


def quad_reach(width_pixels: float, reach: float = 0.0, by_depth: tuple[float, float, float] | None = None) -> float:
    """How far (pixels) the quads reach from their contour edge, either side and past its
    ends (silhouette.geom's half_width): the widest line, or the proximity's reach, plus one
    pixel of anti-aliasing fringe. No fragment of the pass lies further from the mesh."""
    near, far, far_width = by_depth if by_depth is not None else (0.0, 0.0, 1.0)
    widest = float(width_pixels) * (max(1.0, float(far_width)) if far > near else 1.0)
    return max(widest, float(reach)) + 1.0


def write_camera(program, camera: Camera) -> None:
    """A geometry program's camera uniforms: world_to_camera, and camera_to_clip with the
    image's y flipped (GL_FLIP_Y), as every geometry pass draws."""
    program["world_to_camera"].write(gl_matrix(camera.world_to_camera))
    program["camera_to_clip"].write(gl_matrix(GL_FLIP_Y @ camera.camera_to_ndc))


class GBufferPass:
    """The G-buffer pass's programs on one device (made by `GpuDevice.gbuffer_pass`)."""

    def __init__(self, device):
        self.device = device
        ctx = device.ctx
        self.program = ctx.program(vertex_shader=shader_source("gbuffer.vert"),
                                   fragment_shader=shader_source("gbuffer.frag"))
        self.background, self.fullscreen = device.fullscreen_program(
            shader_source("gbuffer_background.frag"), "gbuffer_background", clip_depth=1.0)
        self.background["background_depth"].value = BACKGROUND_DEPTH
        self._last_adjacency = None  # (key, EdgeAdjacency) of the last mesh uploaded

    def release(self) -> None:
        self.program.release()  # the background program belongs to the device's table
        self._last_adjacency = None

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
        adjacency = self._adjacency(mesh)
        records = adjacency.records
        points = np.ascontiguousarray(mesh.positions, dtype=np.float32)  # (the contour candidates' and box's too)
        positions = ctx.buffer(points)
        edges = ctx.buffer(records) if len(records) else ctx.buffer(reserve=16)
        return GpuMesh(vao, (vbo, ibo), mesh.triangle_count, mesh.uv_source, len(mesh.positions), positions,
                       edges, len(records), adjacency.closed, adjacency.bounds, albedo=mesh.albedo,
                       textures=list(mesh.textures), object_texture=list(mesh.object_texture),
                       object_faces=list(mesh.object_faces), albedo_source=mesh.albedo_source,
                       objects=1 if float(mesh.object_id.min(initial=0)) == float(mesh.object_id.max(initial=0)) else 2,
                       points=points, records=records,
                       paired=adjacency.paired,
                       box_points=box_points(points))

    def _adjacency(self, mesh: "Mesh") -> EdgeAdjacency:
        """The mesh's edge adjacency, built once per mesh content: a caller that uploads the
        same mesh for every frame (`Stylizer.render`) reuses the last build. Keyed by the
        arrays' dtypes, shapes and CRC-32s: about 4 ms for 1M triangles, where the build
        takes about 300 ms."""
        arrays = [np.ascontiguousarray(a) for a in (mesh.positions, mesh.faces, mesh.object_id)]
        key = tuple((a.dtype.str, a.shape, zlib.crc32(memoryview(a).cast("B"))) for a in arrays)
        if self._last_adjacency is None or self._last_adjacency[0] != key:
            self._last_adjacency = (key, _per_object_adjacency(mesh) or edge_adjacency(*arrays))
        return self._last_adjacency[1]

    @staticmethod
    def keys(silhouette: bool = False, proximity: bool = False, albedo: bool = False, area: bool = False) -> list:
        """The pool keys `draw` takes, all held at once at its peak (Stylizer.reserve): the
        target planes and the depth, the silhouette (and its proximity), the albedo, and the
        area pass's centre flags and multisampled coverage."""
        keys = [4] * len(TARGETS) + [DEPTH] + [1] * (silhouette + (silhouette and proximity)) + [4] * albedo
        return keys + ([R8, MSAA4] if area else [])

    def draw(self, gpu_mesh: GpuMesh, camera: Camera, light=DEFAULT_LIGHT,
             silhouette_width: float | None = None, silhouette_method: str = "adjacency",
             albedo: bool = False, samples: int = 1, silhouette_reach: float = 0.0,
             silhouette_by_depth: tuple[float, float, float] | None = None) -> GpuGBuffer:
        """Render the G-buffer into pooled GPU textures (nothing is read back).

        The caller owns the result until it releases it. silhouette_width: line width in
        pixels for the silhouette pass; None skips it. silhouette_method: see
        `SilhouettePass.draw` (`brute` is the tests' reference). albedo: also run the albedo
        pass (`gbuffer.albedo`). samples: N when the camera is N×N samples per output pixel
        (Stylizer.render): above 1, `gbuffer.coverage` becomes each texel's covered share
        from 4x multisampling (`AreaPass`), and a size past the limits names --samples.
        silhouette_reach: with the silhouette pass, also draw `gbuffer.silhouette_proximity`
        that many pixels out (what a saved G-buffer needs to have its silhouette drawn again
        at another width).
        silhouette_by_depth: (near_depth, far_depth, far_width), the silhouette's width by depth.
        """
        device, ctx = self.device, self.device.ctx
        size = (camera.width, camera.height)
        check_size(ctx, *size, samples)
        area = samples > 1  # the covered share of each supersample too: 4N² samples a pixel
        light = unit_light(light)
        pool = device.pool
        culls = gpu_mesh.culls(camera)
        # The mesh's box on screen (the G-buffer keeps this, not the mesh), the G-buffer's bbox,
        # and where the draws here go: a texel more, so that each box's edge is background.
        screen = None if gpu_mesh.box_points is None else screen_box(gpu_mesh.box_points, camera)
        bbox = self._bbox(screen, camera, silhouette_width, silhouette_reach, silhouette_by_depth)
        drawn = None if bbox is None else grow(bbox, MARGIN, size)
        textures = {name: pool.acquire(size, 4) for name in TARGETS}
        owned = list(textures.values())
        depth = pool.acquire(size, DEPTH)
        silhouette = proximity = albedo_target = None
        # The area pass's flags: 1 where this pass covers a texel's centre (gbuffer.frag), 0 else.
        centre = pool.acquire(size, R8) if area else None
        with scissoring() as scissor:  # (framebuffers are cached: they get the whole image back)
            try:
                planes = [textures[n] for n in TARGETS] + ([centre] if area else [])
                framebuffer = scissor(device.framebuffer(planes, depth), drawn)
                write_camera(self.program, camera)
                self.program["light"].value = tuple(float(c) for c in light)
                self.program["orthographic"].value = camera.orthographic
                # Depth only: the background pass fills colour.
                scissor(device.framebuffer([], depth), drawn).clear(depth=1.0)
                framebuffer.use()
                show_front_faces(ctx, culls, ctx.DEPTH_TEST)
                ctx.depth_func = "<"
                gpu_mesh.vao.render()
                # Background: far-plane triangle, passes where depth is still the cleared 1.0
                # (never culled: its winding is not the mesh's business).
                ctx.enable_only(ctx.DEPTH_TEST)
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
                    targets = [silhouette]
                    if silhouette_reach > 0:
                        proximity = pool.acquire(size, 1)
                        owned.append(proximity)
                        targets.append(proximity)
                    device.silhouette_pass.draw(gpu_mesh, camera, scissor(device.framebuffer(targets, depth), drawn),
                                                textures["normal_depth"], silhouette_width, silhouette_method,
                                                reach=silhouette_reach if proximity is not None else 0.0,
                                                by_depth=silhouette_by_depth)
                if albedo:
                    albedo_target = pool.acquire(size, 4)
                    owned.append(albedo_target)
                    target = scissor(device.framebuffer([albedo_target], depth), drawn)
                    device.albedo_pass.draw(gpu_mesh, camera, target, culls)
                if area:
                    # Where the outline lies on known edges, the rim is drawn as quads over them.
                    outline = device.silhouette_pass.outline_quads(gpu_mesh, camera) \
                        if gpu_mesh.unclipped(camera) else None
                    device.area_pass.draw(gpu_mesh, camera, textures, centre, culls, albedo_target,
                                          None if screen is None else grow(screen, MARGIN, size), silhouette, outline)
            except BaseException:
                for texture in owned:
                    pool.release(texture)
                raise
            finally:
                restore_state(ctx)
                pool.release(depth)  # only the passes here test against it
                if centre is not None:
                    pool.release(centre)  # only the area pass reads the flags
        frame = Frame.from_matrices(camera.width, camera.height, light, camera.world_to_camera, camera.world_to_ndc)
        roles = role_values(textures, silhouette, albedo=albedo_target, proximity=proximity, bbox=drawn)
        return GpuGBuffer(frame, roles, camera.world_to_camera.copy(),
                          camera.world_to_ndc.copy(), light, gpu_mesh.uv_source, pool, owned,
                          albedo_source=gpu_mesh.albedo_source, objects=gpu_mesh.objects, bbox=bbox,
                          fill=functools.partial(fill_all, device), samples=samples)

    @staticmethod
    def _bbox(box, camera: Camera, silhouette_width, silhouette_reach, silhouette_by_depth):
        """Where the roles can differ from the background (core.bbox): the mesh's screen box
        `box`, grown by the silhouette's quads; outside it every pass here wrote background
        values (the background triangle's, the clears' 0). None where unknown or the whole
        image."""
        if box is None:
            return None
        reach = 0 if silhouette_width is None else math.ceil(
            quad_reach(silhouette_width, silhouette_reach, silhouette_by_depth))
        return grow(box, reach, (camera.width, camera.height))
