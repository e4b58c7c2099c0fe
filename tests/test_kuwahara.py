"""kuwahara: flat images, a step against noise (measured against a Gaussian of the same radius),
the rim, GPU against the OpenCV twin on smooth and stepped inputs, NaN/Inf, resolution
independence, fused and unfused runs. The properties both Kuwahara nodes share (finite output,
flat stays flat, radius 0 is the identity, no NaN) are checked here for anisotropic_kuwahara too."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from node_harness import assert_twins_agree, beauty_gbuffer, both_sides, random_gbuffer, run_cpu, run_gpu, spot_gbuffer

from npr_post.gpu.stylizer import Stylizer
from npr_post.nodes import parse_pipeline
from npr_post.nodes.kuwahara import MAX_RADIUS, SECTORS, radius_pixels, sector_kernels

W, H = 64, 48
C = 31  # a step lies between columns C and C + 1
INPUTS = {"color": "gbuffer.beauty"}
R4 = {"radius": 40.0}  # 4 px at H = 48
# Each Kuwahara node at R = 4 px (and σ_t = 1 px), its extra settings for the NaN test.
NODES = {"kuwahara": (R4, []), "anisotropic_kuwahara": ({"radius": 40.0, "tensor_sigma": 10.0}, [{"alpha": 0.1}])}


def scene(rgba):
    return beauty_gbuffer(rgba, W, H)


def both(device, g, params=None, node="kuwahara"):
    return tuple((side, out["color"]) for side, out in both_sides(device, g, node, params, INPUTS))


@pytest.mark.parametrize("node,params", [("kuwahara", None),  # its defaults
                                         ("anisotropic_kuwahara", NODES["anisotropic_kuwahara"][0])])
def test_smoke_output_is_finite_premultiplied_colour(device, node, params):
    g = random_gbuffer(seed=1)
    for side, out in both(device, g, params, node):
        assert out.shape == (43, 67, 4) and np.isfinite(out).all(), side
        assert 0 <= out[..., 3].min() and out[..., 3].max() <= 1, side


def test_the_sector_weights_partition_the_disk():
    """Each sector's weights sum to 1; the N lobes sum to 1 at every offset (before the radial
    Gaussian and the per-sector normalisation), so the sectors cover the disk evenly."""
    kernels = sector_kernels(4.0)
    assert kernels.shape == (SECTORS, 9, 9)
    np.testing.assert_allclose(kernels.sum(axis=(1, 2)), 1.0, atol=1e-12)
    support = kernels.sum(axis=0) > 0
    y, x = np.mgrid[-4:5, -4:5]
    np.testing.assert_array_equal(support, np.hypot(x, y) <= 4.0)
    # sector 0 points along +x, sector 2 along +y (down): the rotation by 90° maps one onto the other
    np.testing.assert_allclose(np.rot90(kernels[0], k=-1), kernels[2], atol=1e-12)
    assert radius_pixels({"radius": 100.0}, 1080) == MAX_RADIUS


@pytest.mark.parametrize("radius", [2.5, 4.0])
def test_the_sector_kernels_are_the_radial_gaussian_times_cos_squared_lobes(radius):
    """The module's formula, written out here: lobe a_i = cos²(2φ) within π/4 of sector i's centre
    iπ/4 (φ the angle from it, wrapped by a modulo), which sum to 1 at every offset (the test of
    the partition above checks only the normalised kernels); the centre 1/8 each; times
    exp(−ρ²/2(R/2)²) inside the disk; each sector normalised to sum 1."""
    reach = int(np.ceil(radius))
    y, x = np.mgrid[-reach:reach + 1, -reach:reach + 1].astype(np.float64)
    radial = np.where(np.hypot(x, y) <= radius, np.exp(-(x * x + y * y) / (2 * (radius / 2) ** 2)), 0.0)
    lobes = []
    for i in range(SECTORS):
        phi = np.mod(np.arctan2(y, x) - i * np.pi / 4 + np.pi, 2 * np.pi) - np.pi
        lobe = np.where(np.abs(phi) < np.pi / 4, np.cos(2 * phi) ** 2, 0.0)
        lobe[reach, reach] = 1 / SECTORS
        lobes.append(lobe)
    np.testing.assert_allclose(np.sum(lobes, axis=0), 1.0, atol=1e-12)
    expected = np.stack([radial * lobe / (radial * lobe).sum() for lobe in lobes])
    np.testing.assert_allclose(sector_kernels(radius), expected, atol=1e-9)


@pytest.mark.parametrize("node", NODES)
def test_an_opaque_black_surface_stays_opaque_black(device, node):
    """Premultiplied black at alpha 1 is paint, not nothing: a flat patch is its own mean, so an
    opaque black surface with a transparent hole is (0, 0, 0, 1) farther than the reach from the
    hole, and 0 farther than the reach inside it, on both sides (reach K ≤ 8 px here)."""
    rgba = np.zeros((H, W, 4), np.float32)
    rgba[..., 3] = 1
    rgba[12:36, 16:48, 3] = 0  # the hole
    g = scene(rgba)
    away = np.ones((H, W), bool)
    away[12 - 9:36 + 9, 16 - 9:48 + 9] = False
    deep = np.zeros((H, W), bool)
    deep[12 + 9:36 - 9, 16 + 9:48 - 9] = True
    for side, out in both(device, g, NODES[node][0], node):
        np.testing.assert_allclose(out[away], np.broadcast_to([0, 0, 0, 1], (away.sum(), 4)), atol=1e-6,
                                   err_msg=side)
        np.testing.assert_allclose(out[deep], 0, atol=1e-6, err_msg=side)


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("setting", ["R4", "q 0", "radius 0"])
def test_a_flat_image_stays_flat(device, node, setting):
    r4 = NODES[node][0]
    params = {"R4": r4, "q 0": {**r4, "q": 0.0}, "radius 0": {"radius": 0.0}}[setting]
    rgba = (0.3, 0.5, 0.2, 0.8)
    for side, out in both(device, scene(rgba), params, node):
        np.testing.assert_allclose(out, np.broadcast_to(rgba, out.shape), atol=2e-7, err_msg=side)


@pytest.mark.parametrize("node", NODES)
def test_radius_zero_is_the_identity(device, node):
    g = random_gbuffer(seed=2)
    for side, out in both(device, g, {"radius": 0.0}, node):
        np.testing.assert_allclose(out, g.beauty, atol=1e-7, err_msg=side)


def gaussian_of_the_same_radius(image, radius):
    """The radial part of the kernel alone: exp(−ρ²/2(R/2)²) over ρ ≤ R, normalised."""
    kernel = sector_kernels(radius).sum(axis=0) > 0
    y, x = np.mgrid[-int(radius):int(radius) + 1, -int(radius):int(radius) + 1]
    weights = np.where(kernel, np.exp(-(x * x + y * y) / (2 * (radius / 2) ** 2)), 0.0)
    return cv2.filter2D(image.astype(np.float64), -1, weights / weights.sum(), borderType=cv2.BORDER_REPLICATE)


def noisy_step():
    rng = np.random.default_rng(7)
    grey = np.where(np.arange(W) <= C, 0.2, 0.8)[None, :] + rng.normal(0, 0.03, (H, W))
    rgba = np.stack([grey, grey, grey, np.ones_like(grey)], axis=-1)
    return scene(rgba), grey


def edge_width(row_values):
    """Columns whose value lies strictly between 10 % and 90 % of the step 0.2 → 0.8."""
    return int(((row_values > 0.26) & (row_values < 0.74)).sum())


def test_a_step_stays_sharp_and_its_noise_is_reduced(device):
    """A step 0.2 | 0.8 with noise of deviation 0.03, R = 4 px. Measured on this scene: the
    Kuwahara output has no column of 10–90 % values on any row (the Gaussian of the same radius:
    4 on the median row), and its noise deviation on the flat sides (4+ px from the step) is 0.30
    of the input's (the Gaussian's: 0.18, but it smears the step)."""
    g, grey = noisy_step()
    gauss = gaussian_of_the_same_radius(grey, 4.0)
    flat = np.abs(np.arange(W) - C - 0.5) > 4.5
    flat_rows = slice(4, H - 4)
    input_noise = np.std(grey[flat_rows][:, flat] - np.where(np.arange(W) <= C, 0.2, 0.8)[flat])
    gauss_noise = np.std(gauss[flat_rows][:, flat] - np.where(np.arange(W) <= C, 0.2, 0.8)[flat]) / input_noise
    gauss_width = np.median([edge_width(row) for row in gauss])
    assert gauss_width >= 4 and gauss_noise < 0.2
    for side, out in both(device, g, R4):
        grey_out = out[..., 0]
        widths = [edge_width(row) for row in grey_out]
        assert max(widths) == 0, (side, widths)
        assert (grey_out[:, C] < 0.26).all() and (grey_out[:, C + 1] > 0.74).all(), side
        noise = np.std(grey_out[flat_rows][:, flat] - np.where(np.arange(W) <= C, 0.2, 0.8)[flat]) / input_noise
        assert noise < 0.4, (side, noise, gauss_noise)


@pytest.mark.parametrize("node", NODES)
def test_the_rim_neither_darkens_nor_halos(device, node):
    """An anti-aliased disk of straight colour (0.6, 0.4, 0.2) over transparency: every sector's
    mean is that colour times its mean alpha, so the output's straight colour is the same wherever
    it has any alpha, and the alpha stays a sharp edge (no pixel more than 0.02 from the input's
    0/1 values more than a pixel from the rim)."""
    rows, cols = np.mgrid[0:H, 0:W] + 0.5
    distance = np.hypot(rows - H / 2, cols - W / 2) - 15.0
    alpha = np.clip(0.5 - distance, 0, 1)
    straight = np.array([0.6, 0.4, 0.2])
    g = scene(np.concatenate([straight * alpha[..., None], alpha[..., None]], axis=-1))
    for side, out in both(device, g, NODES[node][0], node):
        a = out[..., 3]
        seen = a > 0.01
        np.testing.assert_allclose(out[..., :3][seen] / a[seen][:, None], np.broadcast_to(straight, (seen.sum(), 3)),
                                   atol=1e-4, err_msg=side)
        away = np.abs(distance) > 1.5
        assert np.abs(a - alpha)[away].max() < 0.02, side


def stepped_gbuffer(seed):
    """random_gbuffer's beauty quantised into 4 flat levels with a hard 0/1 alpha."""
    g = random_gbuffer(seed=seed)
    alpha = g.coverage[..., None]
    straight = np.floor(g.beauty[..., :3] / np.maximum(g.beauty[..., 3:], 1e-6) * 4) / 4
    g.beauty = np.concatenate([straight * alpha, alpha], axis=-1).astype(np.float32)
    return g


