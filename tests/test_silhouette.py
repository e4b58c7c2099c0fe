"""The silhouette pass: contour edges drawn as wide anti-aliased lines behind the fill, from
the mesh's edge list; the edge list itself; and the back-face culling it allows."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from helpers import grow, pixel_rays, sphere_mesh

from npr_post import orbit_camera, render_gbuffer
from npr_post.core.adjacency import edge_adjacency, weld
from npr_post.core.units import line_width_pixels
from npr_post.gpu.textures import read_gbuffer_back
from npr_post.io.mesh import load_mesh, mesh_from_arrays


def _sphere_gbuffer(size, width):
    vertices, faces = sphere_mesh([0.2, -0.1, 0.3], 0.8)
    mesh = mesh_from_arrays(vertices, faces)
    return render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(size, size), distance=3.0),
                          silhouette_width=width)


@pytest.mark.parametrize("width", ["3px", "6px", "2"])
def test_sphere_silhouette_is_a_closed_ring_of_the_requested_width(ctx, width):
    size = 240
    g = _sphere_gbuffer(size, width)
    covered = g.coverage == 1
    rows, cols = np.nonzero(covered)
    cy, cx = rows.mean(), cols.mean()
    radius = np.sqrt(covered.sum() / np.pi)
    ring = g.silhouette * ~covered  # the visible line lies outside the surface
    # Closed: every direction around the centre crosses the line.
    y, x = np.mgrid[0:size, 0:size]
    angle = np.degrees(np.arctan2(y + 0.5 - cy, x + 0.5 - cx)) % 360
    bins = np.bincount(angle[ring > 0.5].astype(int), minlength=360)
    assert (bins > 0).all()
    # Width: line area over the circumference.
    measured = ring.sum() / (2 * np.pi * radius)
    assert abs(measured - line_width_pixels(width, size)) <= 1.0, measured
    # Nothing on the surface away from the rim, and nothing far outside.
    assert g.silhouette[covered & ~grow(~covered, 2)].max() == 0
    assert g.silhouette[~grow(covered, int(line_width_pixels(width, size)) + 2)].max() == 0


def test_relative_width_scales_with_the_image(ctx):
    small, large = _sphere_gbuffer(240, "2"), _sphere_gbuffer(480, "2")
    width = lambda g: (g.silhouette * (g.coverage == 0)).sum() / (2 * np.sqrt(np.pi * g.coverage.sum()))  # noqa: E731
    assert width(large) / width(small) == pytest.approx(2.0, rel=0.15)


def test_torus_draws_its_inner_silhouette(ctx):
    torus = trimesh.creation.torus(1.0, 0.35, major_sections=96, minor_sections=48)
    mesh = mesh_from_arrays(torus.vertices, torus.faces)
    g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(256, 256), elevation=60.0),
                       silhouette_width="3px")
    covered = g.coverage == 1
    # The hole: background pixels enclosed by the surface (not connected to the border).
    import cv2

    count, labels = cv2.connectedComponents((~covered).astype(np.uint8), connectivity=4)
    border = set(np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])))
    hole = np.isin(labels, [label for label in range(1, count) if label not in border])
    assert hole.sum() > 500
    rim = hole & grow(covered, 1)
    assert (g.silhouette[rim] > 0.5).mean() > 0.9


@pytest.mark.shared_data
def test_open_teapot_outline_without_wireframe(ctx, shared_data):
    path = shared_data / "meshes" / "teapot.obj"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    mesh = load_mesh(path)
    for elevation in (15.0, 60.0):  # 60°: looking into the open top
        g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(256, 256), elevation=elevation),
                           silhouette_width="2px")
        covered = g.coverage == 1
        outline = ~covered & grow(covered, 1)
        assert (g.silhouette[outline] > 0.5).mean() > 0.9
        interior = covered & ~grow(~covered, 3)
        # Internal contours (lid, rims, the inside of the spout) are real lines; a wireframe of
        # the back faces seen through the openings would cover far more.
        assert (g.silhouette[interior] > 0.5).mean() < 0.12, elevation


# ---------------------------------------------------------------------------------------------
# The edge list (npr_post/core/adjacency.py), on the CPU.


def _tetrahedron(offset=(0.0, 0.0, 0.0)):
    """A closed tetrahedron, faces counter-clockwise seen from outside."""
    vertices = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float) + offset
    faces = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    return vertices, faces


def _undirected(welded_faces):
    edges = np.sort(np.concatenate([welded_faces[:, [0, 1]], welded_faces[:, [1, 2]], welded_faces[:, [2, 0]]]), 1)
    return np.unique(edges, axis=0)


def _assert_records_are_faces(positions, faces, adjacency) -> None:
    """Every record (c, a, b, d): (a, b, c) winds a face of the mesh; a paired record's
    (b, a, d) winds another; a single record has d = a. Compared on positions, so that
    records may name any of the welded copies of a vertex."""
    p = np.asarray(positions, dtype=np.float64)
    wound = {tuple(np.round(p[face[list(rotation)]], 6).ravel()) for face in faces
             for rotation in ((0, 1, 2), (1, 2, 0), (2, 0, 1))}
    for index, (c, a, b, d) in enumerate(adjacency.records.astype(np.int64)):
        assert tuple(np.round(p[[a, b, c]], 6).ravel()) in wound, index
        if index < adjacency.paired:
            assert tuple(np.round(p[[b, a, d]], 6).ravel()) in wound, index
        else:
            assert d == a, index


def test_a_closed_mesh_has_one_record_per_edge_joining_its_two_faces():
    vertices, faces = sphere_mesh([0.0, 0.0, 0.0], 1.0, subdivisions=3)
    adjacency = edge_adjacency(vertices, faces)
    assert adjacency.closed
    assert adjacency.single == 0
    assert adjacency.paired == len(_undirected(faces)) == 3 * len(faces) // 2
    _assert_records_are_faces(vertices, faces, adjacency)
    centre, radius = adjacency.bounds
    assert np.allclose(centre, 0.0, atol=1e-9) and radius == pytest.approx(1.0)


def test_seams_weld_so_a_split_mesh_is_still_closed():
    # Every face with its own three vertices, as UV seams split them; coordinates that should
    # be 0 come out as ±1.7e-7, as a float32 UV sphere's sin(2π) does: the same edge list.
    vertices, faces = sphere_mesh([0.0, 0.0, 0.0], 1.0, subdivisions=3)
    soup = vertices[faces.ravel()]
    zero = np.abs(soup) < 1e-12
    assert zero.sum() > 100
    soup[zero] = np.random.default_rng(1).choice([-1.7e-7, 1.7e-7], zero.sum())
    soup_faces = np.arange(faces.size).reshape(-1, 3)
    adjacency = edge_adjacency(soup.astype(np.float32), soup_faces)
    assert adjacency.closed and adjacency.single == 0
    assert adjacency.paired == 3 * len(faces) // 2
    _assert_records_are_faces(soup, soup_faces, adjacency)
    assert len(np.unique(weld(soup.astype(np.float32)))) == len(vertices)


def test_open_inconsistent_non_manifold_and_inside_out_meshes_are_not_closed():
    vertices, faces = sphere_mesh([0.0, 0.0, 0.0], 1.0, subdivisions=3)
    # Open: a hemisphere; each boundary edge is one single record (its face, d = a).
    dome = faces[vertices[faces].mean(axis=1)[:, 1] > 0]
    adjacency = edge_adjacency(vertices, dome)
    counts = np.unique(np.sort(np.concatenate([dome[:, [0, 1]], dome[:, [1, 2]], dome[:, [2, 0]]]), 1),
                       axis=0, return_counts=True)[1]
    assert not adjacency.closed
    assert adjacency.single == (counts == 1).sum() > 0
    assert adjacency.paired == (counts == 2).sum()
    _assert_records_are_faces(vertices, dome, adjacency)
    # One face wound the other way: its three edges each give two single records.
    flipped = faces.copy()
    flipped[0] = flipped[0, ::-1]
    adjacency = edge_adjacency(vertices, flipped)
    assert not adjacency.closed and adjacency.single == 6
    # Inside out: every edge paired, but culling would show the far side.
    adjacency = edge_adjacency(vertices, faces[:, ::-1])
    assert adjacency.single == 0 and not adjacency.closed
    # Non-manifold: a fin on one edge of a tetrahedron gives that edge three single records.
    tet, tet_faces = _tetrahedron()
    fin = np.vstack([tet, [[3.0, 3.0, 0.0]]])
    adjacency = edge_adjacency(fin, np.vstack([tet_faces, [[0, 1, 4]]]))
    assert not adjacency.closed and adjacency.single == 3 + 2 and adjacency.paired == 5


def test_objects_never_weld_and_slivers_take_no_part():
    a, faces = _tetrahedron()
    b = a.copy()  # a second object on top of the first: same positions, other id
    vertices = np.vstack([a, b])
    both = np.vstack([faces, faces + 4])
    ids = np.repeat([1.0, 2.0], 4)
    adjacency = edge_adjacency(vertices, both, ids)
    assert adjacency.closed and adjacency.paired == 12 and adjacency.single == 0
    # Welded as one object, every edge has four faces.
    assert not edge_adjacency(vertices, both).closed
    # A face with two corners welded together (a UV sphere's pole triangles) bounds nothing.
    sliver = np.vstack([a, a[0] + 1e-9])
    adjacency = edge_adjacency(sliver, np.vstack([faces, [[0, 4, 1]]]))
    assert adjacency.closed and adjacency.paired == 6


# ---------------------------------------------------------------------------------------------
# The contour edges against the slides' brute force: every edge of every back face.

# Pixels allowed to differ by more than 1/255: an edge between a face seen exactly edge-on and
# another decides its facing from a near-zero area, whose rounding depends on which corner the
# pass starts from. None differ on these meshes and views; a handful is the budget.
GRAZING = 5


def _both_methods(device, mesh, camera, width="3px"):
    """(edge-list G-buffer, brute-force G-buffer), from one upload."""
    gpass = device.gbuffer_pass
    pixels = line_width_pixels(width, camera.height)
    out = []
    with gpass.upload(mesh) as gpu_mesh:
        for method in ("adjacency", "brute"):
            with gpass.draw(gpu_mesh, camera, silhouette_width=pixels, silhouette_method=method) as gpu:
                out.append(read_gbuffer_back(gpu))
    return out


def _sphere_part(keep, subdivisions=4):
    """The unit icosphere's faces whose centroids satisfy keep(centroids)."""
    vertices, faces = sphere_mesh([0.0, 0.0, 0.0], 1.0, subdivisions)
    return mesh_from_arrays(vertices, faces[keep(vertices[faces].mean(axis=1))])


