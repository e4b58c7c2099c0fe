"""Conventions: turning named channels into npr_post's G-buffer (SPEC §2).

Depth planar/Euclidean/NDC/inverse, normals camera/world/packed (or reconstructed
from the depth when a file has none), fractional alpha kept as coverage, the file's
matrices and light: from npr_post's own attributes when present, else from the
layout and a heuristic that says what it assumed; each can be overridden.
"""

from __future__ import annotations

import cv2
import numpy as np

from npr_post.core.camera import from_exr_matrices
from npr_post.core.errors import InputError
from npr_post.core.gbuffer import BACKGROUND_DEPTH, LAYOUT, PLANES, ROLES, GBuffer, packed_gbuffer
from npr_post.io.exr.decode import DisplayChannels, Layout

DEPTH_CONVENTIONS = ("planar", "euclidean", "ndc", "inverse")


NORMAL_SPACES = ("camera", "world")


def gbuffer_from(layout: Layout, planes: dict[str, np.ndarray], depth_convention: str | None = None,
                 normal_space: str | None = None, assumptions: list[str] | None = None) -> GBuffer:
    """The GBuffer of a checked layout from its decoded channels (read_pixels)."""
    header = layout.parts[min(c.part for chans in layout.roles.values() for c in chans)].header
    notes = list(layout.assumptions)  # a copy: decoding the same layout twice says each thing once

    def role(name):
        chans = layout.roles.get(name)
        if not chans:
            return None
        arrays = [planes[c.qualified] for c in chans]
        return arrays[0] if len(arrays) == 1 else np.stack(arrays, axis=-1)

    world_to_camera, world_to_ndc = _matrices(header, notes, layout)
    attributes = {k: v for k, v in header.items() if str(k).startswith("npr_post/")}
    light = _numbers(header.get("npr_post/light", (1.0, 1.0, 1.0)), (3,), "npr_post/light", layout)
    if not np.isfinite(light).all() or not light.any():
        raise InputError(f"'{layout.path}': npr_post/light is {light.tolist()}, not a finite non-zero direction")
    light = light / float(np.linalg.norm(light))
    required = [r for r in ("coverage", "depth", "normal", "ndotl", "uv", "pref", "id")]
    if (header.get("npr_post/depth") == "planar" and header.get("npr_post/normalSpace") == "camera"
            and all(r in layout.roles for r in required) and depth_convention in (None, "planar")
            and normal_space in (None, "camera")):
        # npr_post's own file: the arrays as stored, bit for bit, copied once, straight into
        # the planes the GPU packs them in (an upload then copies nothing more).
        if assumptions is not None:
            assumptions.extend(notes)
        windowed = any(part.data_window != part.display_window for part in layout.parts)
        if windowed:
            # Pixels of the display window outside the data are background (SPEC §2: never NaN).
            packed = _packed_windows(layout, planes)
            extra = _role_with_background(layout, planes)
        else:
            # cv2.merge interleaves the four channels of a plane in one SIMD pass: 6–9 ms for
            # the three 1080p planes, where writing each channel into every fourth float took 23.
            packed = {name: cv2.merge([np.ascontiguousarray(planes[channel.qualified]) for _, channel in components])
                      for name, components in _plane_components(layout).items()}
            extra = role
        silhouette, beauty, albedo = extra("silhouette"), extra("beauty"), extra("albedo")
        proximity = _proximity(extra("silhouette_proximity"))
        others = {"silhouette": silhouette, "beauty": beauty, "albedo": albedo, "silhouette_proximity": proximity}
        return packed_gbuffer(packed, silhouette=silhouette, beauty=beauty, albedo=albedo,
                              silhouette_proximity=proximity,
                              foreground=(_foreground(layout), others) if windowed else None,
                              albedo_source=str(header.get("npr_post/albedoSource", "default")),
                              world_to_camera=world_to_camera if world_to_camera is not None else np.eye(4),
                              world_to_ndc=world_to_ndc if world_to_ndc is not None else np.zeros((4, 4)),
                              light=light, uv_source=str(header.get("npr_post/uvSource", "mesh")),
                              attributes=attributes)

    height, width = next(iter(planes.values())).shape
    depth = role("depth")
    coverage = role("coverage")
    if coverage is not None:
        # Fractional alpha (anti-aliased edges, motion blur, transparency) is kept: the pixel is
        # on the surface where alpha > 0, and the alpha becomes the colour outputs' alpha.
        coverage = np.clip(np.nan_to_num(coverage, nan=0.0, posinf=1.0, neginf=0.0), 0, 1).astype(np.float32)
        fractional = bool(((coverage > 0) & (coverage < 1)).any())
        notes.append("coverage from alpha: surface where alpha > 0"
                     + (", fractional alpha kept as the colour outputs' alpha (depth, normals and ids read "
                        "as stored there)" if fractional else ""))
    elif depth is not None:
        coverage = (np.isfinite(depth) & (depth > 0) & (depth < 1e9)).astype(np.float32)
        notes.append("coverage from depth: background where Z is 0, at least 1e9, Inf or NaN")
    else:
        normal = np.nan_to_num(role("normal"), nan=0.0)
        coverage = (np.abs(normal).sum(-1) > 0).astype(np.float32)
        notes.append("coverage from normals: background where N is 0")
    covered = coverage > 0

    if depth is not None:
        depth = _depth(depth, covered, depth_convention, world_to_camera, world_to_ndc, notes)
    else:
        depth = np.where(covered, np.float32(1.0), np.float32(BACKGROUND_DEPTH)).astype(np.float32)
        notes.append("no depth: a constant 1 on the surface (depth lines will not fire)")
    normal = role("normal")
    if normal is not None:
        normal = _normals(normal, covered, header, normal_space, world_to_camera, layout, notes)
    elif "depth" in layout.roles:
        half = layout.roles["depth"][0].type == "HALF"
        normal = normals_from_depth(depth, covered, world_to_camera, world_to_ndc, notes, solid=coverage >= 0.999,
                                    half=half)
    else:
        normal = np.zeros((height, width, 3), np.float32)
        normal[..., 2] = covered
        notes.append("no normals: facing the camera everywhere (flat shading)")
    ndotl = role("ndotl")
    if ndotl is None:
        ndotl = (normal.astype(np.float64) @ light).astype(np.float32)
        notes.append("N·L computed from the normals and the light (1,1,1 unless --light)")

    def surface(array, components):
        """Finite on the surface, 0 off it (SPEC §2's background)."""
        if array is None:
            return np.zeros((height, width) + ((components,) if components > 1 else ()), np.float32)
        mask = covered if array.ndim == 2 else covered[..., None]
        return np.where(mask & np.isfinite(array), array, 0).astype(np.float32)

    pref = role("pref")
    if pref is not None and layout.roles["pref"][0].qualified.startswith("P."):
        notes.append("Pref from P (world position): strokes stick to the surface only while it does not move")
    silhouette = role("silhouette")
    beauty = role("beauty")
    albedo = role("albedo")
    if albedo is not None and "albedo" in layout.roles and layout.roles["albedo"][0].qualified != "albedo.R":
        notes.append("albedo from " + "+".join(c.qualified for c in layout.roles["albedo"]))
    if beauty is not None:
        notes.append("beauty from " + "+".join(c.qualified for c in layout.roles["beauty"]) + " (premultiplied, as EXR stores it)")
    if assumptions is not None:
        assumptions.extend(notes)
    return GBuffer(
        coverage=coverage, depth=depth, normal=normal, ndotl=surface(ndotl, 1), uv=surface(role("uv"), 2),
        pref=surface(pref, 3), id=surface(role("id"), 1),
        world_to_camera=world_to_camera if world_to_camera is not None else np.eye(4),
        world_to_ndc=world_to_ndc if world_to_ndc is not None else np.zeros((4, 4)),
        light=light, uv_source="mesh" if role("uv") is not None else "none",
        silhouette=None if silhouette is None else np.nan_to_num(silhouette, nan=0.0).astype(np.float32),
        beauty=None if beauty is None else np.nan_to_num(beauty, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32),
        albedo=None if albedo is None else surface(albedo, 3),
        attributes=attributes,
    )


