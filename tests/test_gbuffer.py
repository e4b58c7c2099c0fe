"""The G-buffer pass against analytic answers computed from the file's own matrices."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import grow, pixel_rays, sphere_mesh, write_obj

from npr_post.core.gbuffer import BACKGROUND_DEPTH
from npr_post.io.gbuffer_file import read_gbuffer

WIDTH, HEIGHT = 161, 121  # odd and not square: catches transposed or off-by-one axes


def _render_file(cli, tmp_path, mesh_path, *flags):
    out = tmp_path / "out.exr"
    code, _, err = cli("render", mesh_path, "-o", out, "--size", f"{WIDTH}x{HEIGHT}", *flags)
    assert code == 0, err
    return read_gbuffer(out)


def _assert_background(g) -> None:
    off = g.coverage == 0
    assert off.any()
    assert np.all(g.depth[off] == BACKGROUND_DEPTH)
    for array in (g.normal, g.ndotl, g.uv, g.pref, g.id):
        assert np.all(array[off] == 0)
    for name, array in g.roles().items():
        assert np.isfinite(array).all(), name
    assert set(np.unique(g.coverage)) <= {0.0, 1.0}


def test_sphere_matches_ray_intersection(cli, tmp_path):
    centre, radius = np.array([0.8, -0.5, 1.5]), 0.7
    vertices, faces = sphere_mesh(centre, radius)
    write_obj(tmp_path / "sphere.obj", vertices, faces)  # no normals: computed smooth ones
    g = _render_file(cli, tmp_path, tmp_path / "sphere.obj", "--azimuth", "37", "--elevation", "-23",
                     "--light", "0.3,0.9,0.4")

    origin, direction = pixel_rays(g.world_to_camera, g.world_to_ndc, WIDTH, HEIGHT)
    # |o + t d − c|² = r²  →  t² + 2 b t + k = 0 with b = d·(o − c), k = |o − c|² − r²
    oc = origin - centre
    b = direction @ oc
    disc = b * b - (oc @ oc - radius**2)
    hit = disc > 0
    t = -b - np.sqrt(np.where(hit, disc, 0))
    point = origin + t[..., None] * direction
    rotation = g.world_to_camera[:3, :3]
    normal = ((point - centre) / radius) @ rotation.T
    point_cam = point @ rotation.T + g.world_to_camera[:3, 3]
    facing = -np.einsum("hwc,hwc->hw", direction, (point - centre) / radius)

    # Coverage: the analytic disk, up to one pixel at its rim.
    assert np.all(g.coverage[~grow(hit)] == 0)
    assert np.all(g.coverage[~grow(~hit)] == 1)

    inner = hit & (facing > 0.25) & (g.coverage == 1)  # away from the grazing rim
    assert inner.sum() > 0.3 * hit.sum()
    depth_error = np.abs(g.depth[inner] - (-point_cam[inner, 2])) / -point_cam[inner, 2]
    assert depth_error.max() < 1e-3
    cos = np.clip(np.einsum("nc,nc->n", g.normal[inner], normal[inner]), -1, 1)
    assert np.degrees(np.arccos(cos)).max() < 1.0
    assert np.abs(np.linalg.norm(g.normal[g.coverage == 1], axis=-1) - 1).max() < 1e-5
    light = g.light / np.linalg.norm(g.light)
    assert np.allclose(light, np.array([0.3, 0.9, 0.4]) / np.linalg.norm([0.3, 0.9, 0.4]), atol=1e-6)
    covered = g.coverage == 1
    assert np.abs(g.ndotl[covered] - g.normal[covered] @ light).max() < 1e-4
    # Pref is the object-space point (one object, no transform: the world point).
    assert np.abs(g.pref[inner] - point[inner]).max() < 2e-3 * radius
    assert np.all(g.id[covered] == 1)
    _assert_background(g)


def test_plane_seen_obliquely(cli, tmp_path):
    # The plane y = 0.3 + 0.2 x over x, z ∈ [−1, 1], two triangles, no normals.
    corners = np.array([[-1, 0.1, -1], [1, 0.5, -1], [1, 0.5, 1], [-1, 0.1, 1]], dtype=float)
    write_obj(tmp_path / "plane.obj", corners, [[0, 2, 1], [0, 3, 2]])
    g = _render_file(cli, tmp_path, tmp_path / "plane.obj", "--azimuth", "-25", "--elevation", "40",
                     "--distance", "2.2")

    origin, direction = pixel_rays(g.world_to_camera, g.world_to_ndc, WIDTH, HEIGHT)
    plane_normal = np.array([-0.2, 1.0, 0.0]) / np.linalg.norm([-0.2, 1.0, 0.0])
    # n·(o + t d − p0) = 0 with p0 = (0, 0.3, 0)
    t = -((origin - [0, 0.3, 0]) @ plane_normal) / (direction @ plane_normal)
    point = origin + t[..., None] * direction
    inside = (np.abs(point[..., 0]) <= 1) & (np.abs(point[..., 2]) <= 1) & (t > 0)
    point_cam = point @ g.world_to_camera[:3, :3].T + g.world_to_camera[:3, 3]

    assert np.all(g.coverage[~grow(inside)] == 0)
    assert np.all(g.coverage[~grow(~inside)] == 1)
    inner = inside & ~grow(~inside) & (g.coverage == 1)
    assert np.abs(g.depth[inner] / -point_cam[inner, 2] - 1).max() < 1e-4
    expected_normal = g.world_to_camera[:3, :3] @ plane_normal
    expected_normal *= np.sign(expected_normal @ -point_cam[inner][0])  # the side facing the camera
    cos = g.normal[inner] @ expected_normal
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.1
    assert np.abs(g.ndotl[inner] - g.normal[inner] @ g.light).max() < 1e-4
    assert g.uv_source.startswith("planar_")
    _assert_background(g)


def test_back_faces_of_open_meshes_face_the_camera(cli, tmp_path):
    # Triangles wound away from the camera still get normals toward it (two-sided).
    corners = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], dtype=float)
    write_obj(tmp_path / "down.obj", corners, [[0, 1, 2], [0, 2, 3]])  # normal −Y
    g = _render_file(cli, tmp_path, tmp_path / "down.obj", "--elevation", "50")
    covered = g.coverage == 1
    assert covered.sum() > 1000
    _, direction = pixel_rays(g.world_to_camera, g.world_to_ndc, WIDTH, HEIGHT)
    toward_camera = -direction @ g.world_to_camera[:3, :3].T
    assert np.all(np.einsum("nc,nc->n", g.normal[covered], toward_camera[covered]) > 0)


def test_file_matrices_have_openexrs_meaning(ctx, tmp_path):
    """OpenEXR (ImfStandardAttributes.h): Imath row vectors, p' = p · M; camera space is
    left-handed with +z the viewing direction; NDC (0, 0) is the display window's upper
    left and (1, 1) its lower right."""
    import OpenEXR

    from npr_post import load_mesh, orbit_camera, render_gbuffer, write_gbuffer

    mesh = load_mesh("spot")
    camera = orbit_camera(*mesh.bounding_sphere(), size=(96, 80), azimuth=215)
    g = render_gbuffer(mesh, camera)
    write_gbuffer(g, tmp_path / "spot.exr")
    header = OpenEXR.File(str(tmp_path / "spot.exr"), header_only=True).header()
    world_to_camera = np.asarray(header["worldToCamera"], dtype=np.float64)
    world_to_ndc = np.asarray(header["worldToNDC"], dtype=np.float64)
    covered = g.coverage == 1
    # For spot (one object, no transform) Pref is the world point.
    homogeneous = np.concatenate([g.pref[covered], np.ones((covered.sum(), 1))], axis=1)
    camera_points = homogeneous @ world_to_camera
    assert np.abs(camera_points[:, 2] / g.depth[covered] - 1).max() < 1e-4  # +z forward: z = depth
    clip = homogeneous @ world_to_ndc
    ndc = clip[:, :2] / clip[:, 3:]
    rows, cols = np.nonzero(covered)
    assert np.abs(ndc[:, 0] * 96 - (cols + 0.5)).max() < 0.01 * 96
    assert np.abs(ndc[:, 1] * 80 - (rows + 0.5)).max() < 0.01 * 80  # y down from the top


def test_exr_round_trip_is_bit_exact_and_follows_spec(ctx, tmp_path):
    import OpenEXR

    from npr_post import load_mesh, orbit_camera, read_gbuffer, render_gbuffer, write_gbuffer

    mesh = load_mesh("spot")
    g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(73, 51), azimuth=200))
    path = write_gbuffer(g, tmp_path / "g.exr")
    back = read_gbuffer(path)
    for name, array in g.channels().items():
        np.testing.assert_array_equal(back.channels()[name], array, err_msg=name)
    np.testing.assert_allclose(back.world_to_camera, g.world_to_camera, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(back.world_to_ndc, g.world_to_ndc, rtol=1e-6, atol=1e-6)

    exr = OpenEXR.File(str(path), separate_channels=True)
    assert len(exr.parts) == 1
    header = exr.header()
    assert header["compression"] == OpenEXR.ZIP_COMPRESSION
    assert header["type"] == OpenEXR.scanlineimage
    assert header["npr_post/depth"] == "planar"
    assert header["npr_post/normalSpace"] == "camera"
    assert header["npr_post/uvSource"] == "mesh"
    assert header["npr_post/albedoSource"] == "texture"  # spot's own texture
    assert np.asarray(header["npr_post/light"]).dtype == np.float32
    assert np.asarray(header["worldToCamera"]).dtype == np.float32  # M44f
    names = {c.name for c in header["channels"]}
    assert names == {"A", "Z", "N.X", "N.Y", "N.Z", "NdotL", "UV.U", "UV.V", "Pref.X", "Pref.Y", "Pref.Z", "id",
                     "silhouette", "silhouetteProximity", "albedo.R", "albedo.G", "albedo.B"}
    for channel in exr.channels().values():
        assert channel.type() == OpenEXR.FLOAT


@pytest.mark.parametrize("compression", ["none", "rle", "zips", "piz"])
def test_other_lossless_compressions_round_trip(ctx, tmp_path, compression):
    from npr_post import load_mesh, orbit_camera, read_gbuffer, render_gbuffer, write_gbuffer

    mesh = load_mesh("spot")
    g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(40, 30)))
    back = read_gbuffer(write_gbuffer(g, tmp_path / "g.exr", compression=compression))
    for name, array in g.channels().items():
        np.testing.assert_array_equal(back.channels()[name], array, err_msg=name)


# SPEC §2's background values, channel by channel (Z's is Blender's sentinel).
BACKGROUND = {"Z": BACKGROUND_DEPTH}


def test_autocrop_stores_the_foreground_box_and_reads_back_bit_for_bit(ctx, tmp_path):
    """write_gbuffer(autocrop=True): the data window is the smallest box outside which every
    channel holds its background (found here with numpy from the full-window file), the
    display window is the image; reading it back gives the full file's G-buffer bit for bit."""
    import OpenEXR

    from npr_post import load_mesh, orbit_camera, read_gbuffer, render_gbuffer, write_gbuffer

    mesh = load_mesh("spot")
    centre, radius = mesh.bounding_sphere()
    g = render_gbuffer(mesh, orbit_camera(centre, radius * 2.5, size=(200, 150), azimuth=30))
    full = read_gbuffer(write_gbuffer(g, tmp_path / "full.exr"))
    cropped_path = write_gbuffer(g, tmp_path / "crop.exr", autocrop=True)

    foreground = np.zeros((150, 200), bool)
    for name, array in full.channels().items():
        foreground |= array != BACKGROUND.get(name, 0.0)
    rows, columns = np.nonzero(foreground)
    box = (columns.min(), rows.min(), columns.max(), rows.max())
    assert 0 < box[0] and box[2] < 199 and 0 < box[1] and box[3] < 149, box  # a margin the crop removes
    header = OpenEXR.File(str(cropped_path), separate_channels=True, header_only=True).header()
    assert tuple(map(int, np.concatenate(header["dataWindow"]))) == tuple(map(int, box))
    assert tuple(map(int, np.concatenate(header["displayWindow"]))) == (0, 0, 199, 149)

    back = read_gbuffer(cropped_path)
    assert back.size == full.size
    for name, array in full.channels().items():
        np.testing.assert_array_equal(back.channels()[name].view(np.uint32), array.view(np.uint32), err_msg=name)


