"""Cameras (SPEC §4's camera flags): orthographic projection, look-at and up, the default framing
and `--camera-from`, checked against answers computed from the written file's own matrices."""

from __future__ import annotations

import numpy as np
import OpenEXR
import pytest
from conftest import assert_one_line_error
from helpers import frustum, grow, pixel_rays, sphere_mesh, write_obj
from node_harness import run_gpu

from npr_post.core.camera import Camera, from_exr_matrices, look_at, orbit_camera, projection_of, to_exr_matrices
from npr_post.core.gbuffer import Frame, view_vectors
from npr_post.io.gbuffer_file import read_gbuffer

WIDTH, HEIGHT = 161, 121  # odd and not square: catches transposed or off-by-one axes
CENTRE, RADIUS = np.array([0.8, -0.5, 1.5]), 0.7


@pytest.fixture
def sphere(tmp_path):
    vertices, faces = sphere_mesh(CENTRE, RADIUS)
    path = tmp_path / "sphere.obj"
    write_obj(path, vertices, faces)  # no normals: computed smooth ones
    return path


def _render(cli, tmp_path, mesh, *flags, name="out.exr"):
    out = tmp_path / name
    code, _, err = cli("render", mesh, "-o", out, *flags)
    assert code == 0, err
    return read_gbuffer(out), _header(out)


def _header(path) -> dict:
    return OpenEXR.File(str(path), header_only=True).header()


def _rays(world_to_ndc: np.ndarray, width: int, height: int):
    """World-space origins and unit directions (H, W, 3) through every pixel centre, from the
    near to the far plane: right for any projection (pixel_rays assumes one eye point)."""
    cols, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    x, y = cols / width * 2 - 1, 1 - rows / height * 2
    ends = []
    for z in (-1.0, 1.0):
        ndc = np.stack([x, y, np.full_like(x, z), np.ones_like(x)], -1)
        world = ndc @ np.linalg.inv(world_to_ndc).T
        ends.append(world[..., :3] / world[..., 3:])
    direction = ends[1] - ends[0]
    return ends[0], direction / np.linalg.norm(direction, axis=-1, keepdims=True)


def _sphere_hits(origin, direction, centre, radius):
    """Ray–sphere: |o + t d − c|² = r²  →  t = −b − √(b² − k), b = d·(o − c), k = |o − c|² − r²."""
    oc = origin - centre
    b = np.einsum("hwc,hwc->hw", direction, oc)
    disc = b * b - (np.einsum("hwc,hwc->hw", oc, oc) - radius ** 2)
    hit = disc > 0
    t = -b - np.sqrt(np.where(hit, disc, 0))
    return hit, origin + t[..., None] * direction


# ---------------------------------------------------------------- orthographic, against ray casts