def _closed_meshes():
    vertices, faces = sphere_mesh([0.2, -0.1, 0.3], 0.8)
    torus = trimesh.creation.torus(1.0, 0.35, major_sections=96, minor_sections=48)
    return {"sphere": mesh_from_arrays(vertices, faces), "torus": mesh_from_arrays(torus.vertices, torus.faces),
            "spot": load_mesh("spot")}  # spot: UV seams, so the edge list relies on welding


@pytest.mark.parametrize("name", ["sphere", "torus", "spot"])
@pytest.mark.parametrize("view", [(30.0, 15.0, "3px"), (120.0, 60.0, "2"), (215.0, -40.0, "6px")])
def test_contour_edges_match_brute_force_on_closed_meshes(device, name, view):
    azimuth, elevation, width = view
    mesh = _closed_meshes()[name]
    camera = orbit_camera(*mesh.bounding_sphere(), size=(256, 256), azimuth=azimuth, elevation=elevation)
    edges, brute = _both_methods(device, mesh, camera, width)
    assert (brute.silhouette > 0.5).sum() > 500
    assert (np.abs(edges.silhouette - brute.silhouette) > 1 / 255).sum() <= GRAZING


@pytest.mark.parametrize("case", [
    ("dome", lambda c: c[:, 1] > 0, 30.0, 35.0),  # open side down, out of view; its rim ends the outline
    ("side hole", lambda c: c[:, 2] < 0.7, 90.0, 15.0),  # the hole's rim crosses the outline
    ("bowl from below", lambda c: c[:, 1] < 0, 30.0, -35.0),
])
def test_contour_edges_match_brute_force_on_open_meshes(device, case):
    _, keep, azimuth, elevation = case
    mesh = _sphere_part(keep)
    camera = orbit_camera(*mesh.bounding_sphere(), size=(256, 256), azimuth=azimuth, elevation=elevation)
    edges, brute = _both_methods(device, mesh, camera, "2px")
    assert (np.abs(edges.silhouette - brute.silhouette) > 1 / 255).sum() <= GRAZING


