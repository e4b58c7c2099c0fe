"""Filling a texture outside its bbox (npr_post.core.bbox): every texel there takes the value
of the nearest texel of the box's edge, which holds the value the texture has everywhere
outside it (a pass's result over the background, a G-buffer role's background value).

Drawn in place as up to four scissored strips (shaders/fill_outside.frag) that read only the
box and write only outside it: disjoint texels, GL 4.5 §9.3.1's first exception to the
feedback-loop rule.
"""

from __future__ import annotations

from dataclasses import replace

from npr_post.core.bbox import edge_texels, outside
from npr_post.core.resources import shader_source
from npr_post.gpu.textures import TextureValue


def fill_outside(device, value: TextureValue, wait: bool = True) -> TextureValue:
    """`value` with every texel its own (its texture filled in place; None bbox: as it is).
    wait=False: the caller has waited for the passes before (fill_all, once for all)."""
    if value.bbox is None:
        return value
    ctx, texture, box = device.ctx, value.texture, value.bbox
    program, vao = device.fullscreen_program(lambda: shader_source("fill_outside.frag"), key="fill_outside.frag")
    program["source"].value = 0
    program["box"].value = edge_texels(box)
    texture.use(location=0)
    framebuffer = device.framebuffer([texture])
    framebuffer.use()
    ctx.enable_only(0)
    if wait:
        device.wait_before_draw()
    try:
        for strip in outside(box, tuple(texture.size)):
            framebuffer.scissor = strip
            vao.render(vertices=3)
    finally:
        framebuffer.scissor = None
    return replace(value, bbox=None)


def fill_all(device, values: dict) -> dict:
    """`values` (name → TextureValue) with every texel their own: each texture filled once, however
    many values share it (a G-buffer's depth and normal, two outputs of one pass)."""
    filled = set()
    whole = {}
    if any(value.bbox is not None for value in values.values()):
        device.wait_before_draw()  # (the fills read only what earlier passes wrote, never each other)
    for name, value in values.items():
        if value.bbox is not None and id(value.texture) not in filled:
            fill_outside(device, value, wait=False)
            filled.add(id(value.texture))
        whole[name] = replace(value, bbox=None)
    return whole
