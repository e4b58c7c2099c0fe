"""The camera: orbit framing, view and projection matrices (perspective or orthographic).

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


PROJECTIONS = ("perspective", "orthographic")


@dataclass(frozen=True)
class Camera:
    """A camera's image size, pose and projection.

    Perspective: `fov_y` (degrees, vertical) sets the lens. Orthographic: `ortho_height` (world
    units) is the height of the view, its width follows the aspect; `fov_y` is unused.
    `lens` (None: centred, from the above) holds the x and y rows of camera_to_ndc taken from
    another file's camera (camera_from), so a re-render lands on the same pixels; the z row
    always comes from our own `near` and `far` (tight around the mesh, for the depth buffer).
    """

    width: int
    height: int
    fov_y: float  # degrees
    world_to_camera: np.ndarray  # (4, 4) float64, rigid
    near: float
    far: float
    projection: str = "perspective"  # or "orthographic" (PROJECTIONS)
    ortho_height: float = 2.0  # world units, orthographic only
    lens: np.ndarray | None = None  # (2, 4): rows 0 and 1 of camera_to_ndc, or None

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def orthographic(self) -> bool:
        return self.projection == "orthographic"

    @property
    def camera_to_ndc(self) -> np.ndarray:
        """OpenGL's projection to clip space (NDC after the divide by w): glFrustum-style
        perspective, or glOrtho over ±ortho_height/2 · (aspect, 1), whose w row is (0, 0, 0, 1)."""
        n, fa = self.near, self.far
        if self.orthographic:
            half_y = self.ortho_height / 2.0
            half_x = half_y * self.aspect
            matrix = np.array([
                [1.0 / half_x, 0.0, 0.0, 0.0],
                [0.0, 1.0 / half_y, 0.0, 0.0],
                [0.0, 0.0, -2.0 / (fa - n), -(fa + n) / (fa - n)],
                [0.0, 0.0, 0.0, 1.0],
            ])
        else:
            f = 1.0 / math.tan(math.radians(self.fov_y) / 2.0)
            matrix = np.array([
                [f / self.aspect, 0.0, 0.0, 0.0],
                [0.0, f, 0.0, 0.0],
                [0.0, 0.0, (fa + n) / (n - fa), 2.0 * fa * n / (n - fa)],
                [0.0, 0.0, -1.0, 0.0],
            ])
        if self.lens is not None:
            matrix[:2] = self.lens
        return matrix

    @property
    def world_to_ndc(self) -> np.ndarray:
        return self.camera_to_ndc @ self.world_to_camera


def projection_of(world_to_camera, world_to_ndc) -> str | None:
    """"perspective" or "orthographic" from a pair of OpenGL-convention matrices, else None (a
    missing, singular or non-finite pair, or a projection that is neither).

    Orthographic: the w row of camera_to_ndc = world_to_ndc · world_to_camera⁻¹ is (0, 0, 0, c),
    w does not depend on z; perspective: (0, 0, c, 0). Relative tolerance 1e-5, for float32 files.
    """
    try:
        projection = np.asarray(world_to_ndc, dtype=np.float64) @ np.linalg.inv(
            np.asarray(world_to_camera, dtype=np.float64))
    except (np.linalg.LinAlgError, ValueError, TypeError):
        return None
    if projection.shape != (4, 4) or not np.isfinite(projection).all():
        return None
    w = projection[3]
    scale = float(np.abs(w).max())
    if scale == 0 or projection[0, 0] == 0 or projection[1, 1] == 0:
        return None
    w = w / scale
    if np.abs(w[:3]).max() < 1e-5:
        return "orthographic"
    if abs(w[0]) < 1e-5 and abs(w[1]) < 1e-5 and abs(w[3]) < 1e-5:
        return "perspective"
    return None


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """World-to-camera matrix of a camera at `eye` looking at `target`, `up` (world) pointing
    up in the image as far as it can."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    up = up / np.linalg.norm(up)
    if abs(np.dot(forward, up)) > 0.999:  # looking straight along up: any other up will do
        up = np.array([0.0, 0.0, -1.0]) if forward[1] < 0 else np.array([0.0, 0.0, 1.0])
        if abs(np.dot(forward, up)) > 0.999:  # and along world z as well
            up = np.array([0.0, 1.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    rotation = np.stack([right, true_up, -forward])  # rows: camera axes in world space
    view = np.eye(4)
    view[:3, :3] = rotation
    view[:3, 3] = -rotation @ eye
    return view


def framing_distance(radius: float, fov_y: float, aspect: float) -> float:
    """Distance at which a sphere of `radius` just fits the narrower field of view: its
    silhouette cone touches the frustum's nearer pair of planes, so the sphere's image
    touches the narrower sides of the image."""
    half_y = math.radians(fov_y) / 2.0
    half_x = math.atan(math.tan(half_y) * aspect)
    return radius / math.sin(min(half_x, half_y))


def framing_height(radius: float, aspect: float) -> float:
    """The orthographic view height (world units) whose image of a sphere of `radius` touches
    the narrower sides of the image: 2r on a landscape image, 2r / aspect on a portrait one."""
    return 2.0 * radius / min(1.0, aspect)


def orbit_direction(azimuth: float, elevation: float, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Unit vector from the orbit's centre toward the eye. Azimuth turns around `up`, elevation
    lifts toward it. Azimuth 0 is world +Z (−Y when up is ±Z, Blender's front), 90 is +X for
    up = +Y (and for up = +Z)."""
    axis = np.asarray(up, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    reference = np.array([0.0, 0.0, 1.0]) - axis[2] * axis
    if np.linalg.norm(reference) < 1e-3:  # up is ±Z
        reference = np.array([0.0, -math.copysign(1.0, axis[2]), 0.0])
    reference /= np.linalg.norm(reference)
    side = np.cross(axis, reference)
    az, el = math.radians(azimuth), math.radians(elevation)
    return (math.cos(el) * (math.cos(az) * reference + math.sin(az) * side) + math.sin(el) * axis)


def orbit_camera(centre, radius: float, size=DEFAULT_SIZE, azimuth=DEFAULT_AZIMUTH,
                 elevation=DEFAULT_ELEVATION, distance: float | None = None,
                 fov_y=DEFAULT_FOV, projection: str = "perspective", ortho_height: float | None = None,
                 target=None, up=(0.0, 1.0, 0.0)) -> Camera:
    """A camera orbiting `target` (None: the bounding sphere's centre), looking at it.

    distance is in bounding-sphere radii; None frames the whole sphere: the eye backs off
    until a sphere around `target` holding the bounding sphere (radius r + |target − centre|)
    touches the narrower side of the image. Orthographic: ortho_height None frames the same
    way; the eye then sits where the perspective framing would put it (depth stays positive).
    Azimuth and elevation: orbit_direction.
    """
    if projection not in PROJECTIONS:
        raise UsageError(f"unknown projection '{projection}' (choose one of {', '.join(PROJECTIONS)})")
    width, height = size
    centre = np.asarray(centre, dtype=np.float64)
    target = centre if target is None else np.asarray(target, dtype=np.float64)
    reach = radius + float(np.linalg.norm(target - centre))  # a sphere around target holding the mesh
    if distance is None:
        dist = framing_distance(reach, fov_y, width / height)
    else:
        dist = distance * radius
    eye = target + dist * orbit_direction(azimuth, elevation, up)
    view = look_at(eye, target, up)
    # Tight clip planes around the sphere keep the 24-bit visibility depth precise.
    near, far = clip_planes(view, centre, radius, projection)
    if ortho_height is None:
        ortho_height = framing_height(reach, width / height)
    return Camera(width, height, fov_y, view, near, far, projection, float(ortho_height))


def clip_planes(world_to_camera: np.ndarray, centre, radius: float, projection: str) -> tuple[float, float]:
    """Near and far planes just around the bounding sphere (centre, radius) as this camera sees it.
    A perspective near plane stays in front of the eye (at least far · 1e-5); an orthographic
    one may lie behind it, since every ray is parallel."""
    depth = -float((world_to_camera @ np.append(np.asarray(centre, dtype=np.float64), 1.0))[2])
    far = depth + radius * 1.01
    near = depth - radius * 1.01
    if projection == "orthographic":
        return near, far
    if far <= 0:  # the mesh is wholly behind the eye: nothing to see, any valid planes will do
        return 1e-3, 1.0
    return max(near, far * 1e-5), far


def camera_problem(world_to_camera: np.ndarray, world_to_ndc: np.ndarray) -> str | None:
    """Why a pair of OpenGL-convention matrices is not a camera camera_from can use, or None:
    world_to_camera must be rigid (a rotation and a translation, to 1e-3: float32 files) and the
    projection perspective or orthographic (projection_of)."""
    world_to_camera = np.asarray(world_to_camera, dtype=np.float64)
    rotation = world_to_camera[:3, :3]
    if not np.isfinite(world_to_camera).all() or np.abs(rotation @ rotation.T - np.eye(3)).max() > 1e-3 \
            or abs(np.linalg.det(rotation) - 1) > 1e-3 or np.abs(world_to_camera[3] - [0, 0, 0, 1]).max() > 1e-6:
        return "are not a rigid camera (worldToCamera must be a rotation and a translation)"
    if projection_of(world_to_camera, world_to_ndc) is None:
        return "are not a perspective or orthographic camera"
    return None


def camera_from(world_to_camera: np.ndarray, world_to_ndc: np.ndarray, size, centre, radius: float) -> Camera:
    """The camera of another file's (OpenGL-convention) matrices, for re-rendering a mesh onto
    the same pixels: its pose and the x and y rows of its projection, with our own near and far
    around the mesh's bounding sphere (centre, radius). UsageError when the matrices are not a
    rigid camera with a perspective or orthographic projection."""
    world_to_camera = np.asarray(world_to_camera, dtype=np.float64)
    world_to_ndc = np.asarray(world_to_ndc, dtype=np.float64)
    problem = camera_problem(world_to_camera, world_to_ndc)
    if problem is not None:
        raise UsageError(f"the camera's worldToCamera/worldToNDC {problem}")
    kind = projection_of(world_to_camera, world_to_ndc)
    projection = world_to_ndc @ np.linalg.inv(world_to_camera)
    projection = projection / (projection[3, 3] if kind == "orthographic" else -projection[3, 2])
    width, height = size
    near, far = clip_planes(world_to_camera, centre, radius, kind)
    fov_y = math.degrees(2.0 * math.atan(1.0 / abs(projection[1, 1])))
    return Camera(int(width), int(height), fov_y, world_to_camera, near, far, kind,
                  2.0 / abs(projection[1, 1]), projection[:2].copy())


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


def screen_box(points, camera: Camera) -> tuple[int, int, int, int] | None:
    """The window rectangle (x, y, width, height) that holds every fragment of triangles with
    corners among `points` ((V, 3) float32, or `ChunkedPoints`: the same box, sooner), as the
    geometry passes draw them (y flipped): the bounding box of the projected points, a pixel
    wider each side for rounding; None (the whole image) when a point is at or behind the eye
    plane (w ≤ 0), where the projection of a triangle is no longer inside that of its corners.
    Width or height 0: nothing is on screen."""
    width, height = camera.width, camera.height
    if len(points) == 0:
        return 0, 0, 0, 0
    m = (GL_FLIP_Y @ camera.camera_to_ndc @ camera.world_to_camera)[[0, 1, 3]].astype(np.float32)
    extents = points.extents(m) if isinstance(points, ChunkedPoints) else _ndc_extents(points, m)
    if extents is None:
        return None
    x_min, x_max, y_min, y_max = extents  # NDC; window = (ndc · ½ + ½) · size
    # (each end inside [0, size]: a mesh wholly past the right or top edge gets an empty box
    # at that edge, not one beyond the image)
    left = min(max(math.floor((x_min * 0.5 + 0.5) * width) - 1, 0), width)
    right = min(math.ceil((x_max * 0.5 + 0.5) * width) + 1, width)
    bottom = min(max(math.floor((y_min * 0.5 + 0.5) * height) - 1, 0), height)
    top = min(math.ceil((y_max * 0.5 + 0.5) * height) + 1, height)
    return left, bottom, max(right - left, 0), max(top - bottom, 0)


def _projected(points: np.ndarray, m: np.ndarray):
    """(x, y) in NDC of `points` under the rows (x, y, w) of a clip matrix; None where a point
    is not finite or at or behind the eye plane."""
    # float32, on the vertex buffer's own copy; its rounding is far inside the box's pixel of
    # margin. (einsum's own loop: a matrix product would wake OpenBLAS's threads, which then
    # spin and take the cores from llvmpipe's next pass)
    clip = np.einsum("vi,ji->vj", points, m[:, :3]) + m[:, 3]
    w = clip[:, 2]
    if not np.isfinite(clip).all() or w.min() <= 1e-9:
        return None
    return clip[:, 0] / w, clip[:, 1] / w


def _ndc_extents(points: np.ndarray, m: np.ndarray):
    projected = _projected(points, m)
    if projected is None:
        return None
    x, y = projected
    return float(x.min()), float(x.max()), float(y.min()), float(y.max())


# Up to this many vertices `box_points` keeps them as they are: screen_box then costs about 2
# ms a frame (hand-timed; 19 ms at 500k vertices, 2–3 as ChunkedPoints).
EXACT_BOX_POINTS = 65536
RUN = 64  # points a ChunkedPoints run holds


@dataclass(frozen=True)
class ChunkedPoints:
    """A large mesh's points in runs of RUN consecutive ones, with the 8 corners of each run's
    axis-aligned box, for an exact screen box at a fraction of the work: every point of a run
    projects inside its corners' projections (while they are in front of the eye), so the
    run holding, say, the leftmost point has its corners' least x at most U, the least of all
    runs' corners' greatest x (that point's x is at most U, and at least its corners' least).
    Only the runs that pass such a test for one of the four sides are projected point by point
    (a few hundred of 8,000 for a 500k-vertex sphere). A vertex order coherent in space, as
    a large mesh's usually is, keeps them few; a shuffled one makes more, never a wrong box."""

    runs: np.ndarray  # (K, RUN, 3) float32, the last run padded with its last point
    corners: np.ndarray  # (8K, 3) float32: run k's are rows 8k … 8k + 7

    def __len__(self) -> int:
        return len(self.runs)

    @staticmethod
    def of(points: np.ndarray) -> "ChunkedPoints":
        points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        padded = np.concatenate([points, np.repeat(points[-1:], -len(points) % RUN, axis=0)])
        runs = np.ascontiguousarray(padded.reshape(-1, RUN, 3))
        low, high = runs.min(axis=1), runs.max(axis=1)
        corners = [np.where(np.array([(k >> axis) & 1 for axis in range(3)], bool), high, low) for k in range(8)]
        return ChunkedPoints(runs, np.ascontiguousarray(np.stack(corners, axis=1).reshape(-1, 3)))

    def extents(self, m: np.ndarray):
        """(x_min, x_max, y_min, y_max) in NDC of every point, exactly; None where a point is
        not finite or at or behind the eye plane. (A corner there, with the points in front,
        costs the projection of every point.)"""
        projected = _projected(self.corners, m)
        if projected is None:
            return _ndc_extents(self.runs.reshape(-1, 3), m)
        x, y = (c.reshape(-1, 8) for c in projected)
        x_low, x_high, y_low, y_high = x.min(axis=1), x.max(axis=1), y.min(axis=1), y.max(axis=1)
        candidates = ((x_low <= x_high.min()) | (x_high >= x_low.max())
                      | (y_low <= y_high.min()) | (y_high >= y_low.max()))
        return _ndc_extents(self.runs[candidates].reshape(-1, 3), m)


def box_points(points: np.ndarray):
    """What `screen_box` takes for these points: the points themselves, float32, or for a
    large mesh its `ChunkedPoints`."""
    points = np.ascontiguousarray(np.asarray(points, dtype=np.float32).reshape(-1, 3))
    return points if len(points) <= EXACT_BOX_POINTS else ChunkedPoints.of(points)
