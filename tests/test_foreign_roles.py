"""Other renderers' colour passes: diffuse colour → gbuffer.albedo, the rendered RGBA → gbuffer.beauty."""

from __future__ import annotations

import numpy as np
import OpenEXR
import pytest

from npr_post.io.gbuffer_file import read_gbuffer

H, W = 6, 8


def _write(path, names: dict[str, float]):
    channels = {name: np.full((H, W), value, np.float32) for name, value in names.items()}
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, channels).write(str(path))
    return path


DEPTH = {"Z": 5.0}


@pytest.mark.parametrize("names", [
    {"ViewLayer.DiffCol.R": 0.1, "ViewLayer.DiffCol.G": 0.2, "ViewLayer.DiffCol.B": 0.3, "ViewLayer.Depth.Z": 5.0},
    {"VRayDiffuseFilter.R": 0.1, "VRayDiffuseFilter.G": 0.2, "VRayDiffuseFilter.B": 0.3, **DEPTH},
    {"diffuse.R": 0.1, "diffuse.G": 0.2, "diffuse.B": 0.3, **DEPTH},
    {"albedo.R": 0.1, "albedo.G": 0.2, "albedo.B": 0.3, **DEPTH},
    {"diffuse_albedo.R": 0.1, "diffuse_albedo.G": 0.2, "diffuse_albedo.B": 0.3, **DEPTH},
], ids=["blender", "vray-filter", "vray", "arnold", "arnold-diffuse"])
def test_diffuse_colour_passes_are_the_albedo(tmp_path, names):
    notes: list[str] = []
    g = read_gbuffer(_write(tmp_path / "f.exr", names), assumptions=notes)
    np.testing.assert_allclose(g.albedo[g.coverage > 0], np.broadcast_to([0.1, 0.2, 0.3], (H * W, 3)), atol=1e-7)


@pytest.mark.parametrize("names", [
    {"ViewLayer.Combined.R": 0.2, "ViewLayer.Combined.G": 0.3, "ViewLayer.Combined.B": 0.4,
     "ViewLayer.Combined.A": 0.5, "ViewLayer.Depth.Z": 5.0},
    {"R": 0.2, "G": 0.3, "B": 0.4, "A": 0.5, **DEPTH},
], ids=["blender", "plain"])
def test_the_rendered_rgba_is_the_beauty_premultiplied_as_stored(tmp_path, names):
    g = read_gbuffer(_write(tmp_path / "f.exr", names))
    np.testing.assert_allclose(g.beauty, np.broadcast_to([0.2, 0.3, 0.4, 0.5], (H, W, 4)), atol=1e-7)


def test_a_file_without_colour_passes_has_neither(tmp_path):
    g = read_gbuffer(_write(tmp_path / "f.exr", DEPTH))
    assert g.albedo is None and g.beauty is None
