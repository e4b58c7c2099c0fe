"""The G-buffer on the CPU: one float32 array per role (SPEC §2).

Roles are the names pipelines use (`gbuffer.depth`, …); `CHANNELS` maps each EXR
channel name to its role and component, and is the only table of that mapping.
Arrays are (H, W) or (H, W, C), top row first.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from npr_post.core.camera import projection_of

# Blender's sentinel for "no surface" in planar depth; never Inf or NaN.
BACKGROUND_DEPTH = 1.0e10

# EXR channel → (role, component index or None for a scalar role).
CHANNELS: dict[str, tuple[str, int | None]] = {
    "A": ("coverage", None),
    "Z": ("depth", None),
    "N.X": ("normal", 0),
    "N.Y": ("normal", 1),
    "N.Z": ("normal", 2),
    "NdotL": ("ndotl", None),
    "UV.U": ("uv", 0),
    "UV.V": ("uv", 1),
    "Pref.X": ("pref", 0),
    "Pref.Y": ("pref", 1),
    "Pref.Z": ("pref", 2),
    "silhouette": ("silhouette", None),
    "silhouetteProximity": ("silhouette_proximity", None),
    "id": ("id", None),
    "albedo.R": ("albedo", 0),
    "albedo.G": ("albedo", 1),
    "albedo.B": ("albedo", 2),
}

# Role → (components, background value).
ROLES: dict[str, tuple[int, float]] = {
    "coverage": (1, 0.0),
    "depth": (1, BACKGROUND_DEPTH),
    "normal": (3, 0.0),
    "ndotl": (1, 0.0),
    "uv": (2, 0.0),
    "pref": (3, 0.0),
    "silhouette": (1, 0.0),
    # 1 / (1 + d), d the distance in pixels from the pixel centre to the nearest contour edge
    # the silhouette pass drew, within its reach; 0 beyond. What lets a saved silhouette be
    # drawn again at another width (sobel_edges' silhouette_width). npr_post's own files only.
    "silhouette_proximity": (1, 0.0),
    "id": (1, 0.0),
    "albedo": (3, 0.0),  # linear surface colour, never premultiplied
    # A foreign file's rendered image (Blender's Combined, Nuke's rgba, plain R, G, B, A):
    # premultiplied linear RGBA, as EXR stores it. npr_post's own files have none.
    "beauty": (4, 0.0),
}

# Roles whose absence is normal and changes nothing a user asked for, so a pipeline reading
# one is not warned about it: only saved G-buffers carry the silhouette's proximity (a mesh
# input draws its silhouette at the width asked).
ROLES_OFTEN_ABSENT = {"silhouette_proximity"}


# The packing of the roles into three RGBA32F planes: the GPU pass's render targets
# (shaders/gbuffer.frag), upload and read-back, and the EXR reader, which decodes our own
# files straight into it. Role → (plane, components); the one table of the packing.
PLANES = ("normal_depth", "pref_coverage", "uv_ndotl_id")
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


def select_components(plane: np.ndarray, swizzle: str) -> np.ndarray:
    """The components `swizzle` of an (H, W, 4) plane, as a view; one component drops the axis."""
    first, count = _COMPONENT[swizzle[0]], len(swizzle)
    return plane[..., first] if count == 1 else plane[..., first:first + count]


def packed_gbuffer(planes: dict[str, np.ndarray], **fields) -> "GBuffer":
    """A GBuffer whose role arrays are views into the three (H, W, 4) `planes` (LAYOUT), so that
    uploading it copies the planes as they are (see `GBuffer.packed_planes`)."""
    roles = {role: select_components(planes[plane], swizzle) for role, (plane, swizzle) in LAYOUT.items()}
    return GBuffer(**roles, **fields, planes=planes)


@dataclass
class GBuffer:
    """A rendered or loaded G-buffer.

    Matrices use the column-vector convention (p_cam = world_to_camera @ p_world).
    `silhouette` is None until a silhouette pass has filled it.
    """

    coverage: np.ndarray  # (H, W)
    depth: np.ndarray  # (H, W) planar, −z_camera; BACKGROUND_DEPTH off the surface
    normal: np.ndarray  # (H, W, 3) unit, camera space, facing the camera
    ndotl: np.ndarray  # (H, W) signed N·L
    uv: np.ndarray  # (H, W, 2)
    pref: np.ndarray  # (H, W, 3) object-space rest position
    id: np.ndarray  # (H, W) object index, 0 for the background
    world_to_camera: np.ndarray  # (4, 4)
    world_to_ndc: np.ndarray  # (4, 4)
    light: np.ndarray  # (3,) unit, camera space, toward the light
    uv_source: str = "mesh"
    silhouette: np.ndarray | None = None  # (H, W)
    silhouette_proximity: np.ndarray | None = None  # (H, W): 1 / (1 + distance to a contour), see ROLES
    beauty: np.ndarray | None = None  # (H, W, 4) premultiplied RGBA, from another tool's render
    albedo: np.ndarray | None = None  # (H, W, 3) linear surface colour (SPEC §2), not premultiplied
    albedo_source: str = "default"  # npr_post/albedoSource: texture, material, vertex or default
    attributes: dict = field(default_factory=dict)  # other header attributes, kept on load
    # The packed planes the role arrays are views of, when they are (packed_gbuffer).
    planes: dict | None = field(default=None, repr=False, compare=False)
    # (box, roles): outside box = (x0, y0, x1, y1), inclusive, every role held its background
    # when the G-buffer was made from the arrays `roles` names (an autocropped file's data
    # window, npr_post.io.exr.conventions); see known_foreground.
    foreground: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return int(self.coverage.shape[1]), int(self.coverage.shape[0])

    def roles(self) -> dict[str, np.ndarray]:
        """The role arrays that are present, by role name."""
        return {name: getattr(self, name) for name in ROLES if getattr(self, name) is not None}

    def known_foreground(self) -> tuple[int, int, int, int] | None:
        """The box outside which every role is known to be its background, while that still
        holds: the packed planes and every other role the arrays it was made with (a role
        replaced since, e.g. by re-lighting, means unknown: None)."""
        if self.foreground is None or self.packed_planes() is None:
            return None
        box, made_with = self.foreground
        if any(getattr(self, role) is not array for role, array in made_with.items()):
            return None
        return box

    def packed_planes(self) -> dict[str, np.ndarray] | None:
        """The three LAYOUT planes, if every role array still is the view into them that
        packed_gbuffer made (a role replaced since, e.g. by re-lighting, means no)."""
        if self.planes is None:
            return None
        for role, (plane, swizzle) in LAYOUT.items():
            array, packed = getattr(self, role), self.planes[plane]
            start = packed.__array_interface__["data"][0] + _COMPONENT[swizzle[0]] * packed.itemsize
            if not (isinstance(array, np.ndarray) and array.dtype == np.float32
                    and array.__array_interface__["data"][0] == start and array.shape[:2] == packed.shape[:2]
                    and array.strides[:2] == packed.strides[:2]):
                return None
        return self.planes

    def channels(self) -> dict[str, np.ndarray]:
        """Every present role split into its EXR channels, contiguous float32 (H, W)."""
        out = {}
        for channel, (role, component) in CHANNELS.items():
            array = getattr(self, role)
            if array is None:
                continue
            plane = array if component is None else array[..., component]
            out[channel] = np.ascontiguousarray(plane, dtype=np.float32)
        return out


@dataclass(frozen=True)
class Frame:
    """Per-image values every node may read (GLSL uniforms u_light, u_ndc_to_ray, u_size).

    Perspective: ndc_to_ray = (1/P00, 1/P11, P02, P12) of the camera-to-NDC matrix P: the
    camera-space ray through NDC (x, y) is ((x + P02)/P00, (y + P12)/P11, −1), and the point at
    planar depth Z is Z times it. Orthographic (P's w row is (0, 0, 0, c): w does not depend on
    z), or no usable projection: ndc_to_ray = (0, 0, 0, 0), the convention for "every ray is the
    camera axis (0, 0, −1)", so the view vector is (0, 0, 1) everywhere; `orthographic` says so.
    """

    width: int
    height: int
    light: tuple[float, float, float]
    ndc_to_ray: tuple[float, float, float, float]
    orthographic: bool = False
    # The light in the rest position's space (u_object_light), taken as world space: R⁻¹·L with
    # R the rotation of world_to_camera. Hatching across the light slices Pref along it.
    object_light: tuple[float, float, float] = (0.0, 0.0, 1.0)

    @classmethod
    def of(cls, gbuffer: "GBuffer") -> "Frame":
        width, height = gbuffer.size
        return cls.from_matrices(width, height, gbuffer.light, gbuffer.world_to_camera, gbuffer.world_to_ndc)

    @classmethod
    def from_matrices(cls, width, height, light, world_to_camera, world_to_ndc) -> "Frame":
        """ndc_to_ray from the matrices (camera.projection_of decides which projection); an
        orthographic view, or one without a usable projection, has parallel rays."""
        light = np.asarray(light, dtype=np.float64)
        light = light / max(float(np.linalg.norm(light)), 1e-30)
        ndc_to_ray = (0.0, 0.0, 0.0, 0.0)
        if projection_of(world_to_camera, world_to_ndc) == "perspective":
            projection = np.asarray(world_to_ndc, dtype=np.float64) @ np.linalg.inv(world_to_camera)
            projection = projection / -projection[3, 2]  # w = −z: any homogeneous scale of P will do
            ndc_to_ray = (1.0 / projection[0, 0], 1.0 / projection[1, 1], projection[0, 2], projection[1, 2])
        orthographic = ndc_to_ray[0] == 0.0
        return cls(int(width), int(height), tuple(float(c) for c in light), tuple(float(c) for c in ndc_to_ray),
                   orthographic, object_light(light, world_to_camera))


def object_light(light: np.ndarray, world_to_camera) -> tuple[float, float, float]:
    """The camera-space light in world space, R⁻¹·L (R: world_to_camera's 3×3, scale allowed);
    the camera-space light itself when R is singular or not finite."""
    rotation = np.asarray(world_to_camera, dtype=np.float64)[:3, :3]
    try:
        world = np.linalg.solve(rotation, light)
    except np.linalg.LinAlgError:
        world = light
    norm = float(np.linalg.norm(world))
    if not (np.isfinite(norm) and norm > 0):
        world, norm = light, max(float(np.linalg.norm(light)), 1e-30)
    return tuple(float(c) for c in world / norm)


def view_vectors(frame: Frame) -> np.ndarray:
    """(H, W, 3) unit vectors from the surface toward the camera: normalize(−ray), or (0, 0, 1)
    everywhere when the rays are parallel (ndc_to_ray.xy = 0: orthographic).

    CPU twin of npr_view_vector in shaders/common.glsl. Pixel centres map to NDC as
    x = 2 (col + ½)/W − 1, y = 1 − 2 (row + ½)/H (row 0 is the top).
    """
    sx, sy, ox, oy = (np.float32(v) for v in frame.ndc_to_ray)
    if sx == 0 and sy == 0:
        return np.broadcast_to(np.array([0, 0, 1], np.float32), (frame.height, frame.width, 3)).copy()
    cols = (np.arange(frame.width, dtype=np.float32) + np.float32(0.5)) / np.float32(frame.width)
    rows = (np.arange(frame.height, dtype=np.float32) + np.float32(0.5)) / np.float32(frame.height)
    u, v = np.meshgrid(cols, rows)
    ray = np.stack([(u * 2 - 1 + ox) * sx, (1 - v * 2 + oy) * sy, -np.ones_like(u)], axis=-1)
    return (-ray / np.linalg.norm(ray, axis=-1, keepdims=True)).astype(np.float32)
