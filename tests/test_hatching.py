"""hatching: GPU against its CPU twin, tone response, density on screen, screen-position
independence, seams, strokes that stick."""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
import pytest
from helpers import gbuffer_window, interior
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu
from scipy.stats import spearmanr

from npr_post.nodes.hatching import DIRECTIONS, stroke_phase
from npr_post.nodes.noise import gradient_noise, gradient_noise_2d

MODES = sorted(DIRECTIONS.items())


@pytest.mark.parametrize("seed,size", [(0, (67, 43)), (1, (45, 81))])
@pytest.mark.parametrize("params", [
    {"direction": 0}, {"direction": 1}, {"direction": 2},
    {"direction": 1, "spacing": 1.0, "noise_amount": 1.5, "seed": 9, "angle": -30.0, "pressure": 0.9},
    {"direction": 2, "angle": 70.0, "stroke_length": 3.0, "stroke_gap": 0.5},
    # the widest, most pressed strokes (a level's ink capped at 1 where strokes overlap), and
    # the crossing and third layers off (a tone of 0 inks nothing)
    {"direction": 0, "stroke_width": 1.0, "pressure": 1.0, "spacing": 1.0},
    {"direction": 1, "cross_tone": 0.0, "third_tone": 0.0},
])
def test_gpu_matches_cpu_twin(device, seed, size, params):
    g = random_gbuffer(*size, seed=seed)
    assert_twins_agree(run_gpu(device, g, "hatching", params)["color"], run_cpu(g, "hatching", params)["color"],
                       "hatching")


@pytest.mark.parametrize("direction", [0, 1, 2])
def test_a_fractional_coverage_premultiplies_the_strokes(device, direction):
    """A foreign G-buffer's anti-aliased rim: coverage in (0, 1). The colour is premultiplied by
    it, so its alpha is the coverage wherever the coverage is above 0, on both sides, and the
    GPU agrees with the twin there too."""
    g = random_gbuffer(67, 43, seed=0)
    ramp = np.linspace(0.05, 1.0, 67, dtype=np.float32)[None, :]
    g.coverage = np.ascontiguousarray(g.coverage * ramp, dtype=np.float32)
    assert ((g.coverage > 0) & (g.coverage <= 0.5)).sum() > 300
    params = {"direction": direction}
    gpu, cpu = run_gpu(device, g, "hatching", params)["color"], run_cpu(g, "hatching", params)["color"]
    for side, color in (("gpu", gpu), ("cpu", cpu)):
        np.testing.assert_allclose(color[..., 3], g.coverage, atol=1e-6, err_msg=side)
    assert_twins_agree(gpu, cpu, "hatching")


def _ink(color):
    """Ink share of a black-ink, white-paper picture (premultiplied colour over coverage)."""
    a = color[..., 3]
    return np.where(a > 0, 1.0 - color[..., 0] / np.maximum(a, 1e-6), 0.0)


BLACK_INK = {"ink_color": (0.0, 0.0, 0.0)}


@lru_cache(maxsize=None)
def _spot(size=256, margin=0, azimuth=215.0):
    from npr_post import load_mesh, orbit_camera, render_gbuffer

    mesh = load_mesh("spot")
    camera = orbit_camera(*mesh.bounding_sphere(), size=(size + 2 * margin, size + 2 * margin), azimuth=azimuth)
    return render_gbuffer(mesh, camera, silhouette_width=None)


@pytest.mark.parametrize("name,direction", MODES)
def test_ink_falls_monotonically_with_n_dot_l_and_the_darkest_tone_is_no_solid_fill(device, name, direction):
    g = _spot(384)
    ink = _ink(run_gpu(device, g, "hatching", {"direction": direction, **BLACK_INK})["color"])
    inside = interior(g.coverage)
    x = np.clip(g.ndotl[inside], 0, 1)
    edges = np.linspace(0, 1, 9)
    edges[0] = -1e-6
    bins = np.digitize(x, edges[1:-1])
    means = [ink[inside][bins == b].mean() for b in range(8)]
    rho = spearmanr(np.arange(8), means).statistic
    assert rho <= -0.9, (rho, means)
    # The darkest tone (N·L ≤ 0): dense strokes over graphite, not a solid fill with holes.
    # Measured on spot at 384²: coverage 0.85-0.87, variance 0.008-0.010 in the three modes (Spearman −1); the
    # old node's solid fill with holes (two 0.7-wide UV layers) gave 0.91 and 0.033.
    darkest = ink[inside][g.ndotl[inside] <= 0]
    assert darkest.mean() >= 0.8, darkest.mean()
    assert darkest.var() < 0.02, darkest.var()


