"""The one place that creates an OpenGL context, and the few GL helpers every pass shares.

Headless EGL, OpenGL 4.5 core. Works on Mesa's llvmpipe and on a GPU vendor's EGL.
One context per process; what lives on it (programs, textures) is owned by a
`npr_post.gpu.device.GpuDevice`.

Environment overrides, for machines with an unusual EGL install:
  NPR_POST_LIBEGL      EGL library to load (default: glcontext's choice, libEGL.so.1)
  NPR_POST_EGL_DEVICE  EGL device index (default 0)
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import threading
from contextlib import contextmanager

import moderngl
import numpy as np

from npr_post.core.errors import GLContextError, UsageError

REQUIRED_GL_VERSION = 450

_context = None


_context_thread: int | None = None


def get_context():
    """Return the process-wide moderngl context, creating it on first use."""
    global _context, _context_thread
    if _context is None:
        _context = _create_context()
        _context_thread = threading.get_ident()
    return _context


def release_context() -> None:
    """Release the process-wide context, if one was made (at exit: see cli.entry)."""
    global _context, _context_thread
    if _context is not None:
        _context.release()
        _context = _context_thread = None


_gl = None  # libGL through ctypes (glcontext's choice of library), or False where none loads


def _gl_library():
    """libGL through ctypes: its calls let go of Python's GIL, which moderngl's never do. The
    library is glcontext's own choice (GLCONTEXT_LINUX_LIBGL, else libGL), whose GLVND dispatch
    reaches the current EGL context; False where none loads (callers then use moderngl)."""
    global _gl
    if _gl is None:
        try:
            path = os.environ.get("GLCONTEXT_LINUX_LIBGL") or ctypes.util.find_library("GL")
            if path is None:
                raise OSError("no libGL")  # (CDLL(None) would be the process's own symbols)
            library = ctypes.CDLL(path)
            uint, pointer = ctypes.c_uint, ctypes.POINTER(ctypes.c_uint)
            for name, argtypes, restype in (
                    ("glFinish", [], None),
                    ("glGenTextures", [ctypes.c_int, pointer], None),
                    ("glDeleteTextures", [ctypes.c_int, pointer], None),
                    ("glBindTexture", [uint, uint], None),
                    ("glTexImage2D", [uint, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int, uint,
                                      uint, ctypes.c_void_p], None),
                    ("glTexImage2DMultisample", [uint, ctypes.c_int, uint, ctypes.c_int, ctypes.c_int, ctypes.c_ubyte],
                     None),
                    ("glPixelStorei", [uint, ctypes.c_int], None),
                    ("glTexSubImage2D", [uint, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                                         uint, uint, ctypes.c_void_p], None)):
                function = getattr(library, name)
                function.argtypes, function.restype = argtypes, restype
            _gl = library
        except (OSError, AttributeError, TypeError):
            _gl = False
    return _gl


def software_rasterizer(ctx) -> bool:
    """Whether the context's GL runs on the CPU (Mesa's llvmpipe or softpipe)."""
    renderer = str(ctx.info.get("GL_RENDERER", "")).lower()
    return "llvmpipe" in renderer or "softpipe" in renderer


def wait_for_gpu(ctx) -> None:
    """Block until the GPU has run every command issued, without holding Python's GIL.

    moderngl holds the GIL through its calls, so a read-back waiting there for llvmpipe's
    threads stalls every Python thread: a sequence's reader could not go on with the next
    frame meanwhile (the decode itself lets go of the GIL, but not the rest of the read).
    ctypes lets go of it for the call; where
    no libGL loads, ctx.finish() does the same wait."""
    gl = _gl_library()
    if gl:
        gl.glFinish()
    else:
        ctx.finish()


# (dtype, components) → (internal format, pixel format, pixel type): moderngl's own choices.
_GL_FORMATS = {("f4", 1): (0x822E, 0x1903, 0x1406), ("f4", 2): (0x8230, 0x8227, 0x1406),
               ("f4", 3): (0x8815, 0x1907, 0x1406), ("f4", 4): (0x8814, 0x1908, 0x1406),
               ("f1", 1): (0x8229, 0x1903, 0x1401), ("f1", 4): (0x8058, 0x1908, 0x1401)}
_TEXTURE_2D, _TEXTURE_2D_MULTISAMPLE = 0x0DE1, 0x9100
_UNPACK_ROW_LENGTH, _UNPACK_ALIGNMENT = 0x0CF2, 0x0CF5


def write_texels(texture, array: np.ndarray, box=None) -> None:
    """Write `array` ((H, W) or (H, W, C) of the texture's size, components and dtype, or RGB
    for an RGBA32F texture; rows = texel y) into the texture: only the texels of `box` =
    (x, y, w, h), None for all. Through ctypes, GL reads the rectangle straight out of the
    array (GL_UNPACK_ROW_LENGTH: nothing is copied out first) without holding the GIL, which
    moderngl's write holds through its copy (a sequence's decoder waits meanwhile). Where no
    libGL loads: moderngl's write of a copy. RGB into RGBA gets alpha 1 (GL's conversion of
    GL_RGB data): an RGB role needs no RGBA copy (at 1080p 5 ms, where building one took 21,
    hand-timed)."""
    width, height = texture.size
    components = array.shape[2] if array.ndim == 3 else 1
    rgb_into_rgba = (components, texture.components, texture.dtype) == (3, 4, "f4")
    if array.shape[:2] != (height, width) or array.size != width * height * components \
            or (components != texture.components and not rgb_into_rgba) \
            or array.itemsize != (1 if texture.dtype == "f1" else 4):
        raise ValueError(f"an array of {array.shape} {array.dtype} for a {width}x{height} texture of "
                         f"{texture.components} {texture.dtype} components")  # (GL would read past its end)
    x, y, w, h = box if box is not None else (0, 0, width, height)
    gl, key = _gl_library(), (texture.dtype, components)
    if not gl or key not in _GL_FORMATS or texture.samples or not array.flags.c_contiguous:
        part = array[y:y + h, x:x + w]
        if rgb_into_rgba:
            part = np.concatenate([part, np.ones((h, w, 1), np.float32)], axis=-1)
        texture.write(np.ascontiguousarray(part), viewport=(x, y, w, h))
        return
    _, pixel_format, pixel_type = _GL_FORMATS[key]  # the array's format: GL converts to the texture's
    first = (y * width + x) * components * array.itemsize  # byte offset of texel (x, y)
    gl.glBindTexture(_TEXTURE_2D, texture.glo)
    gl.glPixelStorei(_UNPACK_ROW_LENGTH, width)
    gl.glPixelStorei(_UNPACK_ALIGNMENT, 1)
    try:
        gl.glTexSubImage2D(_TEXTURE_2D, 0, x, y, w, h, pixel_format, pixel_type,
                           ctypes.c_void_p(array.ctypes.data + first))
    finally:
        gl.glPixelStorei(_UNPACK_ROW_LENGTH, 0)
        gl.glBindTexture(_TEXTURE_2D, 0)


def new_texture(ctx, size, components: int, dtype: str, samples: int = 0, clamp: bool = False):
    """An empty texture with NEAREST filtering (clamp-to-edge with `clamp`), allocated without
    holding the GIL: llvmpipe clears a new texture's memory, the first touch of every page
    (about 20 ms for a 1080p RGBA32F texture here, 60–400 ms at 4K, hand-timed), and a thread loading the
    input meanwhile (trimesh's parsing) would wait for it under moderngl. It is made through
    ctypes and wrapped by moderngl (`external_texture`), which then never deletes it: release
    it with `delete_texture`. Where no libGL loads, or its calls reach no context (no name
    comes back), moderngl makes it. As moderngl's, an allocation that fails leaves GL's error
    flag set for the pass's own check (GpuDevice.check_error); reading the flag here would
    take an earlier draw's error for this texture's."""
    gl, key = _gl_library(), (dtype, components)
    name = ctypes.c_uint(0)
    if gl and key in _GL_FORMATS:
        gl.glGenTextures(1, ctypes.byref(name))
    if name.value == 0:
        texture = ctx.texture(size, components, samples=samples, dtype=dtype)
    else:
        internal, pixel_format, pixel_type = _GL_FORMATS[key]
        target = _TEXTURE_2D_MULTISAMPLE if samples else _TEXTURE_2D
        gl.glBindTexture(target, name)
        if samples:
            gl.glTexImage2DMultisample(target, samples, internal, size[0], size[1], 1)
        else:
            gl.glTexImage2D(target, 0, internal, size[0], size[1], 0, pixel_format, pixel_type, None)
        gl.glBindTexture(target, 0)
        texture = ctx.external_texture(name.value, tuple(size), components, samples, dtype)
        texture.extra = _EXTERNAL
    if not samples:
        texture.filter = (ctx.NEAREST, ctx.NEAREST)  # (GL's default minifying filter wants mipmaps)
        texture.repeat_x = texture.repeat_y = not clamp
    return texture


def delete_texture(texture) -> None:
    """Release a texture from `new_texture`, deleting the GL object when moderngl does not own it."""
    name = ctypes.c_uint(texture.glo)
    texture.release()
    if texture.extra is _EXTERNAL:
        _gl_library().glDeleteTextures(1, ctypes.byref(name))
        texture.extra = None


_EXTERNAL = "made through ctypes: delete_texture deletes it"  # new_texture's mark, in moderngl's `extra`


def check_thread() -> None:
    """Refuse GL work from a thread other than the context's: EGL keeps a context current in
    one thread, and calls from any other draw nothing, silently (blank frames)."""
    if _context is not None and threading.get_ident() != _context_thread:
        raise GLContextError("the OpenGL context was made in another thread; GL work must stay on that thread "
                             "(an npr_post bug)")


def _create_context():
    kwargs = {"backend": "egl", "require": REQUIRED_GL_VERSION}
    libegl = os.environ.get("NPR_POST_LIBEGL")
    if libegl:
        kwargs["libegl"] = libegl
    device = os.environ.get("NPR_POST_EGL_DEVICE")
    if device:
        try:
            kwargs["device_index"] = int(device)
        except ValueError:
            raise UsageError(f"NPR_POST_EGL_DEVICE must be a whole number (an EGL device index), "
                             f"got {device!r}") from None
    try:
        return moderngl.create_standalone_context(**kwargs)
    except Exception as exc:  # glcontext raises bare Exception with a useful message
        raise GLContextError(f"no usable OpenGL {REQUIRED_GL_VERSION // 100}.{REQUIRED_GL_VERSION % 100 // 10} "
                             f"context through EGL: {_explain(str(exc))}") from exc


def _explain(message: str) -> str:
    """Turn glcontext's terse messages into what is missing and what to do."""
    if "not loaded" in message:
        return (f"{message} (install Mesa's EGL, e.g. Debian's libegl1 and libgl1-mesa-dri, "
                "or point NPR_POST_LIBEGL at your EGL library)")
    if "device" in message:
        return f"{message} (set NPR_POST_EGL_DEVICE to an existing device index)"
    return message


def describe(ctx) -> str:
    """One line naming the vendor, renderer and GL version, for --debug."""
    info = ctx.info
    return f"OpenGL {info['GL_VERSION']} | {info['GL_VENDOR']} | {info['GL_RENDERER']}"


def max_framebuffer_size(ctx) -> tuple[int, int]:
    """Largest (width, height) a render target may have on this context."""
    info = ctx.info
    tex = int(info["GL_MAX_TEXTURE_SIZE"])
    rbo = int(info.get("GL_MAX_RENDERBUFFER_SIZE", tex))
    vp_w, vp_h = (int(v) for v in info["GL_MAX_VIEWPORT_DIMS"])
    return min(tex, rbo, vp_w), min(tex, rbo, vp_h)


@contextmanager
def scissoring():
    """`scissor(framebuffer, box, mask=None)`, which sets a framebuffer's scissor (None: the
    whole image) and colour mask and returns it; on leaving, every framebuffer so set gets the
    whole image and all its channels back. Framebuffers are cached and shared (GpuDevice.framebuffer):
    the next user must not inherit either. (moderngl's colour-mask setter only stores the mask;
    `use` puts the full one back in GL's state too.)"""
    scissored, masked = [], []

    def scissor(framebuffer, box, mask=None):
        framebuffer.scissor = box
        scissored.append(framebuffer)
        if mask is not None:
            framebuffer.color_mask = mask
            masked.append(framebuffer)
        return framebuffer

    try:
        yield scissor
    finally:
        for framebuffer in scissored:
            framebuffer.scissor = None
        for framebuffer in masked:
            framebuffer.color_mask = (True, True, True, True)
            framebuffer.use()


def show_front_faces(ctx, cull: bool, flags: int = 0) -> None:
    """Enable `flags`, with back faces culled when `cull` (a closed mesh seen from outside;
    open ones are two-sided), for a mesh drawn through GL_FLIP_Y: the flip mirrors the
    winding, so its counter-clockwise front faces arrive clockwise (restore_state puts the
    winding back)."""
    ctx.enable_only(flags | (ctx.CULL_FACE if cull else 0))
    ctx.cull_face = "back"
    ctx.front_face = "cw"


def restore_state(ctx) -> None:
    """Put back the GL state every pass starts from: nothing enabled, counter-clockwise
    front faces, depth test `<`, additive blending. Passes call it in `finally`, so an
    exception never leaves culling, blending or a flipped winding behind."""
    ctx.enable_only(0)
    ctx.front_face = "ccw"
    ctx.depth_func = "<"
    ctx.blend_equation = ctx.FUNC_ADD