def test_looking_into_an_open_mesh_draws_its_rim_without_a_wireframe(device):
    # A bowl seen from above: its far rim is the top of the outline, drawn because its faces
    # are back-facing (a boundary edge is drawn when its one face is). The brute force also
    # draws the edges of the inside's back faces: where the inside is seen obliquely the fill
    # beside an edge lies farther than the flat line quad, so a wireframe shows. Off the
    # surface the two agree; on it the edge list draws only the contour.
    mesh = _sphere_part(lambda c: c[:, 1] < 0)
    camera = orbit_camera(*mesh.bounding_sphere(), size=(256, 256), azimuth=30.0, elevation=35.0)
    edges, brute = _both_methods(device, mesh, camera, "2px")
    covered = brute.coverage == 1
    difference = edges.silhouette - brute.silhouette
    assert (np.abs(difference[~covered]) > 1 / 255).sum() <= GRAZING
    assert difference.max() <= 1 / 255  # its edges are a subset of the brute force's
    outline = ~covered & grow(covered, 1)
    assert (edges.silhouette[outline] > 0.5).mean() > 0.9
    interior = covered & ~grow(~covered, 3)
    assert (brute.silhouette[interior] > 0.5).mean() > 0.1  # the reference's wireframe (where the fill lies 0.3 % behind)
    assert (edges.silhouette[interior] > 0.5).mean() < 0.05


