"""anisotropic_kuwahara: the orientation of a straight structure, thin noisy stripes against the
isotropic filter, the rim, GPU against the twin on smooth and stepped inputs, resolution
independence, fused and unfused runs (flat images, radius 0 and NaN/Inf: test_kuwahara.py, for
both nodes)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu, spot_gbuffer
from test_kuwahara import INPUTS, H, W, painting, run_pipeline, scene, stepped_gbuffer
from test_kuwahara import both as kuwahara_sides

from npr_post.nodes.anisotropic_kuwahara import MAX_RADIUS, orientation, radius_pixels, reach
from npr_post.nodes.kuwahara import clamped



def both(device, g, params=None):
    return kuwahara_sides(device, g, params, "anisotropic_kuwahara")


def test_reach_and_cap():
    assert reach({"radius": 40.0, "alpha": 1.0}, 48) == 8  # the semi-axis along an edge reaches 2R
    assert reach({"radius": 40.0, "alpha": 3.0}, 48) == 6  # R (3 + 1) / 3 = 5.33
    assert radius_pixels({"radius": 100.0}, 1080) == MAX_RADIUS


def stripes(period, noise=0.08, angle=30.0, seed=3):
    """Grey stripes along the direction `angle` degrees (x right, y down), `period` px apart,
    with Gaussian noise; and the clean picture."""
    rows, cols = np.mgrid[0:H, 0:W] + 0.5
    a = np.radians(angle)
    clean = 0.5 + 0.3 * np.sign(np.sin(2 * np.pi * (-np.sin(a) * cols + np.cos(a) * rows) / period))
    grey = clean + np.random.default_rng(seed).normal(0, noise, clean.shape)
    return scene(np.stack([grey] * 3 + [np.ones_like(grey)], -1)), clean


INNER = (slice(8, -8), slice(8, -8))


def test_the_ellipses_follow_the_stripes():
    """The structure tensor's edge direction on stripes at 30° is 30° (measured 28.7°, the
    stripes being pixel-sampled), and they are strongly anisotropic."""
    g, _ = stripes(6, noise=0.0)
    psi, anisotropy = orientation(clamped(g.beauty), {"tensor_sigma": 20.0}, H)
    assert abs(np.degrees(np.median(psi[INNER])) % 180 - 30) < 2.5
    assert np.median(anisotropy[INNER]) > 0.8


def test_thin_noisy_stripes_survive_where_the_isotropic_filter_breaks_them(device):
    """Stripes 3 px wide at 30° under noise of deviation 0.08, R = 4 px. Measured mean error
    against the clean stripes: input 0.064, kuwahara (a disk wider than a stripe) 0.10,
    anisotropic_kuwahara (ellipses 8 px along, 2 px across) 0.022."""
    g, clean = stripes(6)
    params = {"radius": 40.0, "tensor_sigma": 20.0}
    iso = run_gpu(device, g, "kuwahara", {"radius": 40.0}, INPUTS)["color"][..., 0]
    error_input = np.abs(g.beauty[..., 0] - clean)[INNER].mean()
    error_iso = np.abs(iso - clean)[INNER].mean()
    for side, out in both(device, g, params):
        error = np.abs(out[..., 0] - clean)[INNER].mean()
        assert error < 0.035 and error < 0.5 * error_input and error < 0.4 * error_iso, (side, error, error_iso)


# At H = 43: R = 4, 6.3 and 8 (the cap) px; σ_t = 1 to 2.7 px, as the defaults give at 1080p.
SETTINGS = [{"radius": 40.0, "tensor_sigma": 11.0}, {"radius": 60.0, "q": 16.0, "tensor_sigma": 25.0},
            {"radius": 40.0, "alpha": 3.0, "tensor_sigma": 11.0}, {"radius": 200.0, "tensor_sigma": 11.0}]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("kind", ["smooth", "stepped"])
def test_gpu_matches_the_twin(device, seed, kind):
    g = random_gbuffer(seed=seed) if kind == "smooth" else stepped_gbuffer(seed)
    for params in SETTINGS:
        gpu = run_gpu(device, g, "anisotropic_kuwahara", params)["color"]
        cpu = run_cpu(g, "anisotropic_kuwahara", params)["color"]
        assert np.abs(cpu - g.beauty).mean() > 1e-3, params  # the filter did something
        assert_twins_agree(gpu, cpu, "anisotropic_kuwahara")


def test_far_from_any_paint_the_gpu_returns_at_once_and_nowhere_nearer(device):
    """The GPU's last pass returns 0 at once where the square of half-size K + 1 around a pixel
    holds only zero colour (the twin has no such shortcut). A painted block and two thin bars,
    one along x and one along y, on a zero background: beyond a bar's end the ellipse, stretched
    along the bar, reaches furthest, which needs the whole of K along each axis. q = 1, so that a
    background pixel beside the paint takes a visible share of it. The GPU agrees with the twin
    everywhere, paints every pixel the twin paints (where the twin exceeds 1e-6), and leaves the
    pixels beyond K + 1 of any paint exactly 0."""
    rng = np.random.default_rng(5)
    rgba = np.zeros((H, W, 4), np.float32)
    for rows, cols in ((slice(20, 30), slice(24, 34)), (slice(6, 8), slice(4, 30)), (slice(14, 44), slice(52, 54))):
        rgba[rows, cols, :3] = rng.uniform(0.2, 0.9, rgba[rows, cols, :3].shape)
        rgba[rows, cols, 3] = 1.0
    g = scene(rgba)
    paint = rgba[..., 3] > 0
    # R = 4 and 8 px: at 8, a pixel whose tensor is flat (no paint within the tensor's reach of
    # 5 px) takes the disk's share of paint up to 8 px away.
    for radius in (40.0, 80.0):
        params = {"radius": radius, "q": 1.0, "alpha": 1.0, "tensor_sigma": 11.0}
        gpu = run_gpu(device, g, "anisotropic_kuwahara", params, INPUTS)["color"]
        cpu = run_cpu(g, "anisotropic_kuwahara", params, INPUTS)["color"]
        assert_twins_agree(gpu, cpu, "anisotropic_kuwahara")
        painted = (cpu.max(-1) > 1e-6) & ~paint
        assert painted.sum() > 100, radius  # the filter reaches well out of the paint
        assert (gpu[painted].max(-1) > 0).all(), radius
        k = reach(params, H)
        near = cv2.dilate(paint.astype(np.uint8), np.ones((2 * k + 3, 2 * k + 3), np.uint8)) > 0
        assert (~near).sum() > 0 and (gpu[~near] == 0).all(), radius


PAINT = """
[pipeline]
outputs = { color = "paint.color", over = "over.color" }
[nodes.toon]
type = "toon"
inputs = { ndotl = "gbuffer.ndotl", albedo = "gbuffer.albedo" }
params = { levels = 6, feather = 0.5 }
[nodes.paint]
type = "anisotropic_kuwahara"
inputs = { color = "toon.color" }
params = { radius = 20.0, tensor_sigma = 6.0 }
[nodes.over]
type = "composite"
inputs = { base = "paint.color", lines = "gbuffer.silhouette" }
"""


def test_fused_and_unfused_runs_agree(device):
    g = spot_gbuffer(device)
    fused, unfused = run_pipeline(device, g, PAINT), run_pipeline(device, g, PAINT, fuse=False)
    for name in ("color", "over"):
        np.testing.assert_allclose(fused[name], unfused[name], atol=1e-6, err_msg=name)


def test_the_same_scene_at_two_sizes_gives_the_same_picture(device):
    """radius and tensor_sigma are in image-height units: the filter's change to kuwahara's
    `painting` at 96×72 (R = 3.9 px) and at 192×144 (R = 7.8 px) shrunk agree; with both in pixels
    they do not. Measured on llvmpipe: mean |difference| 0.0011 against 0.0047 in pixels, the change
    itself being 0.0064 on average."""
    small, large = painting(96, 72), painting(192, 144)
    params = {"radius": 26.0, "tensor_sigma": 10.0}
    change_small = run_gpu(device, small, "anisotropic_kuwahara", params, INPUTS)["color"] - small.beauty

    def difference(p):
        change = run_gpu(device, large, "anisotropic_kuwahara", p, INPUTS)["color"] - large.beauty
        return float(np.abs(cv2.resize(change, (96, 72), interpolation=cv2.INTER_AREA) - change_small).mean())

    same, in_pixels = difference(params), difference({"radius": 13.0, "tensor_sigma": 5.0})
    assert np.abs(change_small).mean() > 0.005
    assert same < 0.0016 and in_pixels > 3 * same, (same, in_pixels)
