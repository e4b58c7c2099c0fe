"""The silhouette pass: back faces drawn as wide anti-aliased lines behind the fill."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from helpers import grow, sphere_mesh

from npr_post import orbit_camera, render_gbuffer
from npr_post.io.mesh import load_mesh, mesh_from_arrays
from npr_post.core.units import line_width_pixels


def _sphere_gbuffer(size, width):
    vertices, faces = sphere_mesh([0.2, -0.1, 0.3], 0.8)
    mesh = mesh_from_arrays(vertices, faces)
    return render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(size, size), distance=3.0),
                          silhouette_width=width)


@pytest.mark.parametrize("width", ["3px", "6px", "2"])
def test_sphere_silhouette_is_a_closed_ring_of_the_requested_width(ctx, width):
    size = 240
    g = _sphere_gbuffer(size, width)
    covered = g.coverage == 1
    rows, cols = np.nonzero(covered)
    cy, cx = rows.mean(), cols.mean()
    radius = np.sqrt(covered.sum() / np.pi)
    ring = g.silhouette * ~covered  # the visible line lies outside the surface
    # Closed: every direction around the centre crosses the line.
    y, x = np.mgrid[0:size, 0:size]
    angle = np.degrees(np.arctan2(y + 0.5 - cy, x + 0.5 - cx)) % 360
    bins = np.bincount(angle[ring > 0.5].astype(int), minlength=360)
    assert (bins > 0).all()
    # Width: line area over the circumference.
    measured = ring.sum() / (2 * np.pi * radius)
    assert abs(measured - line_width_pixels(width, size)) <= 1.0, measured
    # Nothing on the surface away from the rim, and nothing far outside.
    assert g.silhouette[covered & ~grow(~covered, 2)].max() == 0
    assert g.silhouette[~grow(covered, int(line_width_pixels(width, size)) + 2)].max() == 0


def test_relative_width_scales_with_the_image(ctx):
    small, large = _sphere_gbuffer(240, "2"), _sphere_gbuffer(480, "2")
    width = lambda g: (g.silhouette * (g.coverage == 0)).sum() / (2 * np.sqrt(np.pi * g.coverage.sum()))  # noqa: E731
    assert width(large) / width(small) == pytest.approx(2.0, rel=0.15)


def test_torus_draws_its_inner_silhouette(ctx):
    torus = trimesh.creation.torus(1.0, 0.35, major_sections=96, minor_sections=48)
    mesh = mesh_from_arrays(torus.vertices, torus.faces)
    g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(256, 256), elevation=60.0),
                       silhouette_width="3px")
    covered = g.coverage == 1
    # The hole: background pixels enclosed by the surface (not connected to the border).
    import cv2

    count, labels = cv2.connectedComponents((~covered).astype(np.uint8), connectivity=4)
    border = set(np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])))
    hole = np.isin(labels, [label for label in range(1, count) if label not in border])
    assert hole.sum() > 500
    rim = hole & grow(covered, 1)
    assert (g.silhouette[rim] > 0.5).mean() > 0.9


@pytest.mark.shared_data
def test_open_teapot_outline_without_wireframe(ctx, shared_data):
    path = shared_data / "meshes" / "teapot.obj"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    mesh = load_mesh(path)
    for elevation in (15.0, 60.0):  # 60°: looking into the open top
        g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(256, 256), elevation=elevation),
                           silhouette_width="2px")
        covered = g.coverage == 1
        outline = ~covered & grow(covered, 1)
        assert (g.silhouette[outline] > 0.5).mean() > 0.9
        interior = covered & ~grow(~covered, 3)
        # Internal contours (lid, rims, the inside of the spout) are real lines; a wireframe of
        # the back faces seen through the openings would cover far more.
        assert (g.silhouette[interior] > 0.5).mean() < 0.12, elevation