def test_an_autocropped_file_says_where_its_foreground_is_until_a_role_changes(ctx, tmp_path):
    """GBuffer.known_foreground: the data window of an autocropped file of ours (the upload
    then searches only it for the bbox); unknown for a full file, and once a role is replaced."""
    from npr_post import load_mesh, orbit_camera, read_gbuffer, render_gbuffer, write_gbuffer
    from npr_post.gpu.stylizer import relight

    mesh = load_mesh("spot")
    centre, radius = mesh.bounding_sphere()
    g = render_gbuffer(mesh, orbit_camera(centre, radius * 2.5, size=(200, 150), azimuth=30))
    assert read_gbuffer(write_gbuffer(g, tmp_path / "full.exr")).known_foreground() is None
    cropped = read_gbuffer(write_gbuffer(g, tmp_path / "crop.exr", autocrop=True))
    import OpenEXR

    header = OpenEXR.File(str(tmp_path / "crop.exr"), separate_channels=True, header_only=True).header()
    assert cropped.known_foreground() == tuple(map(int, np.concatenate(header["dataWindow"])))
    assert relight(cropped, (0.0, 1.0, 0.0)).known_foreground() is None
    cropped.silhouette = cropped.silhouette.copy()
    assert cropped.known_foreground() is None


def test_autocrop_of_an_empty_frame_keeps_one_background_texel(ctx, tmp_path):
    """Nothing in view: EXR has no empty data window, so one texel (the top-left) is stored."""
    import OpenEXR

    from npr_post import load_mesh, orbit_camera, read_gbuffer, render_gbuffer, write_gbuffer

    mesh = load_mesh("spot")
    centre, radius = mesh.bounding_sphere()
    g = render_gbuffer(mesh, orbit_camera(centre + np.array([50.0 * radius, 0.0, 0.0]), radius, size=(30, 20)))
    assert not g.coverage.any()
    path = write_gbuffer(g, tmp_path / "empty.exr", autocrop=True)
    header = OpenEXR.File(str(path), separate_channels=True, header_only=True).header()
    assert tuple(map(int, np.concatenate(header["dataWindow"]))) == (0, 0, 0, 0)
    back = read_gbuffer(path)
    for name, array in g.channels().items():
        np.testing.assert_array_equal(back.channels()[name], np.full((20, 30), BACKGROUND.get(name, 0.0)), err_msg=name)


