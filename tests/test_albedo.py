"""Albedo (SPEC §2): the mesh's texture, else its material's colour, else its vertex colours,
else 0.8 grey — read only from inside the mesh's own folder tree."""

from __future__ import annotations

import sys

import cv2
import numpy as np
import pytest
from helpers import box_and_ball_gltf

from npr_post.io.mesh import load_mesh


def _quad_obj(folder, mtl_text=None, texture=None, name="quad"):
    """A unit quad with UVs (v up, OBJ's convention) and optionally a material library."""
    lines = ([f"mtllib {name}.mtl"] if mtl_text is not None else []) + [
        "v 0 0 0", "v 1 0 0", "v 1 1 0", "v 0 1 0",
        "vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1",
        "usemtl paint", "f 1/1 2/2 3/3", "f 1/1 3/3 4/4"]
    (folder / f"{name}.obj").write_text("\n".join(lines) + "\n")
    if mtl_text is not None:
        (folder / f"{name}.mtl").write_text(mtl_text)
    if texture is not None:
        cv2.imwrite(str(folder / texture[0]), texture[1])
    return folder / f"{name}.obj"


def test_spot_uses_its_own_texture():
    mesh = load_mesh("spot")
    assert mesh.albedo_source == "texture"
    assert len(mesh.textures) == 1 and mesh.textures[0].shape == (1024, 1024, 4)
    assert mesh.object_texture == [0]
    np.testing.assert_array_equal(mesh.albedo, 1.0)  # Kd 1 1 1: the texture alone


def test_material_colour_without_a_texture(tmp_path):
    mesh = load_mesh(_quad_obj(tmp_path, "newmtl paint\nKd 0.2 0.5 0.7\n"))
    assert mesh.albedo_source == "material" and mesh.textures == []
    np.testing.assert_allclose(mesh.albedo, np.broadcast_to([0.2, 0.5, 0.7], mesh.albedo.shape), atol=1e-6)


def test_texture_times_material_colour(tmp_path):
    image = np.zeros((4, 8, 3), np.uint8)
    image[:, :, 2] = 255  # BGR: red
    mesh = load_mesh(_quad_obj(tmp_path, "newmtl paint\nKd 0.5 0.5 0.5\nmap_Kd -bm 1 red.png\n", ("red.png", image)))
    assert mesh.albedo_source == "texture"
    assert mesh.textures[0].shape == (4, 8, 4)
    np.testing.assert_array_equal(mesh.textures[0][0, 0], [255, 0, 0, 255])  # RGBA
    np.testing.assert_allclose(mesh.albedo, 0.5)


def test_a_16_bit_texture_is_rounded_to_8_bits(tmp_path):
    """A 16-bit PNG texture becomes 8-bit codes by rounding c · 255 / 65535 = c / 257: 32768 →
    127.502 → 128, 16577 → 64.502 → 65, 65535 → 255, 0 → 0 (truncating gives 127 and 64)."""
    image = np.zeros((1, 4, 3), np.uint16)  # BGR
    image[0, :, 2] = [32768, 16577, 65535, 0]  # red
    image[0, :, 1] = 65535
    mesh = load_mesh(_quad_obj(tmp_path, "newmtl paint\nKd 1 1 1\nmap_Kd deep.png\n", ("deep.png", image)))
    assert mesh.textures[0].dtype == np.uint8
    np.testing.assert_array_equal(mesh.textures[0][0], [[128, 255, 0, 255], [65, 255, 0, 255], [255, 255, 0, 255],
                                                         [0, 255, 0, 255]])


def test_vertex_colours_are_decoded_from_srgb(tmp_path):
    ply = tmp_path / "c.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                   "property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\n"
                   "property list uchar int vertex_indices\nend_header\n"
                   "0 0 0 255 0 0\n1 0 0 0 188 0\n0 1 0 0 0 0\n3 0 1 2\n")
    mesh = load_mesh(ply)
    assert mesh.albedo_source == "vertex"
    # sRGB 188/255 is linear 0.5 (IEC 61966-2-1), 255 is 1
    np.testing.assert_allclose(sorted(mesh.albedo.max(axis=1)), [0.0, 0.5, 1.0], atol=3e-3)


def test_no_material_is_the_default_grey(tmp_path):
    mesh = load_mesh(_quad_obj(tmp_path))
    assert mesh.albedo_source == "default"
    np.testing.assert_allclose(mesh.albedo, 0.8)


def test_a_gltf_base_color_factor_is_the_linear_albedo_and_the_scene_takes_its_strongest_source(tmp_path):
    """glTF's baseColorFactor is linear (no sRGB decoding); trimesh holds it as 8-bit, so
    (0.5, 0.25, 1) comes back within 1/255. The uncoloured ball keeps the default 0.8 grey, and the
    scene's albedo source is the strongest of its objects': material over default."""
    import trimesh

    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    material = trimesh.visual.material.PBRMaterial(baseColorFactor=[0.5, 0.25, 1.0, 1.0])
    box.visual = trimesh.visual.TextureVisuals(material=material)
    box_and_ball_gltf(tmp_path / "two.glb", box)
    mesh = load_mesh(tmp_path / "two.glb")
    assert mesh.albedo_source == "material"
    for name, colour in (("box", [0.5, 0.25, 1.0]), ("ball", [0.8, 0.8, 0.8])):
        mine = mesh.object_id == mesh.object_names.index(name) + 1
        np.testing.assert_allclose(mesh.albedo[mine], np.broadcast_to(colour, (mine.sum(), 3)), atol=1 / 255,
                                   err_msg=name)


