"""Resolving supersampled outputs (--samples N): N×N samples per output pixel → one.

Colour and line coverage are box-filtered (premultiplied colour averages correctly; its
alpha becomes the covered share of the pixel); G-buffer data is point-sampled, never averaged
across an edge. See shaders/resolve.frag.
"""

from __future__ import annotations

from npr_post.core.resources import shader_source, with_define
from npr_post.gpu.context import restore_state
from npr_post.gpu.pool import RGBA8
from npr_post.gpu.textures import TextureValue

BOX, POINT = 0, 1


def resolve(device, value: TextureValue, samples: int, mode: int, encode: bool = False) -> TextureValue:
    """A pooled texture of the output size holding `value` resolved (the caller releases it)."""
    source = shader_source("resolve.frag")
    for name, define in (("NPR_SAMPLES", samples), ("NPR_POINT", int(mode == POINT)), ("NPR_ENCODE", int(encode))):
        source = with_define(source, name, str(define))
    program, vao = device.fullscreen_program(source, f"resolve {samples} {mode} {encode}", evictable=True)
    width, height = value.texture.size
    size = (width // samples, height // samples)
    components = RGBA8 if encode else value.texture.components
    target = device.pool.acquire(size, components)
    try:
        device.framebuffer([target]).use()
        device.ctx.enable_only(0)
        program["source"].value = 0
        value.texture.use(location=0)
        device.wait_before_draw()  # (it samples the supersampled pass's target)
        vao.render(vertices=3)
        device.check_error("resolving the samples")
    except BaseException:
        device.pool.release(target)
        raise
    finally:
        restore_state(device.ctx)
    return TextureValue(target, "xyzw" if encode else value.swizzle)
