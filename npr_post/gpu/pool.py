"""The texture pool: float textures, 8-bit colour targets and depth or multisampled
renderbuffers, keyed by size and kind; released ones are handed out again, so a frame after
the first allocates nothing."""

from __future__ import annotations

from collections import defaultdict

import moderngl

from npr_post.gpu.context import delete_texture, new_texture

DEPTH = "depth"  # the pool's key for 24-bit depth renderbuffers
RGBA8 = "rgba8"  # the pool's key for 8-bit RGBA textures (encoded colour outputs)
MSAA4 = "msaa4"  # the pool's key for 4x multisampled R8 textures (the area pass: 0 or 1 a sample)
R8 = "r8"  # the pool's key for one-channel 8-bit textures (the area pass: the centre flags, 0 or 1)


class TexturePool:
    """Float textures (and depth renderbuffers) keyed by (size, components); released ones
    are handed out again. `live` counts what is checked out, `created` what was allocated."""

    def __init__(self, ctx):
        self.ctx = ctx
        self._free: dict[tuple, list] = defaultdict(list)
        self._key: dict[int, tuple] = {}  # id(texture) → its (size, components) key
        self._all: list = []
        self.live = 0
        self.peak = 0
        self.created = 0

    def acquire(self, size: tuple[int, int], components: int | str):
        key = (tuple(size), components)
        free = self._free[key]
        if free:
            texture = free.pop()
        else:
            if components == DEPTH:
                texture = self.ctx.depth_renderbuffer(key[0])
            elif components == MSAA4:
                # Read by texelFetch(sampler2DMS); 8 bits hold the 0 or 1 each sample stores exactly,
                # and clearing and writing a quarter of R32F's bytes took the 4K area pass 248 → 185 ms.
                texture = new_texture(self.ctx, key[0], 1, "f1", samples=4)
            elif components == R8:
                texture = new_texture(self.ctx, key[0], 1, "f1", clamp=True)
            elif components == RGBA8:
                texture = new_texture(self.ctx, key[0], 4, "f1")
            else:  # float data: clamp-to-edge, as the CPU twins' borders
                texture = new_texture(self.ctx, key[0], components, "f4", clamp=True)
            self._key[id(texture)] = key
            self._all.append(texture)
            self.created += 1
        self.live += 1
        self.peak = max(self.peak, self.live)
        return texture

    def reserve(self, size: tuple[int, int], keys) -> None:
        """Make sure the pool holds, free, one texture of `size` for each of `keys` (a key
        repeated: that many at once), allocating what it lacks now (see Stylizer.reserve)."""
        taken = []
        try:
            for key in keys:  # (one by one: a failing allocation leaves the earlier ones in `taken`)
                taken.append(self.acquire(size, key))
        finally:
            for texture in taken:
                self.release(texture)

    def release(self, texture) -> None:
        free = self._free[self._key[id(texture)]]
        assert texture not in free, "a pooled texture was released twice"  # two owners would share it
        self.live -= 1
        free.append(texture)

    def clear(self) -> None:
        """Release every texture the pool made (checked out or not) on the GPU."""
        for texture in self._all:
            if isinstance(texture, moderngl.Texture):
                delete_texture(texture)
            else:
                texture.release()  # a depth renderbuffer
        self._all.clear()
        self._key.clear()
        self._free.clear()
        self.live = 0