def test_orthographic_sphere_matches_ray_intersection(cli, tmp_path, sphere, device):
    # The eye 20 radii out: the depth of the icosphere's flat facets (≈ 2e-4 r inside the sphere)
    # is then well under 1e-4 of the depth.
    g, header = _render(cli, tmp_path, sphere, "--size", f"{WIDTH}x{HEIGHT}", "--projection", "orthographic",
                        "--azimuth", "37", "--elevation", "-23", "--distance", "20", "--light", "0.3,0.9,0.4")
    assert header["npr_post/projection"] == "orthographic"
    origin, direction = _rays(g.world_to_ndc, WIDTH, HEIGHT)
    # The file's own matrices are orthographic: every ray has the same direction, the camera's −z.
    forward = -g.world_to_camera[2, :3]
    assert np.abs(direction - forward).max() < 1e-5
    hit, point = _sphere_hits(origin, direction, CENTRE, RADIUS)

    assert np.all(g.coverage[~grow(hit)] == 0)  # the analytic disk, up to one pixel at its rim
    assert np.all(g.coverage[~grow(~hit)] == 1)

    rotation = g.world_to_camera[:3, :3]
    point_cam = point @ rotation.T + g.world_to_camera[:3, 3]
    normal = ((point - CENTRE) / RADIUS) @ rotation.T
    facing = normal[..., 2]  # N·V with V = (0, 0, 1)
    inner = hit & (facing > 0.25) & (g.coverage == 1)  # away from the grazing rim
    assert inner.sum() > 0.3 * hit.sum()
    depth = -point_cam[..., 2]
    assert (np.abs(g.depth[inner] - depth[inner]) / depth[inner]).max() < 1e-4
    cosine = np.clip(np.einsum("nc,nc->n", g.normal[inner].astype(np.float64), normal[inner]), -1, 1)
    assert np.degrees(np.arccos(cosine)).max() < 0.5

    # The view vector is the camera axis everywhere: on the CPU ...
    frame = Frame.of(g)
    assert frame.orthographic
    np.testing.assert_array_equal(view_vectors(frame), np.broadcast_to([0, 0, 1], (HEIGHT, WIDTH, 3)))
    # ... and on the GPU, seen through gooch's highlight alone (as in test_oracles): with no
    # diffuse terms and shininess 1, colour = max(R·V, 0) = max(R.z, 0), R = 2(N·L)N − L, N·L > 0.
    params = {"b": 0.0, "y": 0.0, "diffuse_color": (0.0, 0.0, 0.0), "specular": 1.0, "shininess": 1.0}
    color = run_gpu(device, g, "gooch", params)["color"][..., 0]
    light = np.asarray(frame.light)
    r = 2 * g.ndotl[..., None] * g.normal.astype(np.float64) - light
    expected = np.where(g.ndotl > 0, np.maximum(r[..., 2], 0), 0) * g.coverage
    np.testing.assert_allclose(color, expected, atol=2e-5)
    # A perspective view vector would have been told apart: the rays of a camera 20 radii out
    # fan out by up to ≈ 3° across this sphere.
    fanned = -direction @ rotation.T  # the oracle's own (parallel) rays: (0, 0, 1) ...
    assert np.abs(fanned - [0, 0, 1]).max() < 1e-5


def test_a_perspective_file_says_so(cli, tmp_path, sphere):
    g, header = _render(cli, tmp_path, sphere, "--size", "40x30")
    assert header["npr_post/projection"] == "perspective"
    assert not Frame.of(g).orthographic


# ---------------------------------------------------------------- the camera without a GPU


def test_the_orthographic_matrix_frames_its_height():
    camera = Camera(200, 100, 40.0, np.eye(4), 1.0, 9.0, "orthographic", ortho_height=4.0)
    p = camera.camera_to_ndc
    np.testing.assert_array_equal(p[3], [0, 0, 0, 1])  # w does not depend on z
    # (±4, ±2, −1) (half the width at aspect 2, half the height) → NDC (±1, ±1); near → −1, far → +1
    for point, ndc in (((4, 2, -1), (1, 1)), ((-4, -2, -5), (-1, -1))):
        np.testing.assert_allclose((p @ [*point, 1])[:2], ndc)
    np.testing.assert_allclose((p @ [0, 0, -1, 1])[2], -1)
    np.testing.assert_allclose((p @ [0, 0, -9, 1])[2], 1)
    assert projection_of(np.eye(4), p) == "orthographic"
    assert projection_of(np.eye(4), Camera(200, 100, 40.0, np.eye(4), 1.0, 9.0).camera_to_ndc) == "perspective"
    assert projection_of(np.eye(4), np.zeros((4, 4))) is None


def test_frame_reads_any_homogeneous_scale_of_the_projection():
    camera = orbit_camera(CENTRE, RADIUS, size=(24, 16), projection="orthographic")
    for scale in (1.0, -3.0, 0.25):  # worldToNDC from another tool may carry any w scale
        frame = Frame.from_matrices(24, 16, (0, 0, 1), camera.world_to_camera, scale * camera.world_to_ndc)
        assert frame.orthographic and frame.ndc_to_ray == (0.0, 0.0, 0.0, 0.0)
    perspective = orbit_camera(CENTRE, RADIUS, size=(24, 16))
    one = Frame.from_matrices(24, 16, (0, 0, 1), perspective.world_to_camera, perspective.world_to_ndc)
    two = Frame.from_matrices(24, 16, (0, 0, 1), perspective.world_to_camera, -2 * perspective.world_to_ndc)
    assert not one.orthographic
    np.testing.assert_allclose(one.ndc_to_ray, two.ndc_to_ray, atol=1e-12)