def _shifted(g, dy, dx, size):
    """The size × size window of g starting (dy, dx) from the centred one."""
    margin = (g.size[1] - size) // 2
    return gbuffer_window(g, margin + dy, margin + dx, size)


@pytest.mark.parametrize("name,direction", MODES)
@pytest.mark.parametrize("dy,dx", [(0, 1), (3, 0), (2, 5)])
def test_a_shifted_gbuffer_gives_the_shifted_picture(device, name, direction, dy, dx):
    """Derivatives from neighbouring pixels, not 2×2 quads: an odd shift changes nothing either
    (with fwidthFine, 97.9 % of pixels were within 0.02 after a 1-pixel shift)."""
    size, margin = 192, 8
    g = _spot(size, margin)
    params = {"direction": direction}
    base = run_gpu(device, _shifted(g, 0, 0, size), "hatching", params)["color"]
    moved = run_gpu(device, _shifted(g, dy, dx, size), "hatching", params)["color"]
    # moved[r, c] is base[r + dy, c + dx]
    a, b = base[dy:, dx:], moved[:size - dy, :size - dx]
    inside = interior(_shifted(g, 0, 0, size).coverage[dy:, dx:])
    close = (np.abs(a - b).max(axis=-1) <= 0.02)[inside]
    assert close.mean() >= 0.995, close.mean()


def _stroke_density(ink_row):
    """Strokes per pixel along a row: the dominant frequency of its spectrum."""
    row = ink_row - ink_row.mean()
    spectrum = np.abs(np.fft.rfft(row * np.hanning(len(row))))
    spectrum[:2] = 0
    return np.argmax(spectrum) / len(row)


def _uv_plane(size, uv_scale):
    """A flat, fully covered G-buffer whose UVs run uv_scale units across it, in one tone layer."""
    g = random_gbuffer(size, size, seed=2, background_share=0.0)
    rows, cols = np.mgrid[0:size, 0:size].astype(np.float32)
    g.uv[:] = np.stack([cols / size, rows / size], axis=-1) * uv_scale
    g.ndotl[:] = 0.6  # one layer only
    return g