def _plane_components(layout: Layout) -> dict[str, list]:
    """{plane: its four (role, channel), in component order} of a file of ours (LAYOUT)."""
    components: dict[str, list] = {name: [None] * 4 for name in PLANES}
    for role, (target, swizzle) in LAYOUT.items():
        first = "xyzw".index(swizzle[0])
        for offset, channel in enumerate(layout.roles[role]):
            components[target][first + offset] = (role, channel)
    return components


def _packed_windows(layout: Layout, planes: DisplayChannels) -> dict[str, np.ndarray]:
    """The LAYOUT planes of a windowed file of ours: each filled with its roles' backgrounds,
    then its channels' data windows merged in, NaN there made background too. Placing every
    channel in the image first, filling around it and merging whole images took 29 ms where
    this takes 13 (spot's 1080p frame cropped to a third, with the silhouette roles)."""
    display = planes.display
    shape = (display[3] - display[1] + 1, display[2] - display[0] + 1, 4)
    packed = {}
    for plane, components in _plane_components(layout).items():
        background = np.float32([ROLES[role][1] for role, _ in components])
        windows = [planes.window(channel.qualified) for _, channel in components]
        out = np.empty(shape, np.float32)
        out[0] = background
        out[1:] = out[0]  # (row by row: broadcasting the 4-vector over the image took 4× longer)
        places = {None if inside is None else tuple((s.start, s.stop) for s in inside) for _, inside in windows}
        if len(places) == 1:  # one part, or parts with one window: merged in one pass
            inside = windows[0][1]
            if inside is not None:
                out[inside] = _nan_as(cv2.merge([pixels for pixels, _ in windows]), background)
        else:
            for component, (pixels, inside) in enumerate(windows):
                if inside is not None:
                    out[inside + (component,)] = _nan_as(pixels, background[component])
        packed[plane] = out
    return packed