# ---------------------------------------------------------------- default framing


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("size", [(160, 100), (90, 150)], ids=["landscape", "portrait"])
def test_the_default_framing_touches_the_narrower_side(cli, tmp_path, sphere, projection, size):
    """The sphere's image is a disk (the camera looks at its centre) whose diameter is the
    narrower side: it touches both of those edges and is as wide the other way, so it is not
    cropped either."""
    g, _ = _render(cli, tmp_path, sphere, "--size", f"{size[0]}x{size[1]}", "--projection", projection,
                   "--azimuth", "-60", "--elevation", "40")
    narrower = min(size)
    rows, cols = np.nonzero(g.coverage)
    for extent in (rows.max() - rows.min() + 1, cols.max() - cols.min() + 1):
        assert narrower - 2 <= extent <= narrower
    looser, _ = _render(cli, tmp_path, sphere, "--size", f"{size[0]}x{size[1]}", "--projection", projection,
                        "--azimuth", "-60", "--elevation", "40", "--distance", "6", name="looser.exr")
    if projection == "perspective":  # 6 radii instead of 1/sin(20°) = 2.92 (portrait: of the narrower fov)
        rows = np.nonzero(looser.coverage.any(axis=1))[0]
        assert rows.size < 0.6 * size[1]
    else:  # orthographic: the distance moves the eye, never the framing
        np.testing.assert_array_equal(looser.coverage, g.coverage)


def test_ortho_height_sets_the_view_height(cli, tmp_path, sphere):
    # A view 4 radii high: the disk is half the image height (60.5 of 121 rows).
    g, _ = _render(cli, tmp_path, sphere, "--size", f"{WIDTH}x{HEIGHT}", "--projection", "orthographic",
                   "--ortho-height", str(4 * RADIUS))
    rows = np.nonzero(g.coverage.any(axis=1))[0]
    assert abs(rows.size - HEIGHT / 2) <= 1.5
    p11 = (g.world_to_ndc @ np.linalg.inv(g.world_to_camera))[1, 1]  # 2 / the view's height
    np.testing.assert_allclose(2 / p11, 4 * RADIUS, rtol=1e-6)


# ---------------------------------------------------------------- look-at and up


def test_look_at_moves_the_view_and_the_orbit_centre(cli, tmp_path, sphere):
    """From +Z (azimuth 0, elevation 0) with the camera aimed half a radius right (+X) of the
    centre, the sphere moves left by exactly that in an orthographic image: 0.5 r of a view
    2 (r + 0.5 r) high is 1/6 of the height."""
    target = CENTRE + [0.5 * RADIUS, 0, 0]
    g, _ = _render(cli, tmp_path, sphere, "--size", "150x120", "--projection", "orthographic", "--azimuth", "0",
                   "--elevation", "0", "--look-at", ",".join(f"{v:.17g}" for v in target))
    camera_target = g.world_to_camera @ [*target, 1]
    np.testing.assert_allclose(camera_target[:2], 0, atol=1e-5)  # on the camera's axis
    eye = np.linalg.inv(g.world_to_camera)[:3, 3]
    np.testing.assert_allclose((eye - target) / np.linalg.norm(eye - target), [0, 0, 1], atol=1e-6)
    cols = np.nonzero(g.coverage)[1] + 0.5
    assert abs(cols.mean() - (75 - 120 / 6)) < 0.5
    rows = np.nonzero(g.coverage.any(axis=1))[0]
    assert abs(rows.size - 120 / 1.5) <= 2  # framed with the reach r + |target − centre|