def test_a_second_render_leaves_the_first_gbuffer_alone(device):
    """A rendered G-buffer belongs to its caller until released: rendering another view
    must not overwrite it, and released targets are handed out again."""
    from npr_post import load_mesh, orbit_camera
    from npr_post.gpu.stylizer import Stylizer

    mesh = load_mesh("spot")
    stylizer = Stylizer(device)
    first = stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(32, 32)))
    before = stylizer.read(first)
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(32, 32), azimuth=90)) as second:
        other = stylizer.read(second)
        assert not np.array_equal(before.normal, other.normal)  # a different view really was drawn
        after = stylizer.read(first)
        for role in ("coverage", "depth", "normal", "ndotl", "uv", "pref", "id"):
            np.testing.assert_array_equal(getattr(after, role), getattr(before, role), err_msg=role)
    first.release()
    created = device.pool.created
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(32, 32), azimuth=45)):
        assert device.pool.created == created  # the released targets came back
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(48, 40))) as bigger:
        assert bigger.size == (48, 40)


def test_the_pass_names_every_texture_it_takes(device):
    """GBufferPass.keys lists what a render takes (render reserves them while the mesh loads):
    a render after the pool reserved them allocates nothing, and a render on a size the pool has
    never seen allocates exactly as many (render_gbuffer: silhouette, proximity, albedo)."""
    from npr_post import load_mesh, orbit_camera
    from npr_post.gpu.stylizer import render_gbuffer

    mesh = load_mesh("spot")
    pool = device.pool
    before = pool.created
    render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(45, 27)), device=device)
    made = pool.created - before
    keys = device.gbuffer_pass.keys(silhouette=True, proximity=True, albedo=True)
    pool.reserve((47, 27), keys)
    assert pool.created - before - made == len(keys) == made
    reserved = pool.created
    render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(47, 27)), device=device)
    assert pool.created == reserved
