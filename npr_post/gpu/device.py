"""GpuDevice: the one owner of everything that lives on an OpenGL context.

It holds the compiled programs (each compiled once; of the executor's generated ones, the
EVICTABLE_PROGRAMS used last), the texture pool, the
framebuffers made over pooled textures, and the two geometry
passes. Nothing GPU-side is cached at module level: a second device on the same
context compiles its own programs, and `close()` releases all of it.

    >>> device = GpuDevice()              # the process's context
    >>> texture = device.pool.acquire((64, 64), 4)
    >>> device.pool.release(texture)      # back to the pool, handed out again later
    >>> device.close()
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Callable

from npr_post.core.errors import GLContextError
from npr_post.core.resources import shader_source
from npr_post.gpu.context import get_context, software_rasterizer, wait_for_gpu
from npr_post.gpu.albedo_pass import AlbedoPass
from npr_post.gpu.area_pass import AreaPass
from npr_post.gpu.gbuffer_pass import GBufferPass
from npr_post.gpu.pool import TexturePool
from npr_post.gpu.silhouette_pass import SilhouettePass

# The executor's programs kept, at most: a node that compiles its parameters in (xdog's sigma,
# kuwahara's radius) makes one program per value, and a serve drag or a tune sweep over such a
# parameter would otherwise keep every one of them. The least recently used is released.
EVICTABLE_PROGRAMS = 128


class GpuDevice:
    """Programs, pool, framebuffers and geometry passes of one context."""

    def __init__(self, ctx=None):
        self.ctx = ctx or get_context()
        self.pool = TexturePool(self.ctx)
        self._programs: dict[str, tuple] = {}
        self._evictable: OrderedDict[str, None] = OrderedDict()  # least recently used first
        self.evictable_limit = EVICTABLE_PROGRAMS
        self._framebuffers: dict[tuple, object] = {}
        self._idle = None
        self._passes: dict[type, object] = {}  # pass class → its one instance, made on first use
        self.software = software_rasterizer(self.ctx)
        self.closed = False

    def wait_before_draw(self) -> None:
        """Call before a draw that samples what an earlier draw wrote. On a CPU rasteriser
        (llvmpipe) that draw call itself waits for the earlier pass, holding Python's GIL, as
        moderngl holds it through its calls: a sequence's reader thread then cannot decode the
        next frame meanwhile. Here the wait is made without the GIL (context.wait_for_gpu). On
        a GPU the draw is only queued, and a wait would stall the pipeline: this does nothing."""
        if self.software:
            wait_for_gpu(self.ctx)

    # --- programs -----------------------------------------------------------------

    def program(self, key: str, build: Callable[[], object], evictable: bool = False):
        """(program, attribute-less vertex array) for `key`, compiled on first use.

        `build()` makes the program; a compile failure is a GPU failure (exit 4). `evictable`:
        the caller fetches it for each draw and keeps no reference, so it may be released when
        more than `evictable_limit` such programs exist (compiled again if asked for again)."""
        if key in self._programs:
            if key in self._evictable:
                self._evictable.move_to_end(key)
            return self._programs[key]
        try:
            program = build()
        except Exception as exc:  # moderngl raises its own Error with the driver's log
            raise GLContextError(f"a shader failed to compile: {_first_error(str(exc))}") from exc
        self._programs[key] = (program, self.ctx.vertex_array(program, []))
        if evictable:
            self._evictable[key] = None
            while len(self._evictable) > max(self.evictable_limit, 1):  # never the one just made
                old_program, old_vao = self._programs.pop(self._evictable.popitem(last=False)[0])
                old_vao.release()
                old_program.release()
        return self._programs[key]

    def fullscreen_program(self, fragment_source: "str | Callable[[], str]", key: str | None = None,
                           evictable: bool = False, clip_depth: float = 0.0):
        """`program` for a full-screen pass: shaders/fullscreen.vert's one triangle, at NDC depth
        `clip_depth`, with `fragment_source` (or what it returns, called only to compile: then
        `key` names it); keyed by the source unless `key` names it."""
        def build():
            source = fragment_source() if callable(fragment_source) else fragment_source
            program = self.ctx.program(vertex_shader=shader_source("fullscreen.vert"), fragment_shader=source)
            if "clip_depth" in program:
                program["clip_depth"].value = clip_depth
            return program
        return self.program(fragment_source if key is None else key, build, evictable)

    @property
    def program_count(self) -> int:
        return len(self._programs)

    # --- framebuffers ---------------------------------------------------------------

    def framebuffer(self, color: list, depth=None):
        """A framebuffer over pooled attachments, made once per set of attachments.

        Pooled textures live as long as the device, so the framebuffers can too."""
        # Textures and renderbuffers have separate GL name spaces: the kind is part of the key.
        key = tuple((type(t).__name__, t.glo) for t in color) + (("depth", depth.glo) if depth is not None else ())
        if key not in self._framebuffers:
            self._framebuffers[key] = self.ctx.framebuffer(color_attachments=color, depth_attachment=depth)
        return self._framebuffers[key]

    def bind_idle_framebuffer(self) -> None:
        """Bind GL's framebuffer 0, which nothing ever releases.

        Call before releasing the bound framebuffer: moderngl rebinds the previously
        bound framebuffer after creating a new one, and a released one there is
        GL_INVALID_OPERATION. A surfaceless EGL context has no default framebuffer to
        draw into, but binding name 0 is always valid.
        """
        if self._idle is None:
            self._idle = self.ctx.detect_framebuffer(0)
        self._idle.use()

    # --- geometry passes ------------------------------------------------------------

    def _geometry_pass(self, kind: type):
        if kind not in self._passes:
            self._passes[kind] = kind(self)
        return self._passes[kind]

    @property
    def gbuffer_pass(self) -> GBufferPass:
        return self._geometry_pass(GBufferPass)

    @property
    def silhouette_pass(self) -> SilhouettePass:
        return self._geometry_pass(SilhouettePass)

    @property
    def albedo_pass(self) -> AlbedoPass:
        return self._geometry_pass(AlbedoPass)

    @property
    def area_pass(self) -> AreaPass:
        return self._geometry_pass(AreaPass)

    def check_error(self, what: str) -> None:
        error = self.ctx.error
        if error != "GL_NO_ERROR":
            raise GLContextError(f"{what} failed with {error}")

    def close(self) -> None:
        """Release every GL object the device made. The context itself stays."""
        if self.closed:
            return
        self.bind_idle_framebuffer()
        for framebuffer in self._framebuffers.values():
            framebuffer.release()
        self._framebuffers.clear()
        self.pool.clear()
        for program, vao in self._programs.values():
            vao.release()
            program.release()
        self._programs.clear()
        self._evictable.clear()
        for gpass in self._passes.values():
            gpass.release()
        self._passes.clear()
        self.closed = True


def _first_error(log: str) -> str:
    """The driver log's first error line (warnings often follow it), else its last line."""
    lines = [line.strip() for line in log.strip().splitlines() if line.strip()]
    return next((line for line in lines if "error" in line.lower()), lines[-1] if lines else "no log")


_default: GpuDevice | None = None


def default_device() -> GpuDevice:
    """The process-wide device on the process-wide context, made on first use."""
    global _default
    if _default is None or _default.closed:
        _default = GpuDevice()
    return _default