def test_up_turns_the_image_and_the_orbit(cli, tmp_path):
    """A Z-up scene: a small ball on top (+Z) of a big one. With --up 0,0,1 the camera at
    azimuth 0 stands on −Y (Blender's front view), the small ball is at the top of the image
    and Pref.Z falls from the top row down; azimuth 90 puts the eye on +X."""
    big_v, big_f = sphere_mesh([0, 0, 0], 1.0, subdivisions=4)
    small_v, small_f = sphere_mesh([0, 0, 1.4], 0.4, subdivisions=3)
    mesh = tmp_path / "snowman.obj"
    write_obj(mesh, np.vstack([big_v, small_v]), np.vstack([big_f, small_f + len(big_v)]))
    g, _ = _render(cli, tmp_path, mesh, "--size", "64x64", "--up", "0,0,1", "--azimuth", "0", "--elevation", "0")
    np.testing.assert_allclose(g.world_to_camera[1, :3], [0, 0, 1], atol=1e-6)  # camera +Y is world +Z
    eye = np.linalg.inv(g.world_to_camera)[:3, 3]
    centre = np.array([0, 0, 0.4])  # the bounding box's middle
    np.testing.assert_allclose((eye - centre) / np.linalg.norm(eye - centre), [0, -1, 0], atol=1e-6)
    covered_rows = np.nonzero(g.coverage.any(axis=1))[0]
    top, bottom = covered_rows.min(), covered_rows.max()
    assert g.pref[top, g.coverage[top] > 0, 2].min() > 1.5  # the small ball's top
    assert g.pref[bottom, g.coverage[bottom] > 0, 2].max() < -0.8  # the big ball's bottom
    side, _ = _render(cli, tmp_path, mesh, "--size", "64x64", "--up", "0,0,1", "--azimuth", "90",
                      "--elevation", "0", name="side.exr")
    eye = np.linalg.inv(side.world_to_camera)[:3, 3]
    np.testing.assert_allclose((eye - centre) / np.linalg.norm(eye - centre), [1, 0, 0], atol=1e-6)
    # The default up is +Y: the same azimuth 0 looks from +Z.
    default, _ = _render(cli, tmp_path, mesh, "--size", "64x64", "--azimuth", "0", "--elevation", "0",
                         name="default.exr")
    eye = np.linalg.inv(default.world_to_camera)[:3, 3]
    np.testing.assert_allclose((eye - centre) / np.linalg.norm(eye - centre), [0, 0, 1], atol=1e-6)


