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


_gl_finish = None  # glFinish called through ctypes, or False where no libGL could give it


def wait_for_gpu(ctx) -> None:
    """Block until the GPU has run every command issued, without holding Python's GIL.

    moderngl holds the GIL through its calls, so a read-back waiting there for llvmpipe's
    threads stalls every Python thread: a sequence's reader could not decode the next frame
    meanwhile (OpenEXR's decode holds the GIL too). ctypes lets go of it for the call. The
    library is glcontext's own choice (GLCONTEXT_LINUX_LIBGL, else libGL), whose GLVND dispatch
    reaches the current EGL context; where none loads, ctx.finish() does the same wait."""
    global _gl_finish
    if _gl_finish is None:
        try:
            library = ctypes.CDLL(os.environ.get("GLCONTEXT_LINUX_LIBGL") or ctypes.util.find_library("GL"))
            _gl_finish = library.glFinish
            _gl_finish.argtypes, _gl_finish.restype = [], None
        except (OSError, AttributeError, TypeError):
            _gl_finish = False
    if _gl_finish:
        _gl_finish()
    else:
        ctx.finish()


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


def float_texture(ctx, size, components: int, data=None):
    """A float32 texture with NEAREST filtering and clamp-to-edge: data, not images.

    GL's defaults are LINEAR and repeat; the CPU twins' borders are clamp-to-edge.
    """
    pixels = None if data is None else np.ascontiguousarray(data, dtype=np.float32)
    texture = ctx.texture(size, components, pixels, dtype="f4")
    texture.filter = (ctx.NEAREST, ctx.NEAREST)
    texture.repeat_x = texture.repeat_y = False
    return texture


def restore_state(ctx) -> None:
    """Put back the GL state every pass starts from: nothing enabled, counter-clockwise
    front faces, depth test `<`, additive blending. Passes call it in `finally`, so an
    exception never leaves culling, blending or a flipped winding behind."""
    ctx.enable_only(0)
    ctx.front_face = "ccw"
    ctx.depth_func = "<"
    ctx.blend_equation = ctx.FUNC_ADD
