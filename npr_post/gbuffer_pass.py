"""The G-buffer geometry pass: one draw of the mesh into three RGBA32F targets.

Targets (see shaders/gbuffer.frag): normal_depth, pref_coverage, uv_ndotl_id,
plus a depth renderbuffer for visibility and the silhouette pass's R32F target. Only the depth buffer is cleared; the
background texels are filled afterwards by one full-screen triangle that passes
the depth test only where no surface was drawn (shaders/gbuffer_background.frag).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .camera import DEFAULT_LIGHT, GL_FLIP_Y, Camera
from .errors import GLContextError, UsageError
from .gbuffer import BACKGROUND_DEPTH, GBuffer
from .gl_context import bind_idle_framebuffer, float_texture, get_context, max_framebuffer_size
from .mesh import Mesh
from .resources import shader_source
from .silhouette_pass import DEFAULT_WIDTH, SilhouettePass, line_width_pixels

TARGETS = ("normal_depth", "pref_coverage", "uv_ndotl_id")
# Where each role lives on the GPU: target and components. The one table of the
# packing: the pass writes it (shaders/gbuffer.frag), read-back, upload and the
# node executor read it.
LAYOUT = {
    "normal": ("normal_depth", "xyz"),
    "depth": ("normal_depth", "w"),
    "pref": ("pref_coverage", "xyz"),
    "coverage": ("pref_coverage", "w"),
    "uv": ("uv_ndotl_id", "xy"),
    "ndotl": ("uv_ndotl_id", "z"),
    "id": ("uv_ndotl_id", "w"),
}
_COMPONENT = {"x": 0, "y": 1, "z": 2, "w": 3}
# Bytes per pixel the pass allocates: three RGBA32F targets, the silhouette's R32F and
# a depth buffer (24-bit, stored in 32).
BYTES_PER_PIXEL = len(TARGETS) * 16 + 4 + 4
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


@dataclass
class GBufferTargets:
    """The pass's render targets for one size; the textures stay on the GPU."""

    size: tuple[int, int]
    textures: dict  # TARGETS name → moderngl.Texture (RGBA32F, NEAREST)
    depth: object
    framebuffer: object
    depth_only: object  # framebuffer with just the depth buffer, for a depth-only clear
    silhouette: object  # R32F line coverage of the silhouette pass
    silhouette_framebuffer: object  # silhouette + the shared depth buffer
    has_silhouette: bool = False  # whether the last draw ran the silhouette pass

    def release(self) -> None:
        for obj in (self.framebuffer, self.depth_only, self.silhouette_framebuffer, self.depth, self.silhouette,
                    *self.textures.values()):
            obj.release()


def check_size(ctx, width: int, height: int) -> None:
    """Refuse render sizes the context or the machine cannot hold, before allocating."""
    if width < 1 or height < 1:
        raise UsageError(f"image size must be at least 1x1, got {width}x{height}")
    max_w, max_h = max_framebuffer_size(ctx)
    if width > max_w or height > max_h:
        raise UsageError(f"image size {width}x{height} exceeds this OpenGL context's limit of "
                         f"{max_w}x{max_h}; choose a smaller --size")
    needed = width * height * BYTES_PER_PIXEL
    try:
        memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return
    if needed > memory // 2:
        raise UsageError(f"image size {width}x{height} needs {needed / 2**30:.1f} GiB of render targets, "
                         f"more than half of this machine's {memory / 2**30:.1f} GiB; choose a smaller --size")