# ---------------------------------------------------------------------------------------------
# Back-face culling in the G-buffer pass.

# Pixels of a closed mesh allowed to differ with and without culling: where a back face ties
# the front face in front of it in the 24-bit depth at a contour, two-sided rendering may show
# the back face (normal flipped); culled, the front face shows.
DEPTH_TIES = 3


def _gbuffers(device, mesh, camera, **fields):
    """The G-buffer as uploaded, and with GpuMesh fields overridden (closed=False: two-sided)."""
    gpass = device.gbuffer_pass
    out = []
    with gpass.upload(mesh) as gpu_mesh:
        culls = gpu_mesh.culls(camera)
        for override in ({}, fields):
            for key, value in override.items():
                setattr(gpu_mesh, key, value)
            with gpass.draw(gpu_mesh, camera, silhouette_width=2.0) as gpu:
                out.append(read_gbuffer_back(gpu))
    return culls, out


@pytest.mark.parametrize("name", ["sphere", "torus", "spot"])
@pytest.mark.parametrize("elevation", [15.0, 60.0, -40.0])
def test_culling_a_closed_mesh_changes_no_role(device, name, elevation):
    mesh = _closed_meshes()[name]
    camera = orbit_camera(*mesh.bounding_sphere(), size=(200, 150), azimuth=215.0, elevation=elevation)
    culls, (culled, two_sided) = _gbuffers(device, mesh, camera, closed=False)
    assert culls
    a, b = culled.roles(), two_sided.roles()
    assert a.keys() == b.keys()
    for role in a:
        differ = a[role] != b[role]
        differ = differ.any(axis=-1) if differ.ndim == 3 else differ
        assert differ.sum() <= DEPTH_TIES, role


def test_no_culling_from_inside_a_closed_mesh(device):
    # Half a radius from the centre the camera is inside the sphere and sees its inside, all
    # back faces. (A few pixels of the far wall fall in the last 24-bit depth step before the
    # far plane and stay background, culled or not.)
    vertices, faces = sphere_mesh([0.0, 0.0, 0.0], 1.0, subdivisions=3)
    mesh = mesh_from_arrays(vertices, faces)
    camera = orbit_camera(*mesh.bounding_sphere(), size=(64, 48), distance=0.5)
    culls, (auto, forced) = _gbuffers(device, mesh, camera, bounds=(np.zeros(3), 0.0))
    assert not culls
    assert auto.coverage.mean() > 0.99
    assert forced.coverage.mean() < 0.01  # culled, as the bounds test prevents