SETTINGS = [{"radius": 40.0}, {"radius": 70.0, "q": 16.0}, {"radius": 20.0, "q": 1.0},
            {"radius": 200.0}]  # the last: R capped at 12 px


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("kind", ["smooth", "stepped"])
def test_gpu_matches_the_opencv_twin(device, seed, kind):
    g = random_gbuffer(seed=seed) if kind == "smooth" else stepped_gbuffer(seed)
    for params in SETTINGS:
        gpu, cpu = run_gpu(device, g, "kuwahara", params)["color"], run_cpu(g, "kuwahara", params)["color"]
        assert np.abs(cpu - g.beauty).mean() > 1e-3, params  # the filter did something
        assert_twins_agree(gpu, cpu, "kuwahara")


@pytest.mark.parametrize("node", NODES)
def test_nan_and_inf_never_produce_nan(device, node):
    g = scene((0.5, 0.5, 0.5, 1.0))
    g.beauty[5, 5] = np.nan
    g.beauty[6, 6] = np.inf
    g.beauty[7, 7] = -np.inf
    g.beauty[8, 8] = (np.inf, np.nan, -np.inf, np.inf)
    r4, extra = NODES[node]
    for params in (r4, {**r4, "q": 32.0}, {**r4, "q": 0.0}, *({**r4, **e} for e in extra)):
        for side, out in both(device, g, params, node):
            assert np.isfinite(out).all(), (side, params)


