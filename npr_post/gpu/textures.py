"""The G-buffer on the GPU: role textures, their packing, upload and read-back.

A `GpuGBuffer` owns its textures (taken from the device's pool) until its
`release()` — or the end of its `with` block — hands them back, so a second
render never overwrites a G-buffer somebody still holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from npr_post.core.bbox import of_arrays
from npr_post.core.budget import require
from npr_post.core.errors import InputError, UsageError
from npr_post.core.gbuffer import LAYOUT, PLANES, Frame, GBuffer, packed_gbuffer, select_components
from npr_post.graph.node_types import FORMATS
from npr_post.gpu.context import max_framebuffer_size, wait_for_gpu, write_texels

TARGETS = PLANES  # the pass's three RGBA32F render targets hold core.gbuffer's packed planes
# Bytes per pixel a rendered G-buffer allocates: three RGBA32F targets, the silhouette's
# R32F and its proximity's (for EXR files) and a depth buffer (24-bit, stored in 32).
BYTES_PER_PIXEL = len(TARGETS) * 16 + 4 + 4 + 4


@dataclass
class TextureValue:
    """A socket's value on the GPU: a texture and the components that hold it."""

    texture: object
    swizzle: str
    # Outside this box (npr_post.core.bbox) the texture holds stale texels: the value there is
    # its edge's, and reads clamp to it. None: every texel is the value's own.
    bbox: tuple[int, int, int, int] | None = None
    # 0 wherever the G-buffer's coverage is 0 outside its bbox (NodeType.zero_where)
    zero_outside: bool = False


@dataclass
class GpuGBuffer:
    """The G-buffer as textures, by role, with its camera; owns its textures until released."""

    frame: Frame
    roles: dict[str, TextureValue]
    world_to_camera: np.ndarray
    world_to_ndc: np.ndarray
    light: np.ndarray
    uv_source: str = "mesh"
    pool: object = None  # the TexturePool the owned textures go back to
    owned: list = field(default_factory=list)
    samples: int = 1  # rendered with N×N samples per output pixel: the textures are N× the output size
    albedo_source: str = "default"
    objects: int = 2  # 1 when it holds one object (no id boundary can exist), else 2 (one or more)
    # Outside the box `bbox` every role's value is its background value, the coverage 0
    # (npr_post.core.bbox; a rendered role's texels there are stale, see `fill`); None: unknown.
    bbox: tuple[int, int, int, int] | None = None
    # A rendered G-buffer's roles are drawn only inside their boxes, an uploaded one's written
    # only inside its bbox (TextureValue.bbox): the texels outside are stale, and `complete`
    # fills them (with gpu.fill.fill_all, given here) before anything reads a role back whole.
    fill: object = field(default=None, repr=False)

    @property
    def size(self) -> tuple[int, int]:
        """The size of the textures (N× the output size when supersampled)."""
        return self.frame.width, self.frame.height

    def complete(self, names=None) -> "GpuGBuffer":
        """The roles `names` (None: every role) with every texel their own: the stale texels
        outside a role's box filled with its edge's (the background) value, once per texture;
        the roles that share a filled texture are whole too. Before a read-back."""
        if self.fill is not None:
            wanted = {name: self.roles[name] for name in (self.roles if names is None else names)
                      if name in self.roles}
            filled = {id(value.texture) for value in wanted.values() if value.bbox is not None}
            if filled:
                self.fill(wanted)
                self.roles.update({name: replace(value, bbox=None) for name, value in self.roles.items()
                                   if id(value.texture) in filled})
        return self

    def release(self) -> None:
        """Hand the textures back to the pool; the roles are unusable afterwards."""
        for texture in self.owned:
            self.pool.release(texture)
        self.owned.clear()
        self.roles = {}

    def __enter__(self) -> "GpuGBuffer":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def check_size(ctx, width: int, height: int, samples: int = 1) -> None:
    """Refuse render sizes the context or the machine cannot hold, before allocating.
    samples: the N of N×N supersampling that made this size (named in the refusal)."""
    if width < 1 or height < 1:
        raise UsageError(f"image size must be at least 1x1, got {width}x{height}")
    max_w, max_h = max_framebuffer_size(ctx)
    if width > max_w or height > max_h:
        made = f" (--size {width // samples}x{height // samples} at --samples {samples})" if samples > 1 else ""
        raise UsageError(f"image size {width}x{height}{made} exceeds this OpenGL context's limit of "
                         f"{max_w}x{max_h}; choose a smaller --size" + (" or fewer --samples" if samples > 1 else ""))
    # The targets, and about as much again for the pipeline's intermediates and the read-back.
    require(width * height * BYTES_PER_PIXEL * 2, f"an image of {width}x{height}",
            "choose a smaller --size (or fewer --samples), or raise --max-memory", UsageError)


def pack_targets(gbuffer: GBuffer) -> dict[str, np.ndarray]:
    """The G-buffer's roles packed into the pass's (H, W, 4) target layout, for upload: the
    planes it is already packed in when it is (an EXR of ours, a read-back), else new ones."""
    packed = gbuffer.packed_planes()
    if packed is not None:
        return packed
    width, height = gbuffer.size
    planes = {name: np.zeros((height, width, 4), dtype=np.float32) for name in TARGETS}
    for role, (target, swizzle) in LAYOUT.items():
        first, count = "xyzw".index(swizzle[0]), len(swizzle)
        planes[target][..., first:first + count] = np.asarray(getattr(gbuffer, role)).reshape(height, width, count)
    return planes


