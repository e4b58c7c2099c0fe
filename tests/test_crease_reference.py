"""tune's `silhouette+creases` reference: the mesh's crease edges drawn where the camera sees
them, checked against the geometry of a box seen from near a corner."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from npr_post import orbit_camera, render_gbuffer
from npr_post.io.mesh import mesh_from_arrays
from npr_post.tools.crease_reference import crease_segments, draw_visible_creases

W, H = 240, 200


@pytest.fixture(scope="module")
def box_view():
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    box.unmerge_vertices()  # a vertex per face corner, as a hard-edged CAD export has them
    mesh = mesh_from_arrays(box.vertices, box.faces)
    # From (+x, +y, +z): the faces +x, +y, +z are seen; the corner (−1, −1, −1) is hidden.
    camera = orbit_camera([0, 0, 0], np.sqrt(3.0), size=(W, H), azimuth=40.0, elevation=30.0)
    return mesh, render_gbuffer(mesh, camera, silhouette_width=None)


def project(g, point):
    """(row, col) of a world point in the read-back image."""
    clip = np.asarray(g.world_to_ndc) @ np.append(point, 1.0)
    return (-clip[1] / clip[3] * 0.5 + 0.5) * H, (clip[0] / clip[3] * 0.5 + 0.5) * W


def near(drawing, row, col, reach=1):
    r, c = int(np.floor(row)), int(np.floor(col))
    return drawing[max(r - reach, 0):r + reach + 1, max(c - reach, 0):c + reach + 1].max()


def test_the_box_has_twelve_creases_and_a_flat_pair_none():
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    assert len(crease_segments(box.vertices, box.faces, 40.0)) == 12
    assert len(crease_segments(box.vertices, box.faces, 95.0)) == 0  # its creases are 90°
    flat = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    assert len(crease_segments(flat, np.array([[0, 1, 2], [0, 2, 3]]), 1.0)) == 0


def test_visible_edges_are_drawn_and_hidden_ones_are_not(box_view):
    mesh, g = box_view
    segments = crease_segments(mesh.positions, mesh.faces, 40.0)
    drawing = draw_visible_creases(segments, g.world_to_camera, g.world_to_ndc, g.depth, g.coverage)
    corner, hidden = np.array([1.0, 1.0, 1.0]), np.array([-1.0, -1.0, -1.0])
    for axis in range(3):
        inner_end, hidden_end = corner.copy(), hidden.copy()
        inner_end[axis], hidden_end[axis] = -1.0, 1.0
        # The three edges from the seen corner, between two seen faces, at their midpoints…
        assert near(drawing, *project(g, (corner + inner_end) / 2)) == 1, axis
        # …and none of the three edges from the hidden corner, behind the seen faces.
        assert near(drawing, *project(g, (hidden + hidden_end) / 2), reach=2) == 0, axis
    # One pixel wide: the drawn pixels are about the seen edges' length on screen.
    seen = [s for s in segments if not np.any(np.all(np.isclose(s, hidden), axis=1))]
    length = sum(np.hypot(*np.subtract(project(g, a), project(g, b))) for a, b in seen)
    assert 0.8 * length < drawing.sum() < 1.6 * length, (drawing.sum(), length)


def test_tune_with_the_creases_keeps_them_and_an_exr_input_is_refused(cli, tmp_path, box_view):
    mesh, g = box_view
    box = tmp_path / "box.obj"
    trimesh.Trimesh(mesh.positions, mesh.faces, process=False).export(box)
    common = ["tune", box, "--size", f"{W}x{H}", "--azimuth", "40", "--elevation", "30", "--crease-angle", "40",
              "--sweep", "edges.normal_threshold=30,60,120"]
    code, out, err = cli(*common, "--reference", "silhouette+creases", "-o", tmp_path / "with")
    assert code == 0, err
    report = json.loads((tmp_path / "with" / "results.json").read_text())
    assert report["reference"] == "silhouette+creases"
    assert report["best"]["edges.normal_threshold"] < 90 and report["best"]["f1"] > 0.8, report["best"]
    rows = {r["edges.normal_threshold"]: r for r in report["settings"]}
    assert rows[120.0]["f1"] < rows[60.0]["f1"] - 0.1  # dropping the creases costs their recall
    # The silhouette alone favours dropping them: what the new reference is for.
    code, _, err = cli(*common, "--reference", "silhouette", "-o", tmp_path / "without")
    assert code == 0, err
    alone = {r["edges.normal_threshold"]: r for r in
             json.loads((tmp_path / "without" / "results.json").read_text())["settings"]}
    assert alone[120.0]["precision"] > alone[60.0]["precision"]
    from npr_post.io.gbuffer_file import write_gbuffer

    write_gbuffer(g, tmp_path / "box.exr")
    code, _, err = cli("tune", tmp_path / "box.exr", "--sweep", "edges.normal_threshold=30,60",
                       "--reference", "silhouette+creases", "-o", tmp_path / "exr")
    assert code != 0 and len(err.strip().splitlines()) == 1 and "needs a mesh input" in err, err
    assert not (tmp_path / "exr").exists()


def _camera_segment(camera, a, b):
    """A segment given in camera space (x right, y up, −z ahead), as world end points."""
    to_world = np.linalg.inv(camera.world_to_camera)
    return np.array([[(to_world @ np.append(p, 1.0))[:3] for p in (a, b)]])


@pytest.fixture
def open_view():
    camera = orbit_camera([0, 0, 0], 1.0, size=(200, 200), distance=3.0)
    depth = np.full((200, 200), 1e9, np.float32)  # a far wall: everything in front of it is seen
    return camera, depth, np.ones((200, 200), np.float32)


def test_a_receding_edge_is_drawn_without_gaps_and_one_through_the_eye_plane_keeps_its_front(open_view):
    camera, depth, coverage = open_view
    # From 1 to 20 units ahead: evenly spaced in the world, the near end's samples were pixels
    # apart (25 of 62 rows empty); evenly spaced on screen, every row it crosses is drawn.
    receding = _camera_segment(camera, (0.0, -0.25, -1.0), (0.0, 2.0, -20.0))
    drawing = draw_visible_creases(receding, camera.world_to_camera, camera.world_to_ndc, depth, coverage)
    rows = np.nonzero(drawing.any(axis=1))[0]
    assert len(rows) > 20 and (np.diff(rows) == 1).all(), rows
    # From behind the eye to 5 ahead: the part in front of it is on screen and drawn.
    through = _camera_segment(camera, (0.3, 0.0, 2.0), (0.3, 0.0, -5.0))
    drawing = draw_visible_creases(through, camera.world_to_camera, camera.world_to_ndc, depth, coverage)
    assert drawing.sum() > 20


def test_chunks_give_the_same_drawing_and_a_sliver_makes_no_crease(open_view, monkeypatch):
    import npr_post.tools.crease_reference as crease_reference

    camera, depth, coverage = open_view
    rng = np.random.default_rng(5)
    segments = rng.uniform(-1, 1, (300, 2, 3))
    whole = draw_visible_creases(segments, camera.world_to_camera, camera.world_to_ndc, depth, coverage)
    monkeypatch.setattr(crease_reference, "CHUNK_SAMPLES", 50)
    chunked = draw_visible_creases(segments, camera.world_to_camera, camera.world_to_ndc, depth, coverage)
    np.testing.assert_array_equal(whole, chunked)
    # A flat square whose diagonal holds a zero-area triangle (three distinct collinear corners).
    vertices = np.array([[0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0], [1, 1, 0]], float)
    faces = np.array([[0, 1, 2], [0, 4, 3], [4, 2, 3], [0, 2, 4]])
    assert len(crease_segments(vertices, faces, 10.0)) == 0