def test_an_open_mesh_stays_two_sided(device):
    # Looking into a bowl: its inside is back faces, filled with normals toward the camera.
    import cv2

    mesh = _sphere_part(lambda c: c[:, 1] < 0)
    camera = orbit_camera(*mesh.bounding_sphere(), size=(200, 150), azimuth=30.0, elevation=35.0)
    culls, (auto, forced) = _gbuffers(device, mesh, camera, closed=True)
    assert not culls

    def holes(coverage):  # background pixels enclosed by the surface
        count, labels = cv2.connectedComponents((coverage == 0).astype(np.uint8), connectivity=4)
        border = set(np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])))
        return np.isin(labels, [label for label in range(1, count) if label not in border]).sum()

    covered = auto.coverage == 1
    assert covered.sum() > 5000 and holes(auto.coverage) == 0
    _, direction = pixel_rays(auto.world_to_camera, auto.world_to_ndc, 200, 150)
    toward_camera = -direction @ auto.world_to_camera[:3, :3].T
    # (At the rim gbuffer.frag bends normals onto the plane ⟂ V: zero there, up to rounding.)
    assert np.einsum("nc,nc->n", auto.normal[covered], toward_camera[covered]).min() > -1e-3
    # Culled as if closed, the inside would vanish, leaving the outside of the near wall.
    assert (forced.coverage == 1).sum() < 0.7 * covered.sum()


def test_edge_records_in_chunks_draw_the_same(device, monkeypatch, caplog):
    # A storage-block limit below the records' size splits the edge test into draws; that
    # changes no pixel. Below the positions' size the pass falls back to the brute force,
    # and says so.
    vertices, faces = sphere_mesh([0.2, -0.1, 0.3], 0.8)  # 10242 vertices, 30720 records
    mesh = mesh_from_arrays(vertices, faces)
    camera = orbit_camera(*mesh.bounding_sphere(), size=(128, 128))
    reference, brute = _both_methods(device, mesh, camera)
    sil = device.silhouette_pass
    monkeypatch.setattr(sil, "max_block", 2 ** 18)  # 16384 records a draw
    chunked, _ = _both_methods(device, mesh, camera)
    assert np.array_equal(chunked.silhouette, reference.silhouette)
    monkeypatch.setattr(sil, "max_block", 2 ** 16)  # under the positions' 123 kB
    with caplog.at_level("WARNING", logger="npr_post"):
        fallback, _ = _both_methods(device, mesh, camera)
    assert "brute force" in caplog.text
    assert np.array_equal(fallback.silhouette, brute.silhouette)


def test_uploading_the_same_mesh_again_reuses_its_edge_list(device, monkeypatch):
    # Stylizer.render uploads the mesh for every frame; the edge list is built once per
    # content, and any change to the arrays (in place too) builds it again.
    from npr_post.gpu import gbuffer_pass

    builds = []
    monkeypatch.setattr(gbuffer_pass, "edge_adjacency", lambda *a: builds.append(1) or edge_adjacency(*a))
    vertices, faces = sphere_mesh([0.0, 0.0, 0.0], 1.0, subdivisions=2)
    mesh = mesh_from_arrays(vertices, faces)
    gpass = device.gbuffer_pass
    for _ in range(2):
        gpass.upload(mesh).release()
    assert len(builds) == 1
    mesh.faces[0] = mesh.faces[0, ::-1]  # one face flipped: no longer closed
    with gpass.upload(mesh) as gpu_mesh:
        assert len(builds) == 2 and not gpu_mesh.closed


def test_weld_is_exact_on_every_path(monkeypatch):
    from npr_post.core import adjacency

    vertices, faces = sphere_mesh([0.0, 0.0, 0.0], 1.0, subdivisions=2)
    soup = vertices[faces.ravel()]
    expected = len(vertices)
    assert len(np.unique(weld(soup))) == expected
    # Every hash alike: the collision check groups exactly instead.
    monkeypatch.setattr(adjacency, "_MIX", np.uint64(0))
    assert len(np.unique(weld(soup))) == expected
    # Grid points (2^20 a side) and a thousand objects do not fit one 63-bit key: the
    # lexicographic grouping.
    ids = np.arange(len(soup)) % 1000 + 1.0
    tagged = np.unique(np.c_[np.unique(soup, axis=0, return_inverse=True)[1].reshape(-1), ids], axis=0)
    assert len(np.unique(weld(soup, ids))) == len(tagged)
    # Unused vertices (unchecked, perhaps NaN) change nothing.
    with_unused = np.vstack([vertices, [[np.nan, np.nan, np.nan], [5.0, 5.0, 5.0]]])
    adjacency_ = edge_adjacency(with_unused, faces)
    assert adjacency_.closed and adjacency_.bounds[1] == pytest.approx(1.0)