def test_look_at_keeps_working_straight_down_the_up_axis():
    view = look_at(np.array([0.0, 0.0, 5.0]), np.zeros(3), up=(0.0, 0.0, 1.0))
    np.testing.assert_allclose(view[:3, :3] @ view[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.isfinite(view).all()


# ---------------------------------------------------------------- --camera-from


def _write_blender_file(path, g, data_shift=(0, 0)):
    """A Blender-style multilayer EXR of G-buffer `g`: `ViewLayer.` passes (world-space normals,
    as Blender writes them) and worldToCamera/worldToNDC with OpenEXR's meaning."""
    world_to_camera, world_to_ndc = to_exr_matrices(g.world_to_camera, g.world_to_ndc)
    rotation = g.world_to_camera[:3, :3]
    world_normal = (g.normal.astype(np.float64) @ rotation).astype(np.float32)
    channels = {"ViewLayer.Depth.Z": np.where(g.coverage > 0, g.depth, np.float32(1e10)).astype(np.float32)}
    for axis, name in enumerate("XYZ"):
        channels[f"ViewLayer.Normal.{name}"] = np.ascontiguousarray(world_normal[..., axis])
    channels["ViewLayer.Combined.A"] = g.coverage.copy()
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "worldToCamera": np.ascontiguousarray(world_to_camera.T, dtype=np.float32),
              "worldToNDC": np.ascontiguousarray(world_to_ndc.T, dtype=np.float32)}
    OpenEXR.File(header, channels).write(str(path))
    return path


@pytest.mark.parametrize("flags", [
    ("--azimuth", "200", "--elevation", "35", "--fov", "55"),
    ("--projection", "orthographic", "--azimuth", "-20", "--elevation", "60", "--look-at", "0.1,0.4,0"),
], ids=["perspective", "orthographic"])
def test_camera_from_a_blender_file_lands_on_the_same_pixels(cli, tmp_path, flags):
    original, header = _render(cli, tmp_path, "spot", "--size", "96x72", *flags)
    blender = _write_blender_file(tmp_path / "blender.exr", original)
    again, again_header = _render(cli, tmp_path, "spot", "--camera-from", blender, name="again.exr")
    assert again.size == (96, 72)  # the file's display window
    assert 0.05 < original.coverage.mean() < 0.95
    np.testing.assert_array_equal(again.coverage, original.coverage)
    assert again_header["npr_post/projection"] == header["npr_post/projection"]
    np.testing.assert_allclose(again.world_to_camera, original.world_to_camera, atol=1e-5)
    rows = again.world_to_ndc @ np.linalg.inv(again.world_to_camera)
    expected = original.world_to_ndc @ np.linalg.inv(original.world_to_camera)
    np.testing.assert_allclose(rows[[0, 1, 3]], expected[[0, 1, 3]], atol=1e-5)
    # Depth and normals follow: the same surface seen from the same camera.
    both = (again.coverage > 0) & (original.coverage > 0)
    np.testing.assert_allclose(again.depth[both], original.depth[both], rtol=1e-4)
    # Twice the size with the same aspect: the same picture, finer.
    fine, _ = _render(cli, tmp_path, "spot", "--camera-from", blender, "--size", "192x144", name="fine.exr")
    coarse = fine.coverage.reshape(72, 2, 96, 2).mean(axis=(1, 3))
    assert np.mean(np.abs(coarse - original.coverage) > 0.5) < 0.01


def test_camera_from_keeps_another_tools_shifted_lens(cli, tmp_path, sphere):
    """A camera npr_post's own flags cannot make (Blender's lens shift: the axis off the image
    centre, near and far planes far from the mesh, w scaled by 3): the re-render's disk is the
    one cast from the foreign file's own matrices, up to a pixel at the rim."""
    width, height = 80, 60
    view = look_at(CENTRE + [0.6, 0.9, 3.2], CENTRE + [0.3, -0.2, 0.0])
    world_to_ndc = 3.0 * frustum(-0.35, 0.45, -0.2, 0.4, 1.0, 1000.0) @ view
    exr_camera, exr_ndc = to_exr_matrices(view, world_to_ndc)
    blender = tmp_path / "shifted.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                  "worldToCamera": np.ascontiguousarray(exr_camera.T, dtype=np.float32),
                  "worldToNDC": np.ascontiguousarray(exr_ndc.T, dtype=np.float32)},
                 {"ViewLayer.Depth.Z": np.full((height, width), 1e10, np.float32)}).write(str(blender))
    again, _ = _render(cli, tmp_path, sphere, "--camera-from", blender)
    assert again.size == (width, height)
    stored_camera = np.asarray(_header(blender)["worldToCamera"], np.float64).T
    stored_ndc = np.asarray(_header(blender)["worldToNDC"], np.float64).T
    file_camera, file_ndc = from_exr_matrices(stored_camera, stored_ndc)
    origin, direction = pixel_rays(file_camera, file_ndc, width, height)
    hit, _ = _sphere_hits(np.broadcast_to(origin, direction.shape), direction, CENTRE, RADIUS)
    assert 0.05 < hit.mean() < 0.9 and not hit[:, :width // 2].sum() == hit[:, width // 2:].sum()
    assert np.all(again.coverage[~grow(hit)] == 0)
    assert np.all(again.coverage[~grow(~hit)] == 1)
    # Depth: the ray-cast point's planar depth, through the facets' sag (as test_gbuffer).
    _, point = _sphere_hits(np.broadcast_to(origin, direction.shape), direction, CENTRE, RADIUS)
    depth = -(point @ file_camera[2, :3] + file_camera[2, 3])
    inner = hit & (again.coverage == 1) & ~grow(~hit, 3)
    assert (np.abs(again.depth[inner] - depth[inner]) / depth[inner]).max() < 1e-3


# ---------------------------------------------------------------- bad values


@pytest.fixture
def camera_files(tmp_path, cli):
    g, _ = _render(cli, tmp_path, "spot", "--size", "20x10", name="cam.exr")
    no_camera = tmp_path / "no_camera.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"Z": np.ones((4, 4), np.float32)}).write(str(no_camera))
    (tmp_path / "text.exr").write_text("not an EXR")
    exr_camera, exr_ndc = to_exr_matrices(g.world_to_camera, g.world_to_ndc)
    skewed = exr_ndc.copy()
    skewed[3] = [0.3, 0.0, 0.2, 1.0]  # w depends on x: neither perspective nor orthographic
    mirrored = exr_camera.copy()
    mirrored[0] *= -1  # orthonormal, but det −1: a reflection, not a rotation
    projective = exr_camera.copy()
    projective[3] = [0.0, 0.0, 0.1, 1.0]  # no longer a rotation and a translation
    for name, camera, ndc in (("scaled.exr", 2 * exr_camera, exr_ndc), ("skewed.exr", exr_camera, skewed),
                              ("mirrored.exr", mirrored, exr_ndc), ("projective.exr", projective, exr_ndc)):
        OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                      "worldToCamera": np.ascontiguousarray(camera.T, dtype=np.float32),
                      "worldToNDC": np.ascontiguousarray(ndc.T, dtype=np.float32)},
                     {"Z": np.ones((4, 4), np.float32)}).write(str(tmp_path / name))
    return tmp_path


