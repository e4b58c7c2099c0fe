"""The perspective camera: orbit framing, view and projection matrices.

Camera space is OpenGL's (SPEC §1): right-handed, camera at the origin looking
down −Z, +Y up, +X right. Matrices here use the column-vector convention,
p_camera = world_to_camera @ p_world; the EXR writer transposes them into
OpenEXR's row-vector convention.

NDC is OpenGL's: x right and y up in [−1, 1] over the image, z in [−1, 1] from
the near to the far plane. The G-buffer pass alone renders upside down
(`GL_FLIP_Y`) so that its textures hold the top image row first, like numpy and
EXR: that is the one place where GL's bottom-up origin is flipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npr_post.core.errors import UsageError

DEFAULT_SIZE = (1024, 1024)
DEFAULT_FOV = 40.0  # vertical, degrees
DEFAULT_AZIMUTH = 30.0  # degrees around +Y; 0 looks at the model's +Z side
DEFAULT_ELEVATION = 15.0  # degrees above the horizon
# Toward the light, camera space: up and to the right of the viewer, from the front.
DEFAULT_LIGHT = (1.0, 1.0, 1.0)

# Clip-space y → −y: rendered textures then hold the top row at row 0.
GL_FLIP_Y = np.diag([1.0, -1.0, 1.0, 1.0])


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    fov_y: float  # degrees
    world_to_camera: np.ndarray  # (4, 4) float64, rigid
    near: float
    far: float

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def camera_to_ndc(self) -> np.ndarray:
        """OpenGL's perspective projection (to clip space; NDC after the divide by w)."""
        f = 1.0 / math.tan(math.radians(self.fov_y) / 2.0)
        n, fa = self.near, self.far
        return np.array([
            [f / self.aspect, 0.0, 0.0, 0.0],
            [0.0, f, 0.0, 0.0],
            [0.0, 0.0, (fa + n) / (n - fa), 2.0 * fa * n / (n - fa)],
            [0.0, 0.0, -1.0, 0.0],
        ])

    @property
    def world_to_ndc(self) -> np.ndarray:
        return self.camera_to_ndc @ self.world_to_camera


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """World-to-camera matrix of a camera at `eye` looking at `target`."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    if abs(np.dot(forward, up)) > 0.999:  # looking straight up or down: any other up will do
        up = np.array([0.0, 0.0, -1.0]) if forward[1] < 0 else np.array([0.0, 0.0, 1.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    rotation = np.stack([right, true_up, -forward])  # rows: camera axes in world space
    view = np.eye(4)
    view[:3, :3] = rotation
    view[:3, 3] = -rotation @ eye
    return view


def framing_distance(radius: float, fov_y: float, aspect: float) -> float:
    """Distance at which a sphere of `radius` just fits the narrower field of view."""
    half_y = math.radians(fov_y) / 2.0
    half_x = math.atan(math.tan(half_y) * aspect)
    return radius / math.sin(min(half_x, half_y))


def orbit_camera(centre, radius: float, size=DEFAULT_SIZE, azimuth=DEFAULT_AZIMUTH,
                 elevation=DEFAULT_ELEVATION, distance: float | None = None,
                 fov_y=DEFAULT_FOV) -> Camera:
    """A camera orbiting the bounding sphere (centre, radius).

    distance is in bounding-sphere radii; None frames the whole sphere.
    Azimuth turns around world +Y (0 = on +Z, 90 = on +X); elevation lifts toward +Y.
    """
    width, height = size
    centre = np.asarray(centre, dtype=np.float64)
    if distance is None:
        dist = framing_distance(radius, fov_y, width / height)
    else:
        dist = distance * radius
    az, el = math.radians(azimuth), math.radians(elevation)
    direction = np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    eye = centre + dist * direction
    # Tight clip planes around the sphere keep the 24-bit visibility depth precise.
    far = dist + radius * 1.01
    near = max(dist - radius * 1.01, far * 1e-5)
    return Camera(width, height, fov_y, look_at(eye, centre), near, far)


# OpenEXR's own meaning of the header matrices (ImfStandardAttributes.h): its camera space is
# RenderMan's, left-handed with +z the viewing direction; its NDC has (0, 0) at the display
# window's upper-left corner and (1, 1) at the lower right, y down. These two matrices turn
# OpenGL's camera space and clip space into those; the file stores the results.
GL_TO_EXR_CAMERA = np.diag([1.0, 1.0, -1.0, 1.0])
GL_TO_EXR_NDC = np.array([
    [0.5, 0.0, 0.0, 0.5],   # x' = (x + 1) / 2 after the divide by w
    [0.0, -0.5, 0.0, 0.5],  # y' = (1 − y) / 2
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
])


def to_exr_matrices(world_to_camera: np.ndarray, world_to_ndc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Our OpenGL-convention matrices → OpenEXR's worldToCamera and worldToNDC (column-vector)."""
    return GL_TO_EXR_CAMERA @ world_to_camera, GL_TO_EXR_NDC @ world_to_ndc


def from_exr_matrices(world_to_camera: np.ndarray | None, world_to_ndc: np.ndarray | None):
    """OpenEXR's worldToCamera and worldToNDC (column-vector) → our OpenGL conventions."""
    camera = None if world_to_camera is None else np.linalg.inv(GL_TO_EXR_CAMERA) @ world_to_camera
    ndc = None if world_to_ndc is None else np.linalg.inv(GL_TO_EXR_NDC) @ world_to_ndc
    return camera, ndc


def unit_light(light) -> np.ndarray:
    """A finite non-zero direction, normalised (float64)."""
    vector = np.asarray(light, dtype=np.float64).reshape(3)
    length = float(np.linalg.norm(vector))
    if not np.isfinite(vector).all() or length == 0.0:
        raise UsageError(f"the light direction must be a finite non-zero vector, got "
                         f"{','.join(f'{c:g}' for c in vector)}")
    return vector / length