@pytest.mark.shared_data
def test_no_teeth_where_a_surface_turns_edge_on(device, shared_data, monkeypatch):
    """fandisk from the default view: its curved top turns edge-on, and the contour's capsules
    lay over their own nearly edge-on faces, passed the biased depth test and drew teeth and a
    doubled line inside the outline (726 line pixels more than 1.5 px inside the coverage at
    960×720). Drawn only over what lies MIN_GAP behind the edge, 281 remain, fandisk's real
    inner contours; the outline itself stays whole."""
    import cv2

    from npr_post import Stylizer, load_mesh, orbit_camera
    from npr_post.gpu import silhouette_pass

    mesh = load_mesh(shared_data / "meshes" / "fandisk.obj", 40.0)
    camera = orbit_camera(*mesh.bounding_sphere(), size=(960, 720))
    stylizer = Stylizer(device)

    def inside_and_outline(min_gap):
        monkeypatch.setattr(silhouette_pass, "MIN_GAP", min_gap)
        with stylizer.render(mesh, camera, silhouette_width="2") as gpu:
            g = stylizer.read(gpu)
        covered = (g.coverage > 0).astype(np.uint8)
        depth_inside = cv2.distanceTransform(covered, cv2.DIST_L2, 5)
        outline = ~covered.astype(bool) & grow(covered.astype(bool), 1)
        return int(((g.silhouette > 0.5) & (depth_inside > 1.5)).sum()), (g.silhouette[outline] > 0.5).mean()

    gap = silhouette_pass.MIN_GAP
    old_inside, _ = inside_and_outline(0.0)
    inside, outline = inside_and_outline(gap)
    assert inside < 0.5 * old_inside, (inside, old_inside)
    assert outline > 0.9


def test_an_orthographic_silhouette_does_not_depend_on_the_eyes_distance(ctx):
    """Orthographic: the eye's distance changes nothing in the picture, and the silhouette's
    depth gap is a share of the clip planes' range, so a small sphere's inner contour over a
    big one is drawn alike from 3 and from 300 radii (a gap relative to the planar depth grew
    with the distance and dropped it: 1579 line pixels became 1179)."""
    a = trimesh.creation.icosphere(4, 1.0)
    b = trimesh.creation.icosphere(4, 0.5)
    b.apply_translation([0.6, 0.2, 1.6])
    both = trimesh.util.concatenate([a, b])
    mesh = mesh_from_arrays(np.asarray(both.vertices, np.float32), np.asarray(both.faces, np.int32))
    lines = []
    for distance in (3.0, 300.0):
        camera = orbit_camera(*mesh.bounding_sphere(), size=(320, 320), distance=distance, azimuth=0.0,
                              elevation=0.0, projection="orthographic", ortho_height=3.5)
        lines.append(render_gbuffer(mesh, camera, silhouette_width="2px").silhouette > 0.5)
    assert lines[0].sum() > 1400
    assert (lines[0] != lines[1]).sum() <= 0.01 * lines[0].sum()


def _open_meshes():
    return {"dome": _sphere_part(lambda c: c[:, 1] > 0), "side hole": _sphere_part(lambda c: c[:, 2] < 0.7)}


@pytest.mark.parametrize("name", ["sphere", "torus", "spot", "dome", "side hole"])
def test_the_contour_candidates_leave_the_silhouette_bit_for_bit_the_same(device, name):
    """From a mesh's second frame on, the edge test runs only on the records ContourCandidates
    keeps: the silhouette must come out exactly as from testing every record (perspective from
    several sides, close up and far, and orthographic), and far fewer records are tested."""
    mesh = {**_closed_meshes(), **_open_meshes()}[name]
    centre, radius = mesh.bounding_sphere()
    cameras = [orbit_camera(centre, radius, size=(200, 160), azimuth=azimuth, elevation=elevation,
                            distance=distance, projection=projection)
               for azimuth, elevation, distance, projection in (
                   (30.0, 15.0, None, "perspective"), (200.0, -50.0, 2.2, "perspective"),
                   (95.0, 80.0, 5.0, "perspective"), (10.0, 20.0, None, "orthographic"))]
    gpass = device.gbuffer_pass
    tested = []
    original = device.silhouette_pass._tested_records

    def counting(gpu_mesh, camera):
        records, count = original(gpu_mesh, camera)
        tested.append(count)
        return records, count

    device.silhouette_pass._tested_records = counting
    try:
        with gpass.upload(mesh) as gpu_mesh:
            for camera in cameras:
                images = []
                for culled in (False, True):
                    gpu_mesh.silhouette_draws = 1 if culled else -10  # the second frame or the first
                    with gpass.draw(gpu_mesh, camera, silhouette_width=3.0) as gpu:
                        images.append(read_gbuffer_back(gpu).silhouette)
                assert (images[0] > 0.5).sum() > 50
                np.testing.assert_array_equal(images[1], images[0])
            edge_count = gpu_mesh.edge_count
    finally:
        del device.silhouette_pass._tested_records
    full, culled = tested[0::2], tested[1::2]
    assert full == [edge_count] * len(cameras)
    assert max(culled) < edge_count / 4, (culled, edge_count)


