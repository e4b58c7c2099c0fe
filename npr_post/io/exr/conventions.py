"""Conventions: turning named channels into npr_post's G-buffer (SPEC §2).

Depth planar/Euclidean/NDC/inverse, normals camera/world/packed, the file's
matrices and light: from npr_post's own attributes when present, else from the
layout and a heuristic that says what it assumed; each can be overridden.
"""

from __future__ import annotations

import numpy as np

from npr_post.core.camera import from_exr_matrices
from npr_post.core.errors import InputError
from npr_post.core.gbuffer import BACKGROUND_DEPTH, LAYOUT, PLANES, ROLES, GBuffer, packed_gbuffer
from npr_post.io.exr.decode import Layout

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
        height, width = next(iter(planes.values())).shape
        packed = {name: np.empty((height, width, 4), dtype=np.float32) for name in PLANES}
        for name, (target, swizzle) in LAYOUT.items():
            first = "xyzw".index(swizzle[0])
            for offset, channel in enumerate(layout.roles[name]):
                packed[target][..., first + offset] = planes[channel.qualified]
        silhouette, beauty, albedo = role("silhouette"), role("beauty"), role("albedo")
        if any(part.data_window != part.display_window for part in layout.parts):
            # Pixels of the display window outside the data are background (SPEC §2: never NaN).
            for name, (target, swizzle) in LAYOUT.items():
                first, count = "xyzw".index(swizzle[0]), len(swizzle)
                view = packed[target][..., first:first + count]
                view[np.isnan(view)] = ROLES[name][1]
            silhouette, beauty, albedo = (None if a is None else np.nan_to_num(a, nan=0.0)
                                          for a in (silhouette, beauty, albedo))
        return packed_gbuffer(packed, silhouette=silhouette, beauty=beauty, albedo=albedo,
                              albedo_source=str(header.get("npr_post/albedoSource", "default")),
                              world_to_camera=world_to_camera if world_to_camera is not None else np.eye(4),
                              world_to_ndc=world_to_ndc if world_to_ndc is not None else np.zeros((4, 4)),
                              light=light, uv_source=str(header.get("npr_post/uvSource", "mesh")),
                              attributes=attributes)

    height, width = next(iter(planes.values())).shape
    depth = role("depth")
    coverage = role("coverage")
    if coverage is not None:
        coverage = (np.nan_to_num(coverage, nan=0.0) > 0.5).astype(np.float32)
        notes.append("coverage from alpha (> 0.5)")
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
