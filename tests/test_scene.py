"""Scenes of several objects: OBJ objects and groups, glTF nodes and instances each get an id."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from helpers import instanced_gltf

from npr_post import Stylizer, load_mesh, orbit_camera


def _quad(x0, x1, y0=0.0, y1=1.0, z=0.0):
    return [(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)]


def _obj(path, blocks):
    """blocks: [(keyword, name, quad corners)] written as one OBJ with global vertex indices."""
    lines, first = [], 1
    for keyword, name, corners in blocks:
        lines.append(f"{keyword} {name}")
        lines += [f"v {x} {y} {z}" for x, y, z in corners]
        lines += [f"f {first} {first + 1} {first + 2}", f"f {first} {first + 2} {first + 3}"]
        first += 4
    path.write_text("\n".join(lines) + "\n")
    return path


def _ids(device, mesh, size=(64, 32)):
    stylizer = Stylizer(device)
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=size, azimuth=0, elevation=0)) as gpu:
        return stylizer.read(gpu).id


@pytest.mark.parametrize("keyword", ["o", "g"])
def test_obj_objects_and_groups_get_their_own_ids(device, tmp_path, keyword):
    mesh = load_mesh(_obj(tmp_path / "two.obj", [(keyword, "left", _quad(-2, -0.1)), (keyword, "right", _quad(0.1, 2))]))
    assert len(mesh.object_names) == 2
    ids = _ids(device, mesh)
    left, right = ids[:, :28], ids[:, 36:]
    values = {float(v) for v in np.unique(ids) if v > 0}
    assert len(values) == 2
    # each object covers its own half: one id on the left, the other on the right
    assert len({float(v) for v in np.unique(left) if v > 0}) == 1 and len({float(v) for v in np.unique(right) if v > 0}) == 1
    assert set(np.unique(left[left > 0])) != set(np.unique(right[right > 0]))


def test_gltf_instances_each_get_an_id(device, tmp_path):
    path = tmp_path / "boxes.glb"
    instanced_gltf(path, trimesh.creation.box(extents=(0.8, 0.8, 0.8)), 50, 10, "box")
    mesh = load_mesh(path)
    assert len(mesh.object_names) == 50
    assert len(np.unique(mesh.object_id)) == 50
    ids = _ids(device, mesh, size=(200, 100))
    assert len([v for v in np.unique(ids) if v > 0]) == 50  # every instance is seen, each with its own id


def test_two_touching_objects_at_one_depth_get_a_line_between_them(device, tmp_path):
    from npr_post import load_pipeline

    mesh = load_mesh(_obj(tmp_path / "touch.obj", [("o", "a", _quad(-1, 0)), ("o", "b", _quad(0, 1))]))
    stylizer = Stylizer(device)
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(96, 64), azimuth=0, elevation=0),
                         silhouette_width="2") as gpu:
        types = stylizer.run(load_pipeline("comic"), gpu, names={"edge_type"})["edge_type"]
    middle = types[16:48, 44:52, 3]  # the id detector's coverage where the quads meet
    assert middle.max() > 0.1  # lines of 2 x 64 / 480 = 0.27 px: each core pixel covers 0.13
    assert types[16:48, 10:30, 3].max() == 0  # and nowhere inside either quad


def test_instances_share_one_adjacency_build_with_the_same_edges(tmp_path):
    """Built per distinct geometry and offset per instance, the edge records are the whole
    mesh's (each pair may be described from either of its faces: (c, a, b, d) ≡ (d, b, a, c))."""
    from npr_post.core.adjacency import edge_adjacency
    from npr_post.gpu.gbuffer_pass import _per_object_adjacency

    torus = trimesh.creation.torus(major_radius=1, minor_radius=0.3, major_sections=24, minor_sections=16)
    instanced_gltf(tmp_path / "three.glb", torus, 3, 3, "t", spacing=3.0)
    mesh = load_mesh(tmp_path / "three.glb")
    shared, whole = _per_object_adjacency(mesh), edge_adjacency(mesh.positions, mesh.faces, mesh.object_id)

    def edges(adjacency):
        return {min((c, a, b, d), (d, b, a, c)) for c, a, b, d in map(tuple, adjacency.records)}

    assert shared is not None and edges(shared) == edges(whole) and len(shared.records) == len(whole.records)
    assert shared.closed == whole.closed is True