def role_values(textures: dict, silhouette=None, beauty=None, albedo=None, proximity=None,
                bbox=None) -> dict[str, TextureValue]:
    """Each role as (target texture, swizzle), per LAYOUT; the silhouette (and its proximity),
    beauty and albedo if there are; each stale outside `bbox` (TextureValue.bbox) when given."""
    roles = {role: TextureValue(textures[target], swizzle, bbox) for role, (target, swizzle) in LAYOUT.items()}
    for role, texture, swizzle in (("silhouette", silhouette, "x"), ("silhouette_proximity", proximity, "x"),
                                   ("beauty", beauty, "xyzw"), ("albedo", albedo, "xyz")):
        if texture is not None:
            roles[role] = TextureValue(texture, swizzle, bbox)
    return roles


# The pool keys (components) upload_gbuffer takes for each optional role a G-buffer holds;
# it always takes one RGBA32F texture per target plane.
UPLOAD_KEYS = {"silhouette": 1, "silhouette_proximity": 1, "beauty": 4, "albedo": 4}


def upload_keys(roles) -> list[int]:
    """The pool keys upload_gbuffer takes for a G-buffer holding `roles` (Stylizer.reserve)."""
    return [4] * len(TARGETS) + [UPLOAD_KEYS[role] for role in UPLOAD_KEYS if role in roles]


def upload_gbuffer(device, gbuffer: GBuffer, fill) -> GpuGBuffer:
    """Upload a CPU G-buffer into pooled textures, in the layout the pass renders.

    When the corner texel is off the surface, only the bbox (core.bbox.of_arrays: outside it
    each array holds its first texel's value, the coverage 0) is written: the texels outside
    are stale, as a rendered G-buffer's are, and each role's TextureValue.bbox says so (reads
    clamp to the box; GpuGBuffer.complete fills them with `fill`, gpu.fill.fill_all given the
    device). A covered corner (a backdrop, a beauty pass) uploads every texel: the executor
    takes a role's box for "the coverage is 0 outside", which would not hold."""
    width, height = gbuffer.size
    try:
        check_size(device.ctx, width, height)
    except UsageError as exc:
        raise InputError(f"the G-buffer cannot be uploaded: {exc}") from None
    arrays = dict(pack_targets(gbuffer))  # texture name → the (H, W, C) array it holds
    for role in UPLOAD_KEYS:
        array = getattr(gbuffer, role)
        if array is None:
            continue
        # (albedo: RGB written into an RGBA texture, as RGB32F need not be renderable; alpha 1)
        arrays[role] = np.ascontiguousarray(array, dtype=np.float32)
    known = gbuffer.known_foreground()
    box = of_arrays(list(arrays.values()), (width, height), known) if gbuffer.coverage[0, 0] == 0 else None
    owned, textures = [], {}
    try:
        for name, array in arrays.items():
            textures[name] = device.pool.acquire((width, height), 4 if name in TARGETS else UPLOAD_KEYS[name])
            owned.append(textures[name])
            write_texels(textures[name], array, box)
    except BaseException:
        for texture in owned:
            device.pool.release(texture)
        raise
    roles = role_values(textures, textures.get("silhouette"), textures.get("beauty"), textures.get("albedo"),
                        textures.get("silhouette_proximity"), bbox=box)
    ids = gbuffer.id if known is None else gbuffer.id[max(known[1], 0):max(known[3] + 1, 0),
                                                       max(known[0], 0):max(known[2] + 1, 0)]
    return GpuGBuffer(Frame.of(gbuffer), roles,
                      gbuffer.world_to_camera,
                      gbuffer.world_to_ndc, np.asarray(gbuffer.light, dtype=np.float64), gbuffer.uv_source,
                      device.pool, owned, albedo_source=gbuffer.albedo_source,
                      objects=1 if float(np.nanmax(ids, initial=0.0)) <= 1.0 else 2,
                      bbox=box,  # (a bbox also says the coverage is 0 outside it: NodeType.zero_where)
                      fill=None if box is None else fill)


def read_value(value: TextureValue, fmt: str) -> np.ndarray:
    """Read one socket's texture back: (H, W) for float, (H, W, C) otherwise; top row first.
    An 8-bit encoded colour output comes back as it is stored: (H, W, 4) uint8 sRGB + alpha."""
    if value.bbox is not None:
        raise ValueError("a value with a bbox holds stale texels outside it: fill it first "
                         "(Executor._filled, GpuGBuffer.complete)")
    texture = value.texture
    width, height = texture.size
    wait_for_gpu(texture.ctx)  # the wait without the GIL; read_into then only copies
    if texture.dtype == "f1":
        encoded = np.empty((height, width, 4), dtype=np.uint8)
        texture.read_into(encoded)
        return encoded
    buffer = np.empty((height, width, texture.components), dtype=np.float32)
    texture.read_into(buffer)
    return select_components(buffer, value.swizzle[:FORMATS[fmt]])


def read_gbuffer_back(gpu: GpuGBuffer) -> GBuffer:
    """Read a GPU G-buffer into a CPU `GBuffer`; the role arrays are views into the
    three read planes (no copies), so uploading it again copies the planes as they are."""
    width, height = gpu.size
    planes = {}
    gpu.complete()
    wait_for_gpu(next(iter(gpu.roles.values())).texture.ctx)
    for role, (target, _) in LAYOUT.items():
        if target not in planes:
            planes[target] = np.empty((height, width, 4), dtype=np.float32)
            gpu.roles[role].texture.read_into(planes[target])
    extra = {role: read_value(gpu.roles[role], fmt) for role, fmt in (
        ("silhouette", "float"), ("silhouette_proximity", "float"), ("albedo", "vec3"), ("beauty", "vec4"))
        if role in gpu.roles}
    return packed_gbuffer(planes, world_to_camera=np.array(gpu.world_to_camera),
                          world_to_ndc=np.array(gpu.world_to_ndc), light=np.array(gpu.light),
                          uv_source=gpu.uv_source, albedo_source=gpu.albedo_source, **extra)
