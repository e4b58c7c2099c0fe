"""Analytic geometry for the tests: rays from a G-buffer file's own matrices."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np


def pixel_rays(world_to_camera: np.ndarray, world_to_ndc: np.ndarray, width: int, height: int):
    """World-space origin (3,) and unit directions (H, W, 3) through every pixel centre.

    Row 0 is the top of the image: NDC y = 1 − 2 (row + ½) / H.
    """
    cols, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    ndc = np.stack([cols / width * 2 - 1, 1 - rows / height * 2, np.ones_like(cols), np.ones_like(cols)], -1)
    far = ndc @ np.linalg.inv(world_to_ndc).T
    far = far[..., :3] / far[..., 3:]
    origin = np.linalg.inv(world_to_camera)[:3, 3]
    direction = far - origin
    return origin, direction / np.linalg.norm(direction, axis=-1, keepdims=True)


def grow(mask: np.ndarray, pixels: int = 1) -> np.ndarray:
    """Dilate a boolean mask by a square of half-width `pixels` (clamped borders)."""
    out = mask.copy()
    for _ in range(pixels):
        padded = np.pad(out, 1, mode="edge")
        out = np.zeros_like(out)
        for dy in (0, 1, 2):
            for dx in (0, 1, 2):
                out |= padded[dy:dy + mask.shape[0], dx:dx + mask.shape[1]]
    return out


def sphere_mesh(centre, radius, subdivisions=5):
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(sphere.vertices) + np.asarray(centre), np.asarray(sphere.faces)


def write_obj(path, vertices, faces, normals=None) -> None:
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in np.asarray(vertices, dtype=float)]
    if normals is not None:
        lines += [f"vn {x:.17g} {y:.17g} {z:.17g}" for x, y, z in np.asarray(normals, dtype=float)]
    for face in np.asarray(faces) + 1:
        lines.append("f " + " ".join(f"{i}//{i}" if normals is not None else str(i) for i in face))
    path.write_text("\n".join(lines) + "\n")


def frustum(left, right, bottom, top, near, far):
    """glFrustum: a perspective projection whose axis need not pass through the image centre."""
    return np.array([
        [2 * near / (right - left), 0, (right + left) / (right - left), 0],
        [0, 2 * near / (top - bottom), (top + bottom) / (top - bottom), 0],
        [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)],
        [0, 0, -1, 0],
    ])


def instanced_gltf(path, geometry, count: int, columns: int, name: str, spacing: float = 1.0) -> None:
    """Write a glTF scene of `count` instances of one trimesh geometry on a grid `columns`
    wide, `spacing` apart, each its own node."""
    import trimesh

    scene = trimesh.Scene()
    for index in range(count):
        transform = np.eye(4)
        transform[:3, 3] = [index % columns * spacing, index // columns * spacing, 0]
        scene.add_geometry(geometry, node_name=f"{name}{index}", geom_name=name, transform=transform)
    scene.export(str(path))


def box_and_ball_gltf(path, box, ball_subdivisions: int = 1) -> None:
    """Write a glTF scene of two nodes: `box` (a trimesh) at the origin, named "box", and a
    plain icosphere (no material, no UVs) 3 units along x, named "ball"."""
    import trimesh

    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="box")
    scene.add_geometry(trimesh.creation.icosphere(ball_subdivisions), node_name="ball",
                       transform=trimesh.transformations.translation_matrix([3.0, 0.0, 0.0]))
    scene.export(str(path))


def readme_scene(folder) -> Path:
    """The README's three-object scene as a GLB in `folder`: spot on a box beside a torus (three
    ids; the box has flat faces and hard edges)."""
    import trimesh

    from npr_post.core.resources import bundled_mesh

    spot = trimesh.load(bundled_mesh("spot"), force="mesh", process=False)
    box = trimesh.creation.box(extents=(1.4, 0.6, 1.4))
    box.unmerge_vertices()  # a vertex per face corner: flat faces, hard edges (normal lines)
    torus = trimesh.creation.torus(major_radius=0.55, minor_radius=0.2, major_sections=96, minor_sections=48)
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="box", transform=trimesh.transformations.translation_matrix([0, -0.3, 0]))
    lift = trimesh.transformations.translation_matrix([0, 0.73, 0])  # spot's feet at y = -0.73
    scene.add_geometry(spot, node_name="spot", transform=lift)
    stand = trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])
    stand[:3, 3] = [1.6, 0.15, 0.2]
    scene.add_geometry(torus, node_name="torus", transform=stand)
    path = Path(folder) / "scene.glb"
    scene.export(str(path))
    return path


def gbuffer_window(g, top: int, left: int, size: int):
    """The size × size window of G-buffer g whose corner is pixel (top, left): every per-pixel
    array cut, the camera and the rest kept (the shift tests' picture moved on screen)."""
    window = (slice(top, top + size), slice(left, left + size))
    fields = {}
    for field in dataclasses.fields(g):
        value = getattr(g, field.name)
        if isinstance(value, np.ndarray) and value.ndim >= 2 and value.shape[:2] == (g.size[1], g.size[0]):
            fields[field.name] = np.ascontiguousarray(value[window])
    return dataclasses.replace(g, **fields)


def interior(coverage: np.ndarray, distance: int = 3) -> np.ndarray:
    """Covered pixels at least `distance` pixels from the coverage edge and the image border."""
    covered = (coverage >= 1).astype(np.uint8)
    inside = cv2.erode(covered, np.ones((2 * distance + 1,) * 2, np.uint8), borderType=cv2.BORDER_CONSTANT,
                       borderValue=0)
    return inside.astype(bool)


def lines_pipeline(min_length: float | None = None, normal_threshold: float = 40.0) -> str:
    """comic's shape as pipeline TOML: toon, sobel_edges (named edges) with the silhouette, then,
    with a min_length, clean_strokes (named clean), and the composite of the lines over toon.
    Outputs color, edges and edge_type (the cleaned ones when there is a clean-up)."""
    lines = "clean" if min_length is not None else "edges"
    clean = ("[nodes.clean]\ntype = \"clean_strokes\"\ninputs = { lines = \"edges.edges\", "
             f"line_type = \"edges.edge_type\" }}\nparams = {{ min_length = {min_length} }}\n"
             if min_length is not None else "")
    return (f'[pipeline]\noutputs = {{ color = "composite.color", edges = "{lines}.edges", '
            f'edge_type = "{lines}.edge_type" }}\n'
            '[nodes.toon]\ntype = "toon"\ninputs = { ndotl = "gbuffer.ndotl" }\n'
            '[nodes.edges]\ntype = "sobel_edges"\ninputs = { depth = "gbuffer.depth", normal = "gbuffer.normal", '
            'silhouette = "gbuffer.silhouette" }\n'
            f"params = {{ normal_threshold = {normal_threshold} }}\n{clean}"
            f'[nodes.composite]\ntype = "composite"\ninputs = {{ base = "toon.color", lines = "{lines}.edges" }}\n')
