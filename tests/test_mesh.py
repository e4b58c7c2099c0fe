"""Mesh loading: formats, scenes, repairs and the generated UV mapping (no GPU)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from helpers import box_and_ball_gltf, write_obj

from npr_post.io.mesh import load_mesh, mesh_from_arrays

def test_quads_are_triangulated(tmp_path):
    (tmp_path / "quad.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    mesh = load_mesh(tmp_path / "quad.obj")
    assert mesh.triangle_count == 2
    assert np.allclose(np.abs(mesh.normals[:, 2]), 1)


def test_smooth_normals_are_angle_weighted():
    # A cube corner at the origin: faces x=0, y=0, z=0, the z=0 one split into two
    # triangles at the corner. Angle weighting gives (1,1,1)/√3 whatever the split;
    # weighting by face count or area would lean toward the split face.
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]], float)
    faces = np.array([
        [0, 2, 4], [0, 4, 1],  # z = 0 (split: 45° + 45° at the corner)
        [0, 3, 5], [0, 5, 2],  # x = 0
        [0, 1, 6], [0, 6, 3],  # y = 0
    ])
    mesh = mesh_from_arrays(vertices, faces)
    corner = mesh.normals[0]
    assert np.allclose(np.abs(corner), 1 / np.sqrt(3), atol=1e-6)


def test_uv_seams_do_not_crease_normals(tmp_path):
    # Two copies of the shared vertex (split by a UV seam) get the same normal.
    sphere = trimesh.creation.icosphere(2)
    vertices = np.concatenate([sphere.vertices, sphere.vertices[:1]])
    faces = sphere.faces.copy()
    first = np.nonzero((faces == 0).any(axis=1))[0][:2]
    faces[first] = np.where(faces[first] == 0, len(vertices) - 1, faces[first])
    mesh = mesh_from_arrays(vertices, faces)
    assert np.allclose(mesh.normals[0], mesh.normals[-1], atol=1e-6)


def test_file_normals_are_kept(tmp_path):
    normals = np.tile([[0.0, 0.6, 0.8]], (4, 1))
    write_obj(tmp_path / "n.obj", [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]], normals)
    mesh = load_mesh(tmp_path / "n.obj")
    assert np.allclose(mesh.normals, normals[0], atol=1e-6)


def test_generated_uvs_are_planar_and_documented(tmp_path):
    box = trimesh.creation.box(extents=(4.0, 1.0, 2.0))
    mesh = mesh_from_arrays(box.vertices - box.vertices.min(axis=0), box.faces)
    assert mesh.uv_source == "planar_xz"  # longest axis x, then z
    assert np.allclose(mesh.uvs[:, 0], mesh.positions[:, 0] / 4.0)
    assert np.allclose(mesh.uvs[:, 1], mesh.positions[:, 2] / 4.0)


def test_mesh_uvs_are_used(tmp_path):
    (tmp_path / "uv.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0.1 0.2\nvt 0.3 0.4\nvt 0.5 0.6\n"
                                     "f 1/1 2/2 3/3\n")
    mesh = load_mesh(tmp_path / "uv.obj")
    assert mesh.uv_source == "mesh"
    assert np.allclose(sorted(mesh.uvs[:, 0]), [0.1, 0.3, 0.5], atol=1e-6)


def test_unused_vertices_do_not_move_the_framing(tmp_path):
    (tmp_path / "u.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1000 1000 1000\nf 1 2 3\n")
    centre, radius = load_mesh(tmp_path / "u.obj").bounding_sphere()
    assert np.allclose(centre, [0.5, 0.5, 0]) and radius < 1


def test_degenerate_faces_among_good_ones_are_dropped_and_counted(tmp_path, caplog):
    (tmp_path / "d.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\nf 1 1 3\n")
    with caplog.at_level("WARNING", logger="npr_post"):
        mesh = load_mesh(tmp_path / "d.obj")
    assert mesh.triangle_count == 1 and mesh.dropped_faces == 2
    assert "dropped 2 degenerate faces" in caplog.text


def test_a_thin_triangle_is_not_degenerate():
    """A sliver 1e-7 as tall as it is long is a real (if thin) triangle, its doubled area 1e-7
    of its longest edge squared where the noise floor is 1e-12: kept, beside a collinear one
    that goes."""
    vertices = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 1e-7, 0.0], [2.0, 0.0, 0.0]]
    mesh = mesh_from_arrays(vertices, [[0, 1, 2], [0, 1, 3]])
    assert mesh.triangle_count == 1 and mesh.dropped_faces == 1
    assert mesh.positions[mesh.faces[0]][:, 1].max() == np.float32(1e-7)


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".glb", ".off"])
def test_other_formats_load(tmp_path, suffix):
    box = trimesh.creation.box(extents=(1, 2, 3))
    box.export(tmp_path / f"box{suffix}")
    mesh = load_mesh(tmp_path / f"box{suffix}")
    assert mesh.triangle_count == 12
    assert np.allclose(mesh.positions.max(axis=0) - mesh.positions.min(axis=0), (1, 2, 3), atol=1e-5)


def test_multi_object_scene_gets_ids_and_object_space_pref(tmp_path):
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box(extents=(1, 1, 1)), node_name="left",
                       transform=trimesh.transformations.translation_matrix([-2, 0, 0]))
    scene.add_geometry(trimesh.creation.icosphere(1), node_name="right",
                       transform=trimesh.transformations.translation_matrix([2, 0, 0]))
    scene.export(tmp_path / "two.glb")
    mesh = load_mesh(tmp_path / "two.glb")
    assert sorted(np.unique(mesh.object_id)) == [1.0, 2.0]
    for index in (1.0, 2.0):
        mine = mesh.object_id == index
        # World positions carry the node transform; rest positions do not.
        assert np.allclose(np.abs(mesh.positions[mine].mean(axis=0)[0]), 2, atol=0.05)
        assert np.allclose(mesh.rest[mine].mean(axis=0), 0, atol=0.05)
    assert len(mesh.object_names) == 2


def test_crease_angle_keeps_hard_edges_sharp_and_smooth_parts_smooth():
    box = trimesh.creation.box(extents=(1, 1, 1))
    smooth = mesh_from_arrays(box.vertices, box.faces)
    creased = mesh_from_arrays(box.vertices, box.faces, crease_angle=30.0)
    assert len(smooth.positions) == 8 and np.allclose(np.abs(smooth.normals), 1 / np.sqrt(3), atol=1e-6)
    assert len(creased.positions) == 24  # each corner once per face direction
    assert np.allclose(np.sort(np.abs(creased.normals), axis=1), [0, 0, 1], atol=1e-6)
    # Face normals of every triangle agree with its corners' normals.
    tri = creased.positions[creased.faces]
    face = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    face /= np.linalg.norm(face, axis=1, keepdims=True)
    assert np.allclose(np.einsum("fc,fvc->fv", face, creased.normals[creased.faces]), 1, atol=1e-6)
    sphere = trimesh.creation.icosphere(3)
    assert len(mesh_from_arrays(sphere.vertices, sphere.faces, crease_angle=30.0).positions) == len(sphere.vertices)


def test_mirroring_nodes_keep_front_faces_in_front(tmp_path):
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.icosphere(2), node_name="mirrored",
                       transform=np.diag([-1.0, 1.0, 1.0, 1.0]))
    scene.export(tmp_path / "mirror.glb")
    mesh = load_mesh(tmp_path / "mirror.glb")
    tri = mesh.positions[mesh.faces].astype(np.float64)
    outward = np.einsum("fc,fc->f", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), tri.mean(axis=1))
    assert (outward > 0).all()  # counter-clockwise seen from outside, as unmirrored


def test_vertex_normals_that_cancel_take_a_face_normal():
    # Two coincident triangles wound opposite ways: their normals cancel at every vertex.
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    mesh = mesh_from_arrays(vertices, [[0, 1, 2], [0, 2, 1]])
    assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1)
    assert np.allclose(np.abs(mesh.normals[:, 2]), 1)


def test_crease_angle_refuses_meshes_that_would_exhaust_memory(monkeypatch):
    import npr_post.io.mesh as mesh_module
    from npr_post.core.errors import InputError

    monkeypatch.setattr(mesh_module, "MAX_CREASE_PAIRS", 100)
    sphere = trimesh.creation.icosphere(2)
    with pytest.raises(InputError, match="leave --crease-angle out"):
        mesh_from_arrays(sphere.vertices, sphere.faces, crease_angle=30.0)


@pytest.mark.parametrize("faces,vertex,message", [
    ([[0, 1, 3]], None, "face index 3 outside its 3 vertices"),  # one past the last vertex
    ([[0, 1, 2]], [1e19, 0.0, 0.0], "rescale the mesh"),  # beyond 1e18: float32 squares overflow
])
def test_a_face_one_past_the_last_vertex_or_a_vast_coordinate_is_an_input_error(faces, vertex, message):
    from npr_post.core.errors import InputError

    vertices = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], vertex or [0.0, 1.0, 0.0]]
    with pytest.raises(InputError, match=message):
        mesh_from_arrays(vertices, faces)


def test_file_normals_follow_a_non_uniform_node_scale(tmp_path):
    """Normals transform by the inverse transpose: the plane x + y = 1 with file normals
    (1, 1, 0)/√2, stretched ×2 along x by its node, is the plane x/2 + y = 1, whose unit normal
    (from the world triangle's own edges) is (1, 2, 0)/√5 — not (2, 1, 0)/√5, the normals
    stretched with the positions."""
    vertices = np.array([[1, 0, 0], [0, 1, 0], [0, 1, 1], [1, 0, 1]], float)
    normals = np.tile([[1.0, 1.0, 0.0]], (4, 1)) / np.sqrt(2)
    quad = trimesh.Trimesh(vertices, [[0, 1, 2], [0, 2, 3]], vertex_normals=normals, process=False)
    scene = trimesh.Scene()
    scene.add_geometry(quad, node_name="slant", transform=np.diag([2.0, 1.0, 1.0, 1.0]))
    scene.export(tmp_path / "slant.glb")
    mesh = load_mesh(tmp_path / "slant.glb")
    tri = mesh.positions[mesh.faces[0]].astype(np.float64)
    face = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    face /= np.linalg.norm(face) * np.sign(face @ [1.0, 1.0, 0.0])
    np.testing.assert_allclose(face, np.array([1.0, 2.0, 0.0]) / np.sqrt(5), atol=1e-6)  # the geometry
    np.testing.assert_allclose(mesh.normals, np.broadcast_to(face, mesh.normals.shape), atol=1e-6)


def test_a_scene_with_uvs_on_only_some_objects_gets_the_generated_mapping_on_all(tmp_path):
    """The box has UVs, the ball none: both get planar UVs over the scene's bounding box, here
    x in [−0.5, 4] (the longest, 4.5), y in [−1, 1] (the second): u = (x + 0.5)/4.5,
    v = (y + 1)/4.5 — each axis from its own minimum, both over the longest extent."""
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    box.visual = trimesh.visual.TextureVisuals(uv=np.random.default_rng(0).uniform(size=(len(box.vertices), 2)))
    box_and_ball_gltf(tmp_path / "mixed.glb", box, ball_subdivisions=2)
    mesh = load_mesh(tmp_path / "mixed.glb")
    assert mesh.uv_source == "planar_xy"
    x, y = mesh.positions[:, 0].astype(np.float64), mesh.positions[:, 1].astype(np.float64)
    np.testing.assert_allclose([x.min(), x.max(), y.min(), y.max()], [-0.5, 4.0, -1.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(mesh.uvs, np.stack([(x + 0.5) / 4.5, (y + 1.0) / 4.5], axis=1), atol=1e-6)


@pytest.mark.parametrize("crease_angle", [None, 100.0])
def test_corner_normals_are_angle_weighted_even_where_faces_are_split_unevenly(crease_angle):
    """A cube corner at the origin whose z = 0 face is two triangles there (45° + 45°) and whose
    x = 0 and y = 0 faces are one each (90°): angle weighting gives (1, 1, 1)/√3; weighting each
    triangle alike would give the split face twice the say, (1, 1, 2)/√6. (In
    test_smooth_normals_are_angle_weighted every face is split in two, so the two weightings
    agree there.) Smooth, and with a crease angle that keeps all three faces (they meet at 90°)."""
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]], float)
    faces = np.array([[0, 2, 4], [0, 4, 1], [0, 3, 2], [0, 1, 3]])  # normals −z, −z, −x, −y
    mesh = mesh_from_arrays(vertices, faces, crease_angle=crease_angle)
    corner = np.all(mesh.positions == 0, axis=1)
    assert corner.sum() == 1  # one normal shared by every face there
    np.testing.assert_allclose(mesh.normals[corner][0], -np.ones(3) / np.sqrt(3), atol=1e-6)