@pytest.mark.parametrize("flags, fragment", [
    (("--projection", "fisheye"), "--projection"),
    (("--projection", "orthographic", "--ortho-height", "0"), "--ortho-height"),
    (("--projection", "orthographic", "--ortho-height", "nan"), "--ortho-height"),
    (("--projection", "orthographic", "--ortho-height", "inf"), "--ortho-height"),
    (("--projection", "orthographic", "--ortho-height", "-2"), "--ortho-height"),
    (("--ortho-height", "2"), "--ortho-height needs --projection orthographic"),
    (("--look-at", "1,2"), "--look-at"),
    (("--look-at", "nan,0,0"), "--look-at"),
    (("--look-at", "0,inf,0"), "--look-at"),
    (("--look-at", "1e300,0,0"), "--look-at"),
    (("--up", "0,0,0"), "--up"),
    (("--up", "0,nan,1"), "--up"),
    (("--up", "x,y,z"), "--up"),
    (("--camera-from", "{dir}/missing.exr"), "does not exist"),
    (("--camera-from", "{dir}"), "is a folder, not a file"),
    (("--camera-from", "/dev/null"), "is not a regular file"),
    (("--camera-from", "{dir}/text.exr"), "not an EXR"),
    (("--camera-from", "{dir}/no_camera.exr"), "worldToCamera"),
    (("--camera-from", "{dir}/scaled.exr"), "not a rigid camera"),
    (("--camera-from", "{dir}/mirrored.exr"), "not a rigid camera"),
    (("--camera-from", "{dir}/projective.exr"), "not a rigid camera"),
    (("--camera-from", "{dir}/skewed.exr"), "not a perspective or orthographic"),
    (("--camera-from", "{dir}/cam.exr", "--azimuth", "10"), "--azimuth"),
    (("--camera-from", "{dir}/cam.exr", "--projection", "orthographic"), "--projection"),
    (("--camera-from", "{dir}/cam.exr", "--size", "20x20"), "aspect"),
])
def test_bad_camera_values_exit_2_before_any_rendering(cli, camera_files, flags, fragment):
    out = camera_files / "bad.exr"
    args = [f.format(dir=camera_files) for f in flags]
    for command in (["render", "spot", "-o", out], ["stylize", "spot", "-p", "toon", "-o", camera_files / "b.png"]):
        code, _, err = cli(*command, *args)
        assert_one_line_error(code, err, 2, fragment)
    assert not out.exists() and not (camera_files / "b.png").exists()


def test_camera_flags_are_checked_before_the_gl_context(camera_files):
    """In a child process with no usable EGL device: a bad camera value is still exit 2, not 4."""
    from conftest import run_subprocess

    result = run_subprocess("render", "spot", "-o", camera_files / "x.exr", "--camera-from",
                            camera_files / "no_camera.exr", env={"NPR_POST_EGL_DEVICE": "999"})
    assert_one_line_error(result.returncode, result.stderr, 2, "worldToCamera")


def test_clip_planes_around_the_bounding_sphere():
    """depth ∓ 1.01 r around the sphere's centre; a perspective near plane stays in front of the
    eye (far · 1e-5), an orthographic one may lie behind it; a sphere wholly behind the eye
    gets valid planes. The eye's distance is radii times the given distance, from the target."""
    from npr_post.core.camera import clip_planes

    eye_at_origin = look_at((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))
    near, far = clip_planes(eye_at_origin, (0, 0, -5), 1.0, "perspective")
    assert (near, far) == pytest.approx((5 - 1.01, 5 + 1.01))
    near, far = clip_planes(eye_at_origin, (0, 0, -0.5), 1.0, "perspective")  # the eye inside the sphere
    assert near == pytest.approx(1.51e-5) and far == pytest.approx(1.51)
    assert clip_planes(eye_at_origin, (0, 0, -0.5), 1.0, "orthographic") == pytest.approx((-0.51, 1.51))
    assert clip_planes(eye_at_origin, (0, 0, 5), 1.0, "perspective") == (1e-3, 1.0)  # behind the eye
    camera = orbit_camera((0, 0, 0), 1.0, size=(64, 48), distance=2.0, target=(3.0, 0.0, 0.0))
    eye = np.linalg.inv(camera.world_to_camera)[:3, 3]
    assert np.linalg.norm(eye - (3.0, 0.0, 0.0)) == pytest.approx(2.0)
