"""Albedo (SPEC §2): the mesh's texture, else its material's colour, else its vertex colours,
else 0.8 grey — read only from inside the mesh's own folder tree."""

from __future__ import annotations

import sys

import cv2
import numpy as np
import pytest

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


OPENED: list[str] = []  # every file Python opens from here on (an audit hook cannot be removed)
sys.addaudithook(lambda event, args: OPENED.append(str(args[0])) if event == "open" and args else None)


@pytest.mark.parametrize("reference", ["../../secret.png", "ABSOLUTE", "sub/../../secret.png"])
def test_a_texture_outside_the_mesh_folder_is_never_opened(tmp_path, caplog, reference):
    secret = tmp_path / "secret.png"
    cv2.imwrite(str(secret), np.full((2, 2, 3), 255, np.uint8))
    folder = tmp_path / "a" / "b"
    folder.mkdir(parents=True)
    if reference == "ABSOLUTE":
        reference = str(secret)
    OPENED.clear()
    mesh = load_mesh(_quad_obj(folder, f"newmtl paint\nmap_Kd {reference}\n"))
    assert not any("secret" in path for path in OPENED), OPENED
    assert mesh.albedo_source == "default"  # the texture is refused: the default grey
    np.testing.assert_allclose(mesh.albedo, 0.8)
    assert any("outside its folder" in record.getMessage() for record in caplog.records)
