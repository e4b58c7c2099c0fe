"""xdog: flat tones, a hand-computed step, the outline, GPU against the OpenCV twin on smooth and
stepped inputs, NaN/Inf, resolution independence, neutral ink, fused and unfused runs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from node_harness import assert_twins_agree, both_sides, random_gbuffer, run_cpu, run_gpu, spot_gbuffer

from npr_post.graph.pipeline import PipelineError
from npr_post.gpu.stylizer import Stylizer
from npr_post.nodes import parse_pipeline
from npr_post.nodes.xdog import XDOG

W, H = 64, 48
C = 31  # a step lies between columns C and C + 1
INPUTS = {"color": "gbuffer.beauty", "coverage": "gbuffer.coverage"}
LUMA = np.array([0.2126, 0.7152, 0.0722])


def flat_scene(tone=0.5, coverage=1.0):
    """Every pixel covered, straight grey `tone`, premultiplied by `coverage`."""
    g = random_gbuffer(W, H, seed=0, background_share=0.0)
    g.coverage[:] = coverage
    g.beauty[:] = (tone * coverage, tone * coverage, tone * coverage, coverage)
    return g


def both(device, g, params=None, inputs=INPUTS):
    return both_sides(device, g, "xdog", params, inputs)


def test_smoke_outputs_are_finite_and_in_range(device):
    g = random_gbuffer(seed=1)
    for side, out in both(device, g):
        assert out["color"].shape == (43, 67, 4) and out["wash"].shape == (43, 67), side
        assert np.isfinite(out["color"]).all() and np.isfinite(out["wash"]).all(), side
        assert 0 <= out["wash"].min() and out["wash"].max() <= 1, side
        np.testing.assert_allclose(out["color"][..., 3], g.coverage, atol=1e-7, err_msg=side)


def test_parameters_out_of_range_are_errors():
    text = XDOG.example_toml() + "params = { sigma = 0.0, phi = -1.0 }\n"
    with pytest.raises(PipelineError) as caught:
        parse_pipeline(text)
    assert {(issue.kind, issue.socket) for issue in caught.value.issues} == {("out-of-range", "sigma"),
                                                                             ("out-of-range", "phi")}


@pytest.mark.parametrize("outline", [True, False])
def test_a_flat_tone_stays_flat(device, outline):
    """The Gaussians are normalised, so (1 + τ)·G_σ − τ·G_kσ of a flat tone L is L: ink = tanh(φ(ε − L))
    below ε, none at or above it, everywhere, borders included."""
    for tone in (0.3, 0.9):
        params = {"sigma": 10.0, "outline": outline}  # σ = 1 px at H = 48
        ink = np.tanh(4.0 * (0.75 - tone)) if tone < 0.75 else 0.0
        for side, out in both(device, flat_scene(tone), params):
            np.testing.assert_allclose(out["wash"], ink, atol=2e-6, err_msg=side)
            np.testing.assert_allclose(out["color"][..., :3], 1.0 - ink, atol=2e-6, err_msg=side)


def expected_step_ink(profile, sigma_px, k, tau, eps, phi, reach):
    """The XDoG of a 1-D tone profile, by hand: discrete normalised Gaussians exp(−i²/2s²) over
    |i| ≤ reach, with the edge values repeated (clamp-to-edge)."""
    padded = np.pad(profile.astype(np.float64), reach, mode="edge")
    offsets = np.arange(-reach, reach + 1)
    blurred = []
    for s in (sigma_px, k * sigma_px):
        w = np.exp(-offsets ** 2 / (2 * s * s))
        blurred.append(np.convolve(padded, w / w.sum(), mode="valid"))
    d = (1 + tau) * blurred[0] - tau * blurred[1]
    return np.where(d >= eps, 0.0, np.tanh(np.minimum(phi * (eps - d), 10.0)))


def test_a_step_is_inked_on_its_dark_side_only(device):
    """Dark 0.2 | light 0.8 with ε = 0.15: both flat tones are paper; the sharpening dips below ε
    beside the step on the dark side only, within 3·k·σ of it (here σ = 1.5 px)."""
    g = flat_scene(0.2)
    g.beauty[:, C + 1:, :3] = 0.8
    params = {"sigma": 15.0, "tau": 20.0, "epsilon": 0.15, "phi": 20.0}
    sigma_px, k = 1.5, 1.6
    profile = np.where(np.arange(W) <= C, 0.2, 0.8)
    expected = expected_step_ink(profile, sigma_px, k, 20.0, 0.15, 20.0, reach=int(np.ceil(3 * k * sigma_px)))
    inked = np.nonzero(expected > 0.01)[0]
    assert len(inked) >= 2 and inked.max() == C and inked.min() >= C - 3 * k * sigma_px, inked
    for side, out in both(device, g, params):
        np.testing.assert_allclose(out["wash"], np.broadcast_to(expected, (H, W)), atol=1e-4, err_msg=side)
        assert out["wash"][:, C + 1:].max() == 0, side


def test_the_outline_is_drawn_inside_the_silhouette_only_when_asked(device):
    """A light surface (tone 0.9, paper above ε) on the left half. Over white paper the blur sees
    the step 0.9 | 1 at the silhouette, so the surface's last columns are inked as that step's
    dark side (by hand, as above); with outline off the blur sees the surface alone: no ink."""
    g = flat_scene(0.9)
    g.coverage[:, C + 1:] = 0
    g.beauty[:, C + 1:] = 0
    params = {"sigma": 15.0, "tau": 20.0, "epsilon": 0.85}
    profile = np.where(np.arange(W) <= C, 0.9, 1.0)
    expected = expected_step_ink(profile, 1.5, 1.6, 20.0, 0.85, 4.0, reach=8)
    assert expected[C - 4:C + 1].max() > 0.3 and expected[: C - 8].max() == 0
    for side, out in both(device, g, params):
        np.testing.assert_allclose(out["wash"], np.broadcast_to(expected, (H, W)), atol=1e-4, err_msg=side)
        assert out["color"][:, C + 1:].max() == 0, side  # premultiplied by the coverage
    for side, out in both(device, g, {**params, "outline": False}):
        assert out["wash"].max() == 0, side


def test_a_fractional_rim_is_not_darker_than_its_surface(device):
    """Premultiplied colour at a fractional alpha has the same straight tone: with outline off,
    no ink appears where the alpha ramps down."""
    g = flat_scene(0.9)
    alpha = np.clip(np.linspace(1.5, -0.5, W), 0, 1).astype(np.float32)
    g.coverage[:] = alpha
    g.beauty[:] = np.stack([0.9 * alpha] * 3 + [alpha], axis=-1)
    for side, out in both(device, g, {"sigma": 15.0, "tau": 20.0, "epsilon": 0.8, "outline": False}):
        assert out["wash"].max() < 1e-5, side


def stepped_gbuffer(seed):
    """random_gbuffer with its colour quantised into 4 flat levels and a hard 0/1 alpha: every
    value changes by a whole step between neighbours, as toon bands do."""
    g = random_gbuffer(seed=seed)
    alpha = g.coverage[..., None]
    g.beauty = (np.floor(g.beauty[..., :3] / np.maximum(g.beauty[..., 3:], 1e-6) * 4) / 4 * alpha)
    g.beauty = np.concatenate([g.beauty, alpha], axis=-1).astype(np.float32)
    return g


SETTINGS = [{"sigma": 10.0}, {"sigma": 40.0, "tau": 3.0, "phi": 1.0},
            {"sigma": 6.0, "outline": False, "phi": 50.0, "tau": 20.0, "epsilon": 0.5}]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("kind", ["smooth", "stepped"])
def test_gpu_matches_the_opencv_twin(device, seed, kind):
    g = random_gbuffer(seed=seed) if kind == "smooth" else stepped_gbuffer(seed)
    for params in SETTINGS:
        gpu, cpu = run_gpu(device, g, "xdog", params), run_cpu(g, "xdog", params)
        assert 0.05 < cpu["wash"].mean() < 0.95, params  # neither all paper nor all ink
        for output in ("color", "wash"):
            assert_twins_agree(gpu[output], cpu[output], "xdog", output)
    # At the defaults (φ 4, τ 10) the error is far below the table's bound, which is set by φ 50.
    gpu, cpu = run_gpu(device, g, "xdog", {"sigma": 10.0}), run_cpu(g, "xdog", {"sigma": 10.0})
    assert np.abs(gpu["wash"] - cpu["wash"]).max() < 5e-5


def test_the_shader_weights_are_opencvs_gaussian_kernel():
    """The constants the shader gets (kernel()) are cv2.getGaussianKernel's for the twin's ksize."""
    from npr_post.nodes.xdog import kernel, reach

    for params, height in (({"sigma": 1.2, "k": 1.6}, 1080), ({"sigma": 0.3, "k": 3.0}, 480),
                           ({"sigma": 20.0, "k": 10.0}, 480)):
        r, weights = reach(params, height), kernel(params, height)
        for column, s in enumerate((params["sigma"] * height / 480, params["sigma"] * params["k"] * height / 480)):
            opencv = cv2.getGaussianKernel(2 * r + 1, s, cv2.CV_64F)[r:, 0]
            np.testing.assert_allclose(weights[:, column], opencv, rtol=1e-12, atol=1e-15)


def test_the_reach_is_capped(device):
    """sigma 20 at H = 480 with k 10: k·σ = 200 px; the kernel stops at 32 px on both sides."""
    from npr_post.nodes.xdog import MAX_RADIUS, reach

    assert reach({"sigma": 20.0, "k": 10.0}, 480) == MAX_RADIUS
    assert reach({"sigma": 1.0, "k": 1.6}, 480) == 5  # ceil(4.8)
    g = random_gbuffer(seed=2)
    params = {"sigma": 20.0, "k": 10.0, "tau": 1.0}
    gpu, cpu = run_gpu(device, g, "xdog", params), run_cpu(g, "xdog", params)
    assert_twins_agree(gpu["wash"], cpu["wash"], "xdog", "wash")


def test_nan_and_inf_never_produce_nan(device):
    g = flat_scene(0.5)
    g.beauty[5, 5] = np.nan
    g.beauty[6, 6] = np.inf
    g.beauty[7, 7] = -np.inf
    g.beauty[8, 8] = (np.inf, np.nan, -np.inf, np.inf)
    g.coverage[9, 9] = np.nan
    for params in ({"sigma": 10.0}, {"sigma": 10.0, "outline": False}, {"sigma": 10.0, "phi": 1000.0}):
        for side, out in both(device, g, params):
            assert np.isfinite(out["color"]).all() and np.isfinite(out["wash"]).all(), (side, params)


@pytest.mark.parametrize("outline", [True, False])
def test_colour_below_0_and_alpha_outside_0_1_read_as_their_clamped_values(device, outline):
    """A foreign beauty may hold colour below 0 (a denoiser's undershoot) and alpha outside
    [0, 1]: the tone is the luminance of the colour clamped to [0, 1e30] and alpha clamped to
    [0, 1], so the raw and the clamped input give the same picture, each side on its own."""
    raw = random_gbuffer(seed=1)
    raw.beauty[:, :20, :3] -= 0.6  # colour below 0 on a third of the image
    raw.beauty[10:30, 25:45, 3] = 1.7  # alpha above 1
    raw.beauty[30:, 45:, 3] = -0.8  # and below 0
    clamped = random_gbuffer(seed=1)
    clamped.beauty = np.concatenate([np.clip(raw.beauty[..., :3], 0, None), np.clip(raw.beauty[..., 3:], 0, 1)],
                                    axis=-1).astype(np.float32)
    params = {"sigma": 10.0, "outline": outline}
    for run in (lambda g: run_gpu(device, g, "xdog", params), lambda g: run_cpu(g, "xdog", params)):
        a, b = run(raw), run(clamped)
        assert 0.05 < b["wash"].mean() < 0.95  # neither all paper nor all ink
        for output in ("color", "wash"):
            np.testing.assert_allclose(a[output], b[output], atol=1e-6, err_msg=output)


TOON_INK = """
[pipeline]
outputs = { color = "ink.color", wash = "ink.wash", shade = "toon.color" }
[nodes.toon]
type = "toon"
inputs = { ndotl = "gbuffer.ndotl" }
params = { levels = 4 }
[nodes.ink]
type = "xdog"
inputs = { color = "toon.color" }
"""


def run_pipeline(device, gbuffer, text, fuse=True):
    stylizer = Stylizer(device, fuse=fuse)
    with stylizer.upload(gbuffer) as gpu:
        return stylizer.run(parse_pipeline(text), gpu)


def test_the_default_ink_of_the_darkest_band_is_neutral(device):
    """toon's default orange bands, inked at the defaults: the darkest band's straight colour is grey."""
    g = spot_gbuffer(device, (128, 112))
    out = run_pipeline(device, g, TOON_INK)
    shade = out["shade"]
    covered = g.coverage > 0.99
    darkest = covered & (np.abs(shade[..., 0] - shade[..., 0][covered].min()) < 1e-4)
    assert darkest.sum() > 50
    rgb = out["color"][..., :3][darkest] / out["color"][..., 3:][darkest]
    assert out["wash"][darkest].mean() > 0.3  # there is ink to judge
    assert np.abs(rgb[:, 0] - rgb[:, 1]).max() <= 0.01 and np.abs(rgb[:, 1] - rgb[:, 2]).max() <= 0.01


def test_the_albedo_luminance_through_a_flat_toon(device):
    """The albedo (vec3, straight) reaches xdog as a toon node's colour with ambient 1: albedo times
    the coverage, whose XDoG is the twin's on that premultiplied albedo."""
    g = spot_gbuffer(device, (96, 80))
    text = TOON_INK.replace('inputs = { ndotl = "gbuffer.ndotl" }',
                            'inputs = { ndotl = "gbuffer.ndotl", albedo = "gbuffer.albedo" }')
    text = text.replace("params = { levels = 4 }", "params = { levels = 4, ambient = 1.0 }")
    out = run_pipeline(device, g, text)
    albedo = np.concatenate([g.albedo * g.coverage[..., None], g.coverage[..., None]], axis=-1)
    from npr_post.core.gbuffer import Frame

    cpu = XDOG.cpu({"color": albedo.astype(np.float32), "coverage": g.coverage}, XDOG.defaults(), Frame.of(g))
    assert_twins_agree(out["wash"], cpu["wash"], "xdog", "wash")


def test_fused_and_unfused_runs_agree(device):
    g = spot_gbuffer(device)
    text = TOON_INK + '[nodes.over]\ntype = "composite"\ninputs = { base = "ink.color", lines = "ink.wash" }\n'
    text = text.replace('outputs = { color = "ink.color"', 'outputs = { over = "over.color", color = "ink.color"')
    fused, unfused = run_pipeline(device, g, text), run_pipeline(device, g, text, fuse=False)
    for name in ("color", "wash", "over"):
        np.testing.assert_allclose(fused[name], unfused[name], atol=1e-6, err_msg=name)


def test_the_same_scene_at_two_sizes_gives_the_same_picture(device):
    """sigma is in image-height units: spot at 320×240 and 640×480, the larger shrunk by area
    averaging, differ little on the surface; the same sigma in pixels (half the value at 640×480)
    differs clearly more. Measured here: see MEASURED."""
    small_g, large_g = spot_gbuffer(device, (320, 240)), spot_gbuffer(device, (640, 480))
    small = run_pipeline(device, small_g, TOON_INK)["wash"]
    inside = cv2.erode((small_g.coverage > 0.99).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0

    def difference(text):
        large = cv2.resize(run_pipeline(device, large_g, text)["wash"], (320, 240), interpolation=cv2.INTER_AREA)
        d = np.abs(large - small)[inside]
        return d.mean(), np.quantile(d, 0.99)

    same = difference(TOON_INK)
    in_pixels = difference(TOON_INK.replace('inputs = { color = "toon.color" }',
                                            'inputs = { color = "toon.color" }\nparams = { sigma = 0.6 }'))
    assert same[0] < MEASURED[0] and same[1] < MEASURED[1], same
    assert in_pixels[0] > 1.4 * same[0], (same, in_pixels)


# Mean and 99th percentile of |wash at 640×480 shrunk − wash at 320×240| on the surface, llvmpipe:
# 0.0075 and 0.137 (the seams and the outline are 1–3 px wide at 320×240, so their pixels alias);
# sigma in pixels instead: 0.0125 and 0.176.
MEASURED = (0.01, 0.16)