OPENED: list[str] = []  # the files Python opens while WATCHING is set (an audit hook cannot be removed)
WATCHING = [False]
sys.addaudithook(lambda event, args: OPENED.append(str(args[0]))
                 if WATCHING[0] and event == "open" and args else None)


@pytest.mark.parametrize("reference", ["../../secret.png", "ABSOLUTE", "sub/../../secret.png"])
def test_a_texture_outside_the_mesh_folder_is_never_opened(tmp_path, caplog, reference):
    secret = tmp_path / "secret.png"
    cv2.imwrite(str(secret), np.full((2, 2, 3), 255, np.uint8))
    folder = tmp_path / "a" / "b"
    folder.mkdir(parents=True)
    if reference == "ABSOLUTE":
        reference = str(secret)
    obj = _quad_obj(folder, f"newmtl paint\nmap_Kd {reference}\n")
    OPENED.clear()
    WATCHING[0] = True
    try:
        mesh = load_mesh(obj)
    finally:
        WATCHING[0] = False
    assert not any("secret" in path for path in OPENED), OPENED
    assert mesh.albedo_source == "default"  # the texture is refused: the default grey
    np.testing.assert_allclose(mesh.albedo, 0.8)
    assert any("outside its folder" in record.getMessage() for record in caplog.records)


# ------------------------------------------------------------------ the albedo pass on the GPU

def _render(device, mesh, size=(96, 96), **camera):
    from npr_post import Stylizer, orbit_camera

    stylizer = Stylizer(device)
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=size, **camera), albedo=True) as gpu:
        return stylizer.read(gpu)


def test_the_gbuffer_albedo_is_the_material_colour_where_covered(device, tmp_path):
    mesh = load_mesh(_quad_obj(tmp_path, "newmtl paint\nKd 0.2 0.5 0.7\n"))
    g = _render(device, mesh, azimuth=0, elevation=0)
    covered = g.coverage > 0
    assert covered.mean() > 0.2
    np.testing.assert_allclose(g.albedo[covered], np.broadcast_to([0.2, 0.5, 0.7], (covered.sum(), 3)), atol=1e-6)
    assert (g.albedo[~covered] == 0).all()
    assert g.albedo_source == "material"


def test_a_minified_texture_is_filtered_not_aliased(device, tmp_path):
    """A 512² one-texel checkerboard seen at 24²: mip-mapping averages it to its mean (linear
    0.5 of sRGB 0 and 255); point sampling would show 0s and 1s."""
    checker = (np.indices((512, 512)).sum(axis=0) % 2 * 255).astype(np.uint8)
    image = np.repeat(checker[..., None], 3, axis=-1)
    mesh = load_mesh(_quad_obj(tmp_path, "newmtl paint\nKd 1 1 1\nmap_Kd checker.png\n", ("checker.png", image)))
    g = _render(device, mesh, size=(24, 24), azimuth=0, elevation=0)
    inside = g.coverage > 0
    inside &= np.roll(inside, 2, 0) & np.roll(inside, -2, 0) & np.roll(inside, 2, 1) & np.roll(inside, -2, 1)
    values = g.albedo[inside]
    assert inside.sum() > 50
    assert abs(values.mean() - 0.5) < 0.05 and values.std() < 0.05


def test_spot_through_comic_textured_follows_its_texture(device):
    """The output's chroma, per lit pixel, against spot's texture sampled at the G-buffer's UVs
    (numpy, nearest texel, sRGB decoded): correlation ≥ 0.9."""
    from npr_post import Stylizer, load_pipeline, orbit_camera

    mesh = load_mesh("spot")
    stylizer = Stylizer(device)
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(256, 256), azimuth=215),
                         silhouette_width="2", albedo=True) as gpu:
        color = stylizer.run(load_pipeline("comic_textured"), gpu, names={"color", "edges"})
        g = stylizer.read(gpu)
    texture = mesh.textures[0][..., :3].astype(np.float64) / 255
    texture = np.where(texture <= 0.04045, texture / 12.92, ((texture + 0.055) / 1.055) ** 2.4)
    h, w = texture.shape[:2]
    lit = (g.coverage > 0) & (g.ndotl > 0.3) & (color["edges"] < 0.01)
    u, v = g.uv[lit, 0], g.uv[lit, 1]
    sampled = texture[np.clip(((1 - v) * h).astype(int), 0, h - 1), np.clip((u * w).astype(int), 0, w - 1)]
    out = color["color"][lit][:, :3] / color["color"][lit][:, 3:]

    def chroma(rgb):
        return rgb / np.maximum(rgb.sum(axis=1, keepdims=True), 1e-6)

    a, b = chroma(out), chroma(sampled)
    correlation = min(np.corrcoef(a[:, c], b[:, c])[0, 1] for c in (0, 2))
    assert lit.sum() > 5000 and correlation >= 0.9, correlation


def test_render_writes_the_albedo_and_its_source(cli, tmp_path):
    from npr_post.io.gbuffer_file import read_gbuffer

    code, _, err = cli("render", "spot", "-o", tmp_path / "s.exr", "--size", "48x48")
    assert code == 0, err
    g = read_gbuffer(tmp_path / "s.exr")
    assert g.albedo_source == "texture" and g.albedo.shape == (48, 48, 3)
    assert g.albedo[g.coverage > 0].mean() > 0.3 and (g.albedo[g.coverage == 0] == 0).all()