SHADE_PAINT = """
[pipeline]
outputs = { color = "paint.color", shade = "toon.color", over = "over.color" }
[nodes.toon]
type = "toon"
inputs = { ndotl = "gbuffer.ndotl", albedo = "gbuffer.albedo" }
params = { levels = 6, feather = 0.5 }
[nodes.paint]
type = "kuwahara"
inputs = { color = "toon.color" }
[nodes.over]
type = "composite"
inputs = { base = "paint.color", lines = "gbuffer.silhouette" }
"""


def run_pipeline(device, gbuffer, text, fuse=True):
    stylizer = Stylizer(device, fuse=fuse)
    with stylizer.upload(gbuffer) as gpu:
        return stylizer.run(parse_pipeline(text), gpu)


def test_fused_and_unfused_runs_agree(device):
    g = spot_gbuffer(device)
    fused, unfused = run_pipeline(device, g, SHADE_PAINT), run_pipeline(device, g, SHADE_PAINT, fuse=False)
    for name in ("color", "over"):
        np.testing.assert_allclose(fused[name], unfused[name], atol=1e-6, err_msg=name)


def painting(width, height):
    """A resolution-free picture sampled at pixel centres: smooth colour waves with a darker disk,
    as functions of (x, y) / height."""
    rows, cols = np.mgrid[0:height, 0:width] + 0.5
    u, v = cols / height, rows / height
    c = np.stack([0.5 + 0.35 * np.sin(2 * np.pi * (1.3 * u + 0.7 * v)),
                  0.5 + 0.35 * np.sin(2 * np.pi * (0.4 * u - 1.1 * v) + 1), 0.5 + 0.3 * np.sin(9 * u * v)], -1)
    c[np.hypot(u - 0.6, v - 0.5) < 0.25] *= 0.5
    g = random_gbuffer(width, height, seed=0, background_share=0.0)
    g.beauty = np.concatenate([c, np.ones_like(c[..., :1])], -1).astype(np.float32)
    return g


def test_the_same_scene_at_two_sizes_gives_the_same_picture(device):
    """radius is in image-height units: what the filter changes (output − input) in `painting` at
    96×72 (R = 6 px) and at 192×144 (R = 12 px) shrunk by area averaging agree; with the radius in
    pixels (6 px at both) they do not. Measured on llvmpipe: mean |difference| 0.0016 against
    0.0105 in pixels, the change itself being 0.0144 on average."""
    small, large = painting(96, 72), painting(192, 144)
    change_small = run_gpu(device, small, "kuwahara", {"radius": 40.0}, INPUTS)["color"] - small.beauty

    def difference(radius):
        change = run_gpu(device, large, "kuwahara", {"radius": radius}, INPUTS)["color"] - large.beauty
        return float(np.abs(cv2.resize(change, (96, 72), interpolation=cv2.INTER_AREA) - change_small).mean())

    same, in_pixels = difference(40.0), difference(20.0)
    assert np.abs(change_small).mean() > 0.01  # the filter changes the picture
    assert same < 0.0025 and in_pixels > 4 * same, (same, in_pixels)