def test_the_contour_candidates_hold_every_contour_record_and_step_aside_near_the_eye():
    """On the CPU alone: every record whose two faces the eye sees from opposite sides (float64
    facing computed here from the positions, the edge test's rule) is a candidate, for cameras
    all round a sphere and a torus; with the eye inside the bounding sphere there are none (None:
    the GPU tests every record)."""
    from npr_post.core.adjacency import ContourCandidates

    for mesh in (_closed_meshes()["sphere"], _closed_meshes()["torus"]):
        adjacency = edge_adjacency(mesh.positions, mesh.faces)
        candidates = ContourCandidates(mesh.positions, adjacency.records, adjacency.bounds)
        p = mesh.positions.astype(np.float64)
        c, a, b, d = (p[adjacency.records[:, i]] for i in range(4))
        centre, radius = mesh.bounding_sphere()
        for azimuth in range(0, 360, 45):
            for projection in ("perspective", "orthographic"):
                camera = orbit_camera(centre, radius, size=(64, 64), azimuth=float(azimuth), elevation=25.0,
                                      projection=projection)
                if projection == "perspective":
                    eye = np.linalg.inv(camera.world_to_camera)[:3, 3]
                    s1 = np.einsum("ij,ij->i", np.cross(b - a, c - a), eye - a)
                    s2 = np.einsum("ij,ij->i", np.cross(a - b, d - b), eye - b)
                else:
                    toward = camera.world_to_camera[2, :3]  # the camera's +z in world space
                    s1, s2 = np.cross(b - a, c - a) @ toward, np.cross(a - b, d - b) @ toward
                contour = np.flatnonzero((s1 < 0) != (s2 < 0))
                kept = candidates(camera.world_to_camera, projection == "orthographic")
                assert len(contour) > 20 and np.isin(contour, kept).all()
                assert len(kept) < len(adjacency.records) / 4
        inside = orbit_camera(centre, radius, size=(64, 64), distance=0.5)
        assert candidates(inside.world_to_camera, False) is None


def test_a_face_within_the_margin_of_edge_on_keeps_its_record():
    """ContourCandidates keeps a record whose faces' signs agree when one face is within MARGIN
    of edge-on (its float32 screen area on the GPU may come out either way), and drops it when
    that face is clearly front-facing: the margin itself is what the first case tests."""
    from npr_post.core.adjacency import ContourCandidates

    eye, target = np.array([0.5, -3.0, 3.0]), np.zeros(3)
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rotation = np.stack([right, up, -forward])
    world_to_camera = np.eye(4)
    world_to_camera[:3, :3], world_to_camera[:3, 3] = rotation, -rotation @ eye

    def kept(tilt):
        # Face (a, b, c) flat in z = 0, its neighbour (b, a, d) through the edge a-b and d,
        # whose plane holds the eye when tilt is 0.
        a, b, c = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 1.0, 0.0]
        d = [0.5, -1.0, 1.0 + tilt]
        positions = np.array([a, b, c, d])
        records = np.array([[2, 0, 1, 3]], np.uint32)
        candidates = ContourCandidates(positions, records, (positions.mean(axis=0), 1.5))
        signs = [np.dot(np.cross(np.subtract(b, a), np.subtract(c, a)), eye - a),
                 np.dot(np.cross(np.subtract(a, b), np.subtract(d, b)), eye - np.asarray(b))]
        return candidates(world_to_camera, False).tolist() == [0], signs

    for tilt in (1e-5, 0.8):  # just off edge-on, and clearly turned
        # (of the two sides, the one where the signs agree: no contour, unless the margin keeps it)
        keep, signs = next((k, sg) for k, sg in (kept(tilt), kept(-tilt)) if sg[0] * sg[1] > 0)
        assert keep == (tilt < 1e-3), tilt
