"""Every mesh in ../shared/data/meshes renders and fills a sensible share of the frame."""

from __future__ import annotations

import numpy as np
import pytest

MESHES = ["fandisk.obj", "spot.obj", "stanford-bunny.obj", "suzanne.obj", "teapot.obj"]


@pytest.mark.shared_data
@pytest.mark.parametrize("name", MESHES)
def test_shared_mesh_renders(ctx, shared_data, name):
    from npr_post import load_mesh, orbit_camera, render_gbuffer

    path = shared_data / "meshes" / name
    if not path.exists():
        pytest.skip(f"{path} is absent")
    mesh = load_mesh(path)
    for azimuth in (0, 120, 240):
        g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(128, 96), azimuth=azimuth))
        share = g.coverage.mean()
        assert 0.1 < share < 0.8, (azimuth, share)
        # The model is framed: it touches no border by more than a sliver.
        edges = np.concatenate([g.coverage[0], g.coverage[-1], g.coverage[:, 0], g.coverage[:, -1]])
        assert edges.mean() < 0.05
        for role, array in g.roles().items():
            assert np.isfinite(array).all(), role
        assert np.abs(np.linalg.norm(g.normal[g.coverage == 1], axis=-1) - 1).max() < 1e-4