@pytest.mark.parametrize("uv_scale", [0.3, 1.0, 4.0, 40.0])
def test_stroke_spacing_on_screen_stays_within_an_octave_of_spacing_whatever_the_uv_scale(device, uv_scale):
    """Levels are chosen from the screen-space derivative (Praun et al.'s tonal art maps): any UV
    density gives strokes between P/2 and P pixels apart, P = spacing · H / 480 — no moiré when
    the UVs are dense, no zebra stripes when they are sparse."""
    size = 256
    g = _uv_plane(size, uv_scale)
    params = {"direction": 0, "angle": 0.0, "noise_amount": 0.0, "pressure": 0.0, "stroke_gap": 0.0,
              "spacing": 6.0, **BLACK_INK}
    ink = _ink(run_gpu(device, g, "hatching", params)["color"])
    spacing_px = 6.0 * size / 480
    pitch = 1 / _stroke_density(ink[size // 2])
    assert spacing_px / 2 * 0.9 <= pitch <= spacing_px * 1.1, (pitch, spacing_px)


@pytest.mark.parametrize("uv_scale", [0.3, 1.0, 4.0, 40.0])
def test_stroke_breaks_on_screen_stay_between_half_and_twice_the_stroke_length_at_any_uv_scale(device, uv_scale):
    """A level's strokes are L/P times their spacing long in the field, so L/2 … L pixels on
    screen (L = stroke_length · H / 480) where the field is as dense along as across, and up to
    2L where the next level blends in, at any UV density. (With the length taken as B·|∇B| / L,
    a stroke 480 px long had 0 breaks at 1/480 UV per pixel and 32 only at one UV unit per
    pixel.) Measured: periods 16-19.7 px for L = 16."""
    size = 256
    g = _uv_plane(size, uv_scale)
    params = {"direction": 0, "angle": 0.0, "noise_amount": 0.0, "pressure": 0.0, "stroke_gap": 0.5,
              "spacing": 6.0, "stroke_length": 30.0, **BLACK_INK}
    length_px = 30.0 * size / 480
    inked = {}
    for gap in (0.5, 0.0):
        ink = _ink(run_gpu(device, g, "hatching", {**params, "stroke_gap": gap})["color"])
        column = int(np.argmax(ink[:, 64:192].mean(axis=0))) + 64  # a stroke's centre: strokes run down columns
        inked[gap] = (ink[:, column] > 0.2 * ink[:, column].max()).mean()
        if gap:
            period = 1 / _stroke_density(ink[:, column])
            assert length_px / 2 * 0.9 <= period <= 2 * length_px * 1.1, (period, length_px)
    # Measured: 0.36-0.51 of a stroke's column is inked with half of each stroke a break, 0.88-0.95
    # without (the tapered ends).
    assert inked[0.5] < 0.7 and inked[0.0] > 0.8, inked


def test_the_same_stroke_keeps_its_phase_at_every_level():
    # Stroke 3 at level 1 is stroke 6 at level 0 and 12 at level −1 (s halves as the level rises).
    k = np.array([3, 6, 12, 5, 0, 0], np.int32)
    level = np.array([1, 0, -1, 1, 0, 5], np.int32)
    phase = stroke_phase(k, level, 0, seed=1)
    assert phase[0] == phase[1] == phase[2]
    assert phase[3] != phase[0]
    assert phase[4] == phase[5]  # stroke 0 is every level's
    assert ((0 <= phase) & (phase < 1)).all()


def test_object_space_strokes_do_not_turn_at_spots_uv_seams(device):
    """Seam pixels: neighbours whose UVs jump while their rest positions stay close. Across a
    seam (4 pixels each side), the orientation of one layer of strokes (structure tensor, σ = 2)
    turns little in object space and jumps in UV space. Measured at 384²: median 9° object,
    34° UV, 5° between random pixels 8 apart."""
    g = _spot(384)
    inside = interior(g.coverage, 6)
    du = np.linalg.norm(np.diff(g.uv, axis=1), axis=-1)
    dp = np.linalg.norm(np.diff(g.pref, axis=1), axis=-1)
    seam = np.zeros(g.coverage.shape, bool)
    seam[:, :-1] = (du > 0.05) & (dp < 0.02) & inside[:, :-1] & inside[:, 1:]
    rows, cols = np.nonzero(seam)
    assert len(rows) > 30, len(rows)
    one_layer = {"single_tone": 1.0, "cross_tone": 0.0, "third_tone": 0.0, "shade": 0.0, "pressure": 0.0,
                 "stroke_gap": 0.0, "noise_amount": 0.0, **BLACK_INK}
    turns = {}
    for name, direction in (("uv", 0), ("object", 1)):
        ink = _ink(run_gpu(device, g, "hatching", {"direction": direction, **one_layer})["color"])
        theta = _orientation(ink.astype(np.float32))
        left, right = theta[rows, np.maximum(cols - 3, 0)], theta[rows, np.minimum(cols + 4, g.size[0] - 1)]
        turn = np.abs(np.angle(np.exp(1j * (left - right)))) / 2  # undo the doubling
        turns[name] = np.degrees(np.median(turn))
    assert turns["object"] < 15, turns
    assert turns["uv"] > turns["object"] + 15, turns  # the check can see a seam


def _orientation(ink, sigma=2.0):
    """Stroke orientation from the structure tensor, as a doubled angle (radians)."""
    gx = cv2.Sobel(ink, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(ink, cv2.CV_32F, 0, 1, ksize=3)
    jxx, jyy, jxy = (cv2.GaussianBlur(v, (0, 0), sigma) for v in (gx * gx, gy * gy, gx * gy))
    return np.arctan2(2 * jxy, jxx - jyy)


def test_noise_is_seeded_and_smooth():
    points = np.random.default_rng(0).uniform(-5, 5, (1000, 3)).astype(np.float32)
    a, b = gradient_noise(points, 1), gradient_noise(points, 2)
    assert np.abs(a).max() <= 1.5 and a.std() > 0.1
    assert not np.allclose(a, b)
    np.testing.assert_array_equal(a, gradient_noise(points, 1))
    step = gradient_noise(points + np.float32(1e-3), 1) - a
    assert np.abs(step).max() < 0.01  # continuous


def test_gpu_noise_equals_its_cpu_twin(device):
    """shaders/noise.glsl's npr_noise and npr_noise_2d against noise.py's gradient_noise and
    gradient_noise_2d at the same float32 points: every corner gradient (the shader selects
    them by the hash's bits, the twin indexes a table), across cells of both signs."""
    from npr_post.core.resources import shader_source

    height, width = 64, 64
    points = np.random.default_rng(3).uniform(-40, 40, (height, width, 3)).astype(np.float32)
    points[0, :12] = np.float32([0.5, 0.25, 0.75]) + np.arange(12, dtype=np.float32)[:, None]  # many cells
    source = ("#version 450 core\n" + shader_source("noise.glsl") + """
        in vec2 uv;
        uniform sampler2D points;
        uniform uint seed;
        out vec4 value;
        void main() {
            vec3 p = texelFetch(points, ivec2(gl_FragCoord.xy), 0).xyz;
            value = vec4(npr_noise(p, seed), npr_noise_2d(p.xy, 5, seed), 0.0, 0.0);
        }""")
    ctx = device.ctx
    program = ctx.program(vertex_shader=shader_source("fullscreen.vert"), fragment_shader=source)
    texture = ctx.texture((width, height), 3, points.tobytes(), dtype="f4")
    target = ctx.texture((width, height), 4, dtype="f4")
    framebuffer = ctx.framebuffer([target])
    vao = ctx.vertex_array(program, [])
    try:
        for seed in (1, 77):
            framebuffer.use()
            texture.use(location=0)
            program["points"].value = 0
            program["seed"].value = seed
            vao.render(vertices=3)
            gpu = np.frombuffer(framebuffer.read(components=4, dtype="f4"), np.float32).reshape(height, width, 4)
            np.testing.assert_allclose(gpu[..., 0], gradient_noise(points, seed), atol=2e-6)
            np.testing.assert_allclose(gpu[..., 1], gradient_noise_2d(points[..., :2], 5, seed), atol=2e-6)
    finally:
        device.bind_idle_framebuffer()  # (a released framebuffer left bound breaks the next one made)
        for resource in (vao, framebuffer, target, texture, program):
            resource.release()


def test_strokes_stay_on_the_surface_when_the_camera_moves(device):
    """Two views of spot with the same world-space light: surface points seen in both
    (matched by Pref) carry the same strokes; a screen-space pattern would not."""
    from npr_post import load_mesh, orbit_camera, render_gbuffer

    mesh = load_mesh("spot")
    centre, radius = mesh.bounding_sphere()
    world_light = np.array([0.2, 1.0, 0.3]) / np.linalg.norm([0.2, 1.0, 0.3])
    views = []
    for azimuth in (200.0, 205.0):
        camera = orbit_camera(centre, radius, size=(256, 256), azimuth=azimuth)
        light = camera.world_to_camera[:3, :3] @ world_light
        g = render_gbuffer(mesh, camera, light)
        color = run_gpu(device, g, "hatching", {"spacing": 8.0, **BLACK_INK})["color"]
        views.append((g, _ink(color)))
    (ga, ink_a), (gb, ink_b) = views

    pa, pb = ga.pref[interior(ga.coverage)], gb.pref[interior(gb.coverage)]
    ia, ib = ink_a[interior(ga.coverage)], ink_b[interior(gb.coverage)]
    # Nearest surface point of view B for a sample of view A's pixels.
    sample = np.random.default_rng(0).choice(len(pa), 400, replace=False)
    distance = np.linalg.norm(pa[sample, None, :] - pb[None, :, :], axis=-1)
    nearest = distance.argmin(axis=1)
    close = distance[np.arange(len(sample)), nearest] < 0.003 * radius
    assert close.sum() > 100
    agree = np.mean((ia[sample][close] > 0.5) == (ib[nearest][close] > 0.5))
    assert agree > 0.85, agree


def test_default_ink_is_neutral(device):
    g = _spot(128)
    color = run_gpu(device, g, "hatching")["color"]
    darkest = color[(g.ndotl <= 0) & (g.coverage >= 1)][:, :3]
    assert len(darkest) > 100
    assert np.abs(darkest[:, 0] - darkest[:, 1]).max() <= 0.01
    assert np.abs(darkest[:, 1] - darkest[:, 2]).max() <= 0.01


def test_nan_and_inf_never_produce_nan(device):
    g = random_gbuffer(6, 2, seed=4, background_share=0.0)
    g.ndotl[0] = [np.nan, np.inf, -np.inf, 0.3, 0.3, 0.3]
    g.uv[0, 3] = [np.nan, np.inf]
    g.pref[0, 4] = [np.inf, np.nan, -np.inf]
    g.uv[0, 5] = [1e30, -1e30]
    for direction in (0, 1, 2):
        for color in (run_gpu(device, g, "hatching", {"direction": direction})["color"],
                      run_cpu(g, "hatching", {"direction": direction})["color"]):
            assert np.isfinite(color).all()