def _foreground(layout: Layout) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1), display-window indices, inclusive: the union of the role channels'
    data windows, outside which a windowed file of ours is background (GBuffer.foreground)."""
    display = layout.parts[0].display_window
    windows = [layout.parts[c.part].data_window for chans in layout.roles.values() for c in chans]
    x0, y0 = max(min(w[0] for w in windows), display[0]), max(min(w[1] for w in windows), display[1])
    x1, y1 = min(max(w[2] for w in windows), display[2]), min(max(w[3] for w in windows), display[3])
    return x0 - display[0], y0 - display[1], x1 - display[0], y1 - display[1]


def _role_with_background(layout: Layout, planes: DisplayChannels):
    """role(name) for a windowed file of ours: the role's background outside each channel's data
    window and for NaN inside it; ±Inf made finite there, as np.nan_to_num does (these roles
    lie outside the packed planes: silhouette, its proximity, albedo, beauty)."""
    display = planes.display
    shape = (display[3] - display[1] + 1, display[2] - display[0] + 1)

    def role(name):
        chans = layout.roles.get(name)
        if not chans:
            return None
        background = ROLES[name][1]
        arrays = []
        for channel in chans:
            pixels, inside = planes.window(channel.qualified)
            out = np.full(shape, background, np.float32)
            if inside is not None:
                out[inside] = np.nan_to_num(pixels, nan=background)
            arrays.append(out)
        return arrays[0] if len(arrays) == 1 else np.stack(arrays, axis=-1)

    return role


def _nan_as(pixels: np.ndarray, background) -> np.ndarray:
    """`pixels` with NaN replaced by `background` (a value, or one a component): a copy only if any."""
    nan = np.isnan(pixels)
    if not nan.any():
        return pixels
    pixels = pixels.copy()
    pixels[nan] = np.broadcast_to(np.asarray(background, np.float32), pixels.shape)[nan]
    return pixels


def _numbers(value, shape, name: str, layout) -> np.ndarray:
    """A header attribute as float64 numbers of `shape` (None: any), else InputError: a string
    or a vector of the wrong length is damage, not something to guess around."""
    try:
        array = np.asarray(value, dtype=np.float64)
        if shape is not None:
            array = array.reshape(shape)
    except (TypeError, ValueError):
        where = f"'{layout.path}': " if layout is not None else ""
        raise InputError(f"{where}header attribute {name} is {str(value)[:60]!r}, not "
                         f"{'numbers' if shape is None else f'{shape[0]} numbers'}") from None
    return array


def _matrices(header: dict, notes: list[str], layout=None):
    """The header's worldToCamera and worldToNDC in our OpenGL conventions, or None each.

    Imath's row-vector M44f is transposed into column-vector form, then OpenEXR's meaning
    (camera.from_exr_matrices) is turned into ours. A matrix that is not a finite, invertible
    4x4 (worldToCamera: with a rotation part) is dropped, and that is said.
    """
    found = []
    for name in ("worldToCamera", "worldToNDC"):
        value = header.get(name)
        array = None if value is None else _numbers(value, None, name, layout)
        if array is not None and (array.shape != (4, 4) or not np.isfinite(array).all()):
            notes.append(f"ignored {name}: not a finite 4x4 matrix")
            array = None
        found.append(None if array is None else array.T)
    world_to_camera, world_to_ndc = found
    if world_to_camera is not None:
        singular = abs(np.linalg.det(world_to_camera[:3, :3])) < 1e-12 or abs(np.linalg.det(world_to_camera)) < 1e-12
        if singular:
            notes.append("ignored worldToCamera: not invertible")
            world_to_camera = world_to_ndc = None
    if world_to_camera is None and world_to_ndc is not None:
        notes.append("ignored worldToNDC: it is only usable with worldToCamera")
        world_to_ndc = None
    return from_exr_matrices(world_to_camera, world_to_ndc)


def _depth(depth, covered, convention, world_to_camera, world_to_ndc, notes):
    if convention is None:
        convention = "planar"
        notes.append("planar depth (override with --depth-convention)")
    z = np.nan_to_num(depth.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    if convention == "inverse":
        z = np.where(z > 0, 1.0 / np.maximum(z, 1e-30), 0)
    elif convention in ("euclidean", "ndc"):
        if world_to_ndc is None or world_to_camera is None:
            raise InputError(f"{convention} depth needs the worldToCamera and worldToNDC matrices to convert")
        projection = world_to_ndc @ np.linalg.inv(world_to_camera)
        height, width = z.shape
        if convention == "ndc":
            # window depth d → z_ndc = 2d − 1; GL's perspective gives −z = P23 / (z_ndc + P22)
            denominator = 2 * z - 1 + projection[2, 2]
            z = projection[2, 3] / np.where(np.abs(denominator) > 1e-12, denominator, 1e-12)
        else:
            cols, rows = np.meshgrid((np.arange(width) + 0.5) / width, (np.arange(height) + 0.5) / height)
            rx = (cols * 2 - 1 + projection[0, 2]) / projection[0, 0]
            ry = (1 - rows * 2 + projection[1, 2]) / projection[1, 1]
            z = z / np.sqrt(rx * rx + ry * ry + 1)  # distance along the pixel's ray → planar depth
        notes.append(f"{convention} depth converted to planar")
    return np.where(covered & (z > 0), z, BACKGROUND_DEPTH).astype(np.float32)


def _normals(normal, covered, header, space, world_to_camera, layout, notes):
    n = np.nan_to_num(normal.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    on = n[covered]
    if on.size and on.min() >= 0 and np.abs(np.linalg.norm(2 * on - 1, axis=-1) - 1).mean() < 0.1:
        n = 2 * n - 1
        notes.append("packed [0, 1] normals unpacked (2n − 1)")
        on = n[covered]
    if space is None:
        if header.get("npr_post/normalSpace") in NORMAL_SPACES:
            space = header["npr_post/normalSpace"]
        elif any(".Normal." in c.qualified for c in layout.roles["normal"]):
            space = "world"
            notes.append("Blender normals are world space")
        else:
            facing = float((on[:, 2] > 0).mean()) if on.size else 1.0
            space = "camera" if facing > 0.6 else "world"
            notes.append(f"{space}-space normals ({facing:.0%} of them face +Z; override with --normal-space)")
    if space == "world":
        if world_to_camera is not None:
            n = n @ world_to_camera[:3, :3].T
            notes.append("world-space normals turned into camera space with worldToCamera")
        else:
            notes.append("world-space normals and no worldToCamera: the light is taken in the file's space")
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(length > 1e-12, n / np.maximum(length, 1e-12), 0)
    return np.where(covered[..., None], n, 0).astype(np.float32)



def _projection(world_to_camera, world_to_ndc):
    """The camera-to-NDC matrix, or None when there is no usable one."""
    if world_to_camera is None or world_to_ndc is None:
        return None
    try:
        projection = world_to_ndc @ np.linalg.inv(world_to_camera)
    except (np.linalg.LinAlgError, TypeError, ValueError):
        return None
    if not np.isfinite(projection).all() or projection[0, 0] == 0 or projection[1, 1] == 0:
        return None
    return projection


def camera_positions(depth, covered, world_to_camera, world_to_ndc):
    """((H, W, 3) float64 camera-space positions of the planar `depth`, the camera kind).

    With a perspective camera each pixel's ray is core.gbuffer.Frame's: through NDC (x, y),
    ((x + P02)/P00, (y + P12)/P11, −1), the point at depth Z being Z times it (pixel centres at
    x = 2 (col + ½)/W − 1, y = 1 − 2 (row + ½)/H). An orthographic camera places x, y by its
    matrix; without a camera, an orthographic view whose width is twice the median depth.
    """
    height, width = depth.shape
    z = np.where(covered, depth.astype(np.float64), 0.0)
    x_ndc, y_ndc = np.meshgrid((np.arange(width) + 0.5) / width * 2 - 1, 1 - (np.arange(height) + 0.5) / height * 2)
    projection = _projection(world_to_camera, world_to_ndc)
    if projection is not None and abs(projection[3, 2]) > 1e-12:
        rx = (x_ndc + projection[0, 2]) / projection[0, 0]
        ry = (y_ndc + projection[1, 2]) / projection[1, 1]
        return np.stack([rx * z, ry * z, -z], axis=-1), "perspective"
    if projection is not None:
        x = (x_ndc - projection[0, 3]) / projection[0, 0]
        y = (y_ndc - projection[1, 3]) / projection[1, 1]
        return np.stack([x, y, -z], axis=-1), "orthographic"
    on = z[covered]
    half_width = float(np.median(on)) if on.size else 1.0
    scale = half_width if half_width > 0 else 1.0
    x, y = x_ndc * scale, y_ndc * scale * height / width
    return np.stack([x, y, -z], axis=-1), "none"


def _smooth_half_depth(depth, valid, radius=2):
    """HALF depth steps by 2^-10 of its magnitude: differenced as it is, the steps turn into
    normal noise. A (2r+1)² mean over the neighbours within 8 steps of each pixel's depth
    (an edge-preserving filter: depth jumps larger than that are not blurred)."""
    z = np.where(valid, depth.astype(np.float64), np.nan)
    step = np.exp2(np.floor(np.log2(np.maximum(np.nan_to_num(z, nan=1.0), 6e-5))) - 10)
    total = np.zeros_like(z)
    weight = np.zeros_like(z)
    padded = np.pad(z, radius, constant_values=np.nan)
    height, width = z.shape
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            neighbour = padded[dy:dy + height, dx:dx + width]
            with np.errstate(invalid="ignore"):
                near = np.abs(neighbour - z) <= 8 * step
            total += np.where(near, neighbour, 0)
            weight += near
    return np.where(valid & (weight > 0), total / np.maximum(weight, 1), depth)


def normals_from_depth(depth, covered, world_to_camera, world_to_ndc, notes, solid=None, half=False):
    """Camera-space normals reconstructed from planar depth.

    The camera-space position per pixel (camera_positions), then the cross product of its
    screen-space differences: per pixel, the one-sided difference (right or left, down or up)
    whose neighbour's depth is closer to the pixel's own, so that silhouettes do not smear the
    background or another surface into the normal; then turned to face the camera. Only `solid`
    pixels with a depth (alpha ≥ 0.5: a fractional pixel's depth is a mixture) are differenced;
    the other covered pixels take the normal of the nearest one that was.
    """
    valid = covered & (depth < 1e9) & (True if solid is None else solid)
    if half:
        depth = _smooth_half_depth(depth, valid)
        notes.append("HALF depth smoothed within 8 of its steps (5x5) before reconstructing normals")
    p, camera = camera_positions(depth, valid, world_to_camera, world_to_ndc)
    z = np.where(valid, depth.astype(np.float64), np.inf)

    def one_sided(axis):
        ahead = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
        behind = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(None, -1))
        difference = np.zeros_like(p)
        difference[behind] = p[ahead] - p[behind]  # at i: p[i+1] − p[i]
        gap = np.full(z.shape, np.inf)
        with np.errstate(invalid="ignore"):
            gap[behind] = np.abs(z[ahead] - z[behind])
        gap = np.nan_to_num(gap, nan=np.inf)
        forward, forward_gap = difference, gap
        backward, backward_gap = np.zeros_like(p), np.full(z.shape, np.inf)
        backward[ahead], backward_gap[ahead] = difference[behind], gap[behind]  # at i: p[i] − p[i−1]
        return np.where((forward_gap <= backward_gap)[..., None], forward, backward), \
            np.isfinite(np.minimum(forward_gap, backward_gap))

    dx, has_x = one_sided(1)  # toward the right
    dy, has_y = one_sided(0)  # down the image
    n = np.cross(dy, dx)  # down × right faces the camera for a plane facing it
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    good = (length[..., 0] > 1e-300) & has_x & has_y
    n = np.where(good[..., None], n / np.where(length > 1e-300, length, 1.0), (0.0, 0.0, 1.0))
    toward_camera = -p if camera == "perspective" else np.array([0.0, 0.0, 1.0])
    n = np.where(((n * toward_camera).sum(-1) < 0)[..., None], -n, n)
    fill = covered & ~valid
    if fill.any() and valid.any():
        from scipy.ndimage import distance_transform_edt

        rows, cols = distance_transform_edt(~valid, return_distances=False, return_indices=True)
        n = np.where(fill[..., None], n[rows, cols], n)
        notes.append("normals of pixels with fractional alpha (< 1) or no depth: those of the nearest "
                     "pixel with both")
    elif fill.any():
        n = np.where(fill[..., None], (0.0, 0.0, 1.0), n)
    notes.append("normals reconstructed from depth (one-sided differences on the nearer side), "
                 + {"perspective": "with the camera's pixel rays (worldToCamera, worldToNDC)",
                    "orthographic": "with the file's orthographic camera (worldToNDC)",
                    "none": "orthographic: no camera (worldToNDC), the image taken as twice the median "
                            "depth wide"}[camera]
                 + "; camera space, facing the camera")
    return np.where(covered[..., None], n, 0).astype(np.float32)


def _proximity(proximity: np.ndarray | None) -> np.ndarray | None:
    """The silhouette proximity as stored, kept in [0, 1] (a hand-edited file cannot make the
    re-drawn silhouette cover more than a pixel)."""
    if proximity is None:
        return None
    kept = np.nan_to_num(np.asarray(proximity, np.float32), nan=0.0)  # (a copy: ±Inf → ±max, clipped next)
    return np.clip(kept, 0.0, 1.0, out=kept)
