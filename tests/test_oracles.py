"""Independent oracles: expected values written down by hand or computed from first principles,
never by the code under test (sRGB codes from IEC 61966-2-1, view vectors from the matrices'
own inverse, composite values worked out on paper)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from helpers import frustum, pixel_rays
from node_harness import random_gbuffer, run_cpu, run_gpu

from npr_post.core.camera import look_at, orbit_camera
from npr_post.core.gbuffer import Frame, view_vectors
from npr_post.io.images import srgb_encode, to_8bit, write_output

# ---------------------------------------------------------------- sRGB

# Linear value → 8-bit sRGB code, by hand from IEC 61966-2-1 (12.92·L up to 0.0031308, else
# 1.055·L^(1/2.4) − 0.055), times 255, rounded:
#   0.5       → 1.055 · 0.749154 − 0.055 = 0.735357 → 187.52 → 188
#   0.18      → 1.055 · 0.489449 − 0.055 = 0.461369 → 117.65 → 118  (18 % grey)
#   0.0031308 → 12.92 · 0.0031308 = 0.040450 → 10.31 → 10          (where the two pieces meet)
SRGB_CODES = {0.0: 0, 0.0031308: 10, 0.18: 118, 0.5: 188, 1.0: 255}


def test_srgb_encode_and_8bit_quantisation_give_the_standard_codes():
    linear = np.array(list(SRGB_CODES), dtype=np.float32)
    np.testing.assert_array_equal(to_8bit(srgb_encode(linear)), list(SRGB_CODES.values()))


def test_a_png_colour_output_holds_the_standard_codes(tmp_path):
    linear = np.array(list(SRGB_CODES), dtype=np.float32)
    rgba = np.ones((1, len(linear), 4), np.float32)
    rgba[0, :, :3] = linear[:, None]
    write_output(tmp_path / "c.png", rgba, "vec4", color=True)
    png = cv2.imread(str(tmp_path / "c.png"), cv2.IMREAD_UNCHANGED)  # BGRA
    for channel in range(3):
        np.testing.assert_array_equal(png[0, :, channel], list(SRGB_CODES.values()))
    np.testing.assert_array_equal(png[0, :, 3], 255)  # alpha stays linear


@pytest.mark.parametrize("suffix", [".jpg", ".jpeg", ".JPG"])
def test_a_jpeg_colour_output_is_flattened_over_white(tmp_path, suffix):
    """JPEG has no alpha: premultiplied colour goes over an opaque white plate, c + (1 − a), then
    sRGB. Three flat 16 × 16 blocks (whole JPEG blocks, grey, so the lossy coding keeps them):
      opaque 0.18             → 0.18                      → 118 (the table above)
      transparent             → 0 + 1 = 1                 → 255
      0.5 straight at a = 0.5 → 0.25 + 0.5 = 0.75 → 1.055 · 0.75^(1/2.4) − 0.055 = 0.880827
                                                          → 224.61 → 225"""
    rgba = np.zeros((16, 48, 4), np.float32)
    rgba[:, :16] = (0.18, 0.18, 0.18, 1.0)
    rgba[:, 32:] = (0.25, 0.25, 0.25, 0.5)
    path = tmp_path / f"c{suffix}"
    write_output(path, rgba, "vec4", color=True)
    assert path.read_bytes()[:2] == b"\xff\xd8"  # a JPEG, whatever the case of its suffix
    jpeg = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert jpeg.shape == (16, 48, 3)
    for block, code in enumerate((118, 255, 225)):
        np.testing.assert_allclose(jpeg[:, 16 * block:16 * (block + 1)], code, atol=2, err_msg=f"block {block}")


def test_data_outputs_are_written_as_they_are(tmp_path):
    """A data output (no transfer function, no alpha handling): 8-bit clamp(x, 0, 1)·255 per
    channel, float → grey, vec2 → R, G (B 0), vec3 → R, G, B, vec4 → R, G, B, A (JPEG: R, G, B);
    EXR keeps the floats, vec2 as R and G. 0.2, 0.4, 0.6, 0.8 are the codes 51, 102, 153, 204."""
    values = np.array([0.2, 0.4, 0.6, 0.8], np.float32)
    image = np.broadcast_to(values, (16, 16, 4))
    rgba_codes = [51, 102, 153, 204]

    def read_rgb(name):  # cv2 reads BGR(A): back to R, G, B(, A)
        pixels = cv2.imread(str(tmp_path / name), cv2.IMREAD_UNCHANGED)
        return np.concatenate([pixels[..., 2::-1], pixels[..., 3:]], axis=-1) if pixels.ndim == 3 else pixels

    write_output(tmp_path / "f.png", image[..., 0], "float")
    np.testing.assert_array_equal(read_rgb("f.png"), 51)
    write_output(tmp_path / "v2.png", image[..., :2], "vec2")
    np.testing.assert_array_equal(read_rgb("v2.png"), np.broadcast_to([51, 102, 0], (16, 16, 3)))
    write_output(tmp_path / "v3.png", image[..., :3], "vec3")
    np.testing.assert_array_equal(read_rgb("v3.png"), np.broadcast_to(rgba_codes[:3], (16, 16, 3)))
    write_output(tmp_path / "v4.png", image, "vec4")
    np.testing.assert_array_equal(read_rgb("v4.png"), np.broadcast_to(rgba_codes, (16, 16, 4)))
    write_output(tmp_path / "v4.jpg", image, "vec4")
    np.testing.assert_allclose(read_rgb("v4.jpg"), np.broadcast_to(rgba_codes[:3], (16, 16, 3)), atol=2)

    import OpenEXR

    write_output(tmp_path / "v2.exr", image[..., :2], "vec2")
    channels = OpenEXR.File(str(tmp_path / "v2.exr"), separate_channels=True).channels()
    assert sorted(channels) == ["G", "R"]
    np.testing.assert_array_equal(channels["R"].pixels, np.float32(0.2))
    np.testing.assert_array_equal(channels["G"].pixels, np.float32(0.4))


# ---------------------------------------------------------------- view vectors

W, H = 24, 16


def _ortho(left, right, bottom, top, near, far):
    """glOrtho."""
    return np.array([
        [2 / (right - left), 0, 0, -(right + left) / (right - left)],
        [0, 2 / (top - bottom), 0, -(top + bottom) / (top - bottom)],
        [0, 0, -2 / (far - near), -(far + near) / (far - near)],
        [0, 0, 0, 1],
    ])


def _cameras():
    """name → (world_to_camera, world_to_ndc), OpenGL convention (column vectors, clip space)."""
    orbit = orbit_camera([0.2, -0.1, 0.3], 1.5, size=(W, H), azimuth=215, elevation=25)
    view = look_at(np.array([1.0, 2.0, 5.0]), np.array([0.0, 0.3, 0.0]))
    # Shifted frustum: P02 = (r + l)/(r − l) = 0.25, P12 = (t + b)/(t − b) = 0.6, a lens shift.
    shifted = frustum(-0.3, 0.5, -0.1, 0.4, 1.0, 50.0)
    assert shifted[0, 2] == pytest.approx(0.25) and shifted[1, 2] == pytest.approx(0.6)
    return {
        "orbit": (orbit.world_to_camera, orbit.world_to_ndc),
        "off-centre": (view, shifted @ view),
        "orthographic": (view, _ortho(-2.0, 1.0, -1.0, 1.0, 0.5, 20.0) @ view),
    }


CASES = ["orbit", "off-centre", "orthographic"]


def expected_view(case: str) -> np.ndarray:
    """(H, W, 3) unit vectors toward the camera, camera space, from the matrices alone."""
    world_to_camera, world_to_ndc = _cameras()[case]
    if case == "orthographic":  # every ray is parallel to the camera's −z axis
        return np.broadcast_to(np.array([0.0, 0.0, 1.0]), (H, W, 3))
    _, directions = pixel_rays(world_to_camera, world_to_ndc, W, H)  # world space, unit
    return -(directions @ world_to_camera[:3, :3].T)  # rotated into camera space, reversed


def _gbuffer(case: str):
    g = random_gbuffer(W, H, seed=3, background_share=0.0)
    g.world_to_camera, g.world_to_ndc = _cameras()[case]
    return g


@pytest.mark.parametrize("case", CASES)
def test_view_vectors_match_rays_from_the_matrices(case):
    np.testing.assert_allclose(view_vectors(Frame.of(_gbuffer(case))), expected_view(case), atol=2e-6)


@pytest.mark.parametrize("case", CASES)
def test_gpu_view_socket_matches_rays_from_the_matrices(device, case):
    """gbuffer.view on the GPU, seen through gooch's highlight alone: with no diffuse terms
    (b = y = 0, k_d = 0) and shininess 1, colour = max(R·V, 0) with R = 2(N·L)N − L where
    N·L > 0, computed here from the oracle's V."""
    g = _gbuffer(case)
    params = {"b": 0.0, "y": 0.0, "diffuse_color": (0.0, 0.0, 0.0), "specular": 1.0, "shininess": 1.0}
    color = run_gpu(device, g, "gooch", params)["color"][..., 0]
    light = np.asarray(Frame.of(g).light)
    n = g.normal.astype(np.float64)
    r = 2 * g.ndotl[..., None] * n - light
    expected = np.where(g.ndotl > 0, np.maximum(np.sum(r * expected_view(case), axis=-1), 0), 0)
    np.testing.assert_allclose(color, expected, atol=2e-5)