class GBufferPass:
    """Compiled programs and reusable targets of the G-buffer pass for one context."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.program = ctx.program(vertex_shader=shader_source("gbuffer.vert"),
                                   fragment_shader=shader_source("gbuffer.frag"))
        self.background = ctx.program(vertex_shader=shader_source("fullscreen.vert"),
                                      fragment_shader=shader_source("gbuffer_background.frag"))
        self.background["clip_depth"].value = 1.0
        self.background["background_depth"].value = BACKGROUND_DEPTH
        self.fullscreen = ctx.vertex_array(self.background, [])
        self._targets: GBufferTargets | None = None
        self._silhouette: SilhouettePass | None = None  # compiled on first use

    def upload(self, mesh: Mesh) -> GpuMesh:
        """Copy a mesh to the GPU once; draw it from any camera afterwards."""
        vertices = np.concatenate(
            [mesh.positions, mesh.rest, mesh.normals, mesh.uvs, mesh.object_id[:, None]], axis=1)
        vbo = self.ctx.buffer(np.ascontiguousarray(vertices, dtype=np.float32))
        ibo = self.ctx.buffer(np.ascontiguousarray(mesh.faces, dtype=np.uint32))
        vao = self.ctx.vertex_array(self.program, [(vbo, _VERTEX_FORMAT, *_VERTEX_ATTRIBUTES)],
                                    index_buffer=ibo, index_element_size=4)
        return GpuMesh(vao, (vbo, ibo), mesh.triangle_count, mesh.uv_source)

    def targets(self, size: tuple[int, int]) -> GBufferTargets:
        """Targets for `size`, reused while the size stays the same."""
        if self._targets is not None and self._targets.size == size:
            return self._targets
        check_size(self.ctx, *size)
        if self._targets is not None:
            bind_idle_framebuffer(self.ctx)
            self._targets.release()
        textures = {name: float_texture(self.ctx, size, 4) for name in TARGETS}
        silhouette = float_texture(self.ctx, size, 1)
        depth = self.ctx.depth_renderbuffer(size)
        framebuffer = self.ctx.framebuffer(color_attachments=[textures[n] for n in TARGETS],
                                           depth_attachment=depth)
        depth_only = self.ctx.framebuffer(depth_attachment=depth)
        silhouette_framebuffer = self.ctx.framebuffer(color_attachments=[silhouette], depth_attachment=depth)
        self._targets = GBufferTargets(size, textures, depth, framebuffer, depth_only, silhouette,
                                       silhouette_framebuffer)
        return self._targets

    def draw(self, gpu_mesh: GpuMesh, camera: Camera, light=DEFAULT_LIGHT,
             silhouette_width: float | None = None) -> GBufferTargets:
        """Render the G-buffer into GPU textures (nothing is read back).

        silhouette_width: line width in pixels for the silhouette pass; None skips it.
        """
        ctx = self.ctx
        targets = self.targets((camera.width, camera.height))
        light = unit_light(light)
        self.program["world_to_camera"].write(_gl_matrix(camera.world_to_camera))
        self.program["camera_to_clip"].write(_gl_matrix(GL_FLIP_Y @ camera.camera_to_ndc))
        self.program["light"].value = tuple(float(c) for c in light)

        targets.depth_only.clear(depth=1.0)
        targets.framebuffer.use()
        ctx.enable_only(ctx.DEPTH_TEST)  # no culling: open meshes are two-sided
        ctx.front_face = "cw"  # GL_FLIP_Y mirrors the winding of counter-clockwise front faces
        ctx.depth_func = "<"
        gpu_mesh.vao.render()
        # Background: far-plane triangle, passes where depth is still the cleared 1.0.
        ctx.depth_func = "<="
        targets.framebuffer.depth_mask = False
        self.fullscreen.render(vertices=3)
        targets.framebuffer.depth_mask = True
        ctx.front_face = "ccw"
        ctx.disable(ctx.DEPTH_TEST)
        error = ctx.error
        if error != "GL_NO_ERROR":
            raise GLContextError(f"the G-buffer pass failed with {error}")
        targets.has_silhouette = silhouette_width is not None
        if targets.has_silhouette:
            if self._silhouette is None:
                self._silhouette = SilhouettePass(ctx)
            self._silhouette.draw(gpu_mesh, camera, targets, silhouette_width)
        return targets

    def read(self, targets: GBufferTargets, camera: Camera, light=DEFAULT_LIGHT,
             uv_source: str = "mesh") -> GBuffer:
        """Read the targets back into a CPU `GBuffer` (top row first already).

        The role arrays are views into the three read buffers (no copies).
        """
        width, height = targets.size
        planes = {}
        for name, texture in targets.textures.items():
            planes[name] = np.empty((height, width, 4), dtype=np.float32)
            texture.read_into(planes[name])
        roles = {role: select_components(planes[target], swizzle) for role, (target, swizzle) in LAYOUT.items()}
        if targets.has_silhouette:
            roles["silhouette"] = np.empty((height, width), dtype=np.float32)
            targets.silhouette.read_into(roles["silhouette"])
        return GBuffer(
            **roles,
            world_to_camera=camera.world_to_camera.copy(),
            world_to_ndc=camera.world_to_ndc,
            light=unit_light(light),
            uv_source=uv_source,
        )


def select_components(plane: np.ndarray, swizzle: str) -> np.ndarray:
    """The components `swizzle` of an (H, W, 4) plane, as a view; one component drops the axis."""
    first, count = _COMPONENT[swizzle[0]], len(swizzle)
    return plane[..., first] if count == 1 else plane[..., first:first + count]


def pack_targets(gbuffer: GBuffer) -> dict[str, np.ndarray]:
    """The G-buffer's roles packed into the pass's (H, W, 4) target layout, for upload."""
    width, height = gbuffer.size
    planes = {name: np.zeros((height, width, 4), dtype=np.float32) for name in TARGETS}
    for role, (target, swizzle) in LAYOUT.items():
        first, count = _COMPONENT[swizzle[0]], len(swizzle)
        planes[target][..., first:first + count] = np.asarray(getattr(gbuffer, role)).reshape(height, width, count)
    return planes


def unit_light(light) -> np.ndarray:
    vector = np.asarray(light, dtype=np.float64).reshape(3)
    length = float(np.linalg.norm(vector))
    if not np.isfinite(vector).all() or length == 0.0:
        raise UsageError(f"the light direction must be a finite non-zero vector, got "
                         f"{','.join(f'{c:g}' for c in vector)}")
    return vector / length


def _gl_matrix(matrix: np.ndarray) -> bytes:
    """GLSL mat4 uniforms are column-major: numpy's row-major transpose."""
    return np.ascontiguousarray(matrix.T, dtype=np.float32).tobytes()


_passes: dict[int, GBufferPass] = {}


def gbuffer_pass(ctx=None) -> GBufferPass:
    """The context's G-buffer pass; its programs are compiled once per process."""
    ctx = ctx or get_context()
    if id(ctx) not in _passes:
        _passes[id(ctx)] = GBufferPass(ctx)
    return _passes[id(ctx)]


def render_gbuffer(mesh: Mesh, camera: Camera, light=DEFAULT_LIGHT, ctx=None,
                   silhouette_width=DEFAULT_WIDTH) -> GBuffer:
    """Render `mesh` seen by `camera` and return the G-buffer on the CPU.

    silhouette_width: '2' (2 × height / 480 px), '3px', or None for no silhouette pass.
    """
    gpass = gbuffer_pass(ctx)
    gpu_mesh = gpass.upload(mesh)
    width = None if silhouette_width is None else line_width_pixels(silhouette_width, camera.height)
    try:
        targets = gpass.draw(gpu_mesh, camera, light, width)
        return gpass.read(targets, camera, light, mesh.uv_source)
    finally:
        gpu_mesh.release()