def test_the_off_centre_case_is_not_centred():
    """The shifted frustum really moves the rays: the image centre does not look down the axis."""
    centre = expected_view("off-centre")[H // 2, W // 2]
    assert np.degrees(np.arccos(centre[2])) > 5  # atan(hypot(0.25 / 2.5, 0.6 / 4)) ≈ 10°


# ---------------------------------------------------------------- composite

LINE = (0.1, 0.2, 0.3)
BACKGROUND = (0.9, 0.8, 0.7)
PARAMS = {"line_color": LINE, "background": BACKGROUND, "background_alpha": 0.25}
# (base S premultiplied, lines l) → (R, G, B, A) premultiplied, worked out by hand:
#   out = L + (1 − l)·(S + (1 − S.a)·B),  L = (line·l, l),  B = (background·0.25, 0.25)
#   B = (0.225, 0.2, 0.175, 0.25); lines clamped to [0, 1]
COMPOSITE_CASES = [
    # the surface alone, opaque: S
    (((0.5, 0.4, 0.3, 1.0), 0.0), (0.5, 0.4, 0.3, 1.0)),
    # half a surface (straight colour (1.0, 0.8, 0.6) at alpha 0.5), half a line:
    # under = (0.5 + 0.1125, 0.4 + 0.1, 0.3 + 0.0875, 0.5 + 0.125) = (0.6125, 0.5, 0.3875, 0.625)
    # out = (0.05 + 0.30625, 0.1 + 0.25, 0.15 + 0.19375, 0.5 + 0.3125)
    (((0.5, 0.4, 0.3, 0.5), 0.5), (0.35625, 0.35, 0.34375, 0.8125)),
    # no surface, no line: the background at its alpha
    (((0.0, 0.0, 0.0, 0.0), 0.0), (0.225, 0.2, 0.175, 0.25)),
    # a quarter line off the surface: (0.025, 0.05, 0.075, 0.25) + 0.75·B
    (((0.0, 0.0, 0.0, 0.0), 0.25), (0.19375, 0.2, 0.20625, 0.4375)),
    # a whole line: the line colour, opaque, whatever is under it
    (((0.5, 0.4, 0.3, 1.0), 1.0), (0.1, 0.2, 0.3, 1.0)),
    # out of range: lines 1.5 → 1
    (((0.5, 0.4, 0.3, 1.0), 1.5), (0.1, 0.2, 0.3, 1.0)),
]


def test_composite_matches_hand_computed_pixels(device):
    g = random_gbuffer(len(COMPOSITE_CASES), 1, seed=5, background_share=0.0)
    for i, ((base, lines), _) in enumerate(COMPOSITE_CASES):
        g.beauty[0, i], g.ndotl[0, i] = base, lines
    expected = np.array([value for _, value in COMPOSITE_CASES])
    inputs = {"base": "gbuffer.beauty", "lines": "gbuffer.ndotl"}
    for side, color in (("gpu", run_gpu(device, g, "composite", PARAMS, inputs)["color"][0]),
                        ("cpu", run_cpu(g, "composite", PARAMS, inputs)["color"][0])):
        np.testing.assert_allclose(color, expected, atol=1e-6, err_msg=side)
