"""sobel_edges: known depth steps, creases, id boundaries and slopes; GPU against the OpenCV twin."""

from __future__ import annotations

import numpy as np
import pytest
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

from npr_post.tools.edge_metrics import edge_scores
from npr_post.core.gbuffer import BACKGROUND_DEPTH

W, H = 64, 48
C = 31  # the step lies between columns C and C + 1
INPUTS = {"depth": "gbuffer.depth", "normal": "gbuffer.normal", "id": "gbuffer.id"}
THIN = {"line_width": 2 * 480 / H}  # 2 px at H: the bare 3x3 response, neither widened nor thinned


def flat_scene(depth=3.0):
    g = random_gbuffer(W, H, seed=0, background_share=0.0)
    g.depth[:] = depth
    g.normal[:] = (0.0, 0.0, 1.0)
    g.id[:] = 1.0
    return g


def lines_of(device, g, params=None, inputs=INPUTS):
    params = {**THIN, **(params or {})}
    gpu = run_gpu(device, g, "sobel_edges", params, inputs)
    cpu = run_cpu(g, "sobel_edges", params, inputs)
    return gpu, cpu


def columns_with_lines(edges):
    return sorted(set(np.nonzero(edges > 0.5)[1]))


def test_depth_step_of_a_third(device):
    g = flat_scene()
    g.depth[:, C + 1:] = 4.0  # 3 → 4: a jump of a third of the depth
    for out in lines_of(device, g):
        assert columns_with_lines(out["edges"]) == [C, C + 1]
        assert (out["edges"][:, [C, C + 1]] > 0.5).all()  # along the whole step
        assert out["edge_type"][..., 1].max() == 1 and out["edge_type"][..., 2].max() == 0  # depth, not normal


def test_depth_step_against_the_background_stays_finite(device):
    g = flat_scene()
    g.depth[:, C + 1:] = BACKGROUND_DEPTH
    g.normal[:, C + 1:] = 0
    for out in lines_of(device, g):
        assert np.isfinite(out["edges"]).all()
        assert columns_with_lines(out["edges"]) == [C, C + 1]


def test_sixty_degree_crease(device):
    g = flat_scene()
    half = np.radians(30.0)
    g.normal[:, : C + 1] = (np.sin(half), 0.0, np.cos(half))
    g.normal[:, C + 1:] = (-np.sin(half), 0.0, np.cos(half))
    cols = np.arange(W, dtype=np.float32)
    g.depth[:] = 3.0 + 0.004 * np.abs(cols - C - 0.5)  # a shallow roof: no depth line
    for out in lines_of(device, g):
        assert columns_with_lines(out["edges"]) == [C, C + 1]
        assert out["edge_type"][..., 2].max() == 1 and out["edge_type"][..., 1].max() == 0


def test_thirty_degree_crease_is_not_a_line(device):
    g = flat_scene()
    half = np.radians(15.0)
    g.normal[:, : C + 1] = (np.sin(half), 0.0, np.cos(half))
    g.normal[:, C + 1:] = (-np.sin(half), 0.0, np.cos(half))
    for out in lines_of(device, g):
        assert out["edges"].max() == 0


def test_object_id_boundary(device):
    g = flat_scene()
    g.id[:, C + 1:] = 2.0
    for out in lines_of(device, g):
        assert columns_with_lines(out["edges"]) == [C, C + 1]
        assert out["edge_type"][..., 3].max() == 1
    for out in lines_of(device, g, inputs={"depth": "gbuffer.depth", "normal": "gbuffer.normal"}):
        assert out["edges"].max() == 0  # id unconnected: no id lines
    for out in lines_of(device, g, {"id_edges": False}):
        assert out["edges"].max() == 0


def test_gently_sloped_plane_has_no_lines(device):
    g = flat_scene()
    rows = np.arange(H, dtype=np.float32)[:, None]
    g.depth[:] = 3.0 * (1 + 0.02 * rows)  # depth grows 2 % a row: a floor seen at a slant
    tilt = np.radians(50.0)
    g.normal[:] = (0.0, np.sin(tilt), np.cos(tilt))
    for out in lines_of(device, g):
        assert out["edges"].max() == 0


def test_silhouette_is_merged_not_widened(device):
    g = flat_scene()
    g.silhouette = np.zeros((H, W), np.float32)
    g.silhouette[10, :] = 0.7
    inputs = {**INPUTS, "silhouette": "gbuffer.silhouette"}
    for out in lines_of(device, g, {"line_width": 6.0}, inputs):
        np.testing.assert_allclose(out["edges"][10], 0.7, atol=1e-6)
        assert out["edges"][[9, 11]].max() == 0
        np.testing.assert_allclose(out["edge_type"][..., 0], g.silhouette, atol=1e-6)


def test_widening_reaches_the_requested_width(device):
    g = flat_scene()
    g.depth[:, C + 1:] = 4.0
    # line_width 6 at H = 48: 0.6 px requested, below the 2 px core: each of its two pixels
    # covers 0.3. At 10 it is 1 px (0.5 each); at 24 2.4 px: R = 0.2; at 48 4.8 px: R = 1.4.
    for line_width, expected in ((6.0, 0.6), (10.0, 1.0), (24.0, 2.4), (48.0, 4.8)):
        gpu, cpu = lines_of(device, g, {"line_width": line_width})
        for out in (gpu, cpu):
            width = out["edges"][H // 2].sum()
            assert width == pytest.approx(expected, abs=0.35 if expected > 2 else 1e-3), (line_width, width)


def sparse_scene(seed: int, width: int = 160, height: int = 120):
    """A seeded scene as a renderer would give it: smooth surfaces with a few real discontinuities.

    A floor (id 1) tilted away from the camera, its depth growing gently with the row, folded
    into a ridge (a 70° crease) at a random column; background (no surface) above a random horizon;
    a sphere (id 2) in front, with smooth normals and depth, outlined in the silhouette channel;
    a box (id 3) nearer than the floor. Lines: the horizon, the sphere's outline, the box's
    outline and the ridge, a few per cent of the pixels; everything else is smooth.
    """
    rng = np.random.default_rng(seed)
    g = random_gbuffer(width, height, seed=seed, background_share=0.0)
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
    # The floor: normal tilted up by `tilt`, split at the ridge into ±35° about the vertical.
    tilt, ridge, half = np.radians(rng.uniform(30, 60)), rng.integers(width // 3, 2 * width // 3), np.radians(35)
    side = np.where(cols <= ridge, 1.0, -1.0)
    normal = np.stack([side * np.sin(half), np.full_like(cols, np.sin(tilt) * np.cos(half)),
                       np.full_like(cols, np.cos(tilt) * np.cos(half))], axis=-1)
    depth = 4.0 * (1 + 0.004 * rows) + 0.004 * np.abs(cols - ridge - 0.5)  # a shallow roof: no depth step
    ids = np.ones((height, width))
    # The box: a rectangle at 70 % of the floor's depth, facing the camera.
    top, left = rng.integers(height // 2, height - 30), rng.integers(5, width - 45)
    box = (rows >= top) & (rows < top + 22) & (cols >= left) & (cols < left + 36)
    depth[box] *= 0.7
    normal[box] = (0.0, 0.0, 1.0)
    ids[box] = 3
    # The sphere: radius r pixels (ρ scene units) around (cy, cx), its centre at depth 2.5 + ρ.
    r, cy, cx, rho = rng.uniform(18, 26), rng.uniform(35, 60), rng.uniform(30, width - 30), 0.6
    dy, dx = (rows + 0.5 - cy) / r, (cols + 0.5 - cx) / r
    inside = dx * dx + dy * dy < 1
    nz = np.sqrt(np.clip(1 - dx * dx - dy * dy, 0, 1))
    normal[inside] = np.stack([dx, -dy, nz], axis=-1)[inside]  # row down is camera −y
    depth[inside] = (2.5 + rho - rho * nz)[inside]
    ids[inside] = 2
    # Background above the horizon (the sphere may stand in front of it).
    sky = (rows < rng.integers(10, 25)) & ~inside
    depth[sky], normal[sky], ids[sky] = BACKGROUND_DEPTH, 0.0, 0
    g.depth, g.normal = depth.astype(np.float32), normal.astype(np.float32)
    g.id, g.coverage = ids.astype(np.float32), (ids > 0).astype(np.float32)
    # The silhouette pass's anti-aliased one-pixel outline of the sphere.
    g.silhouette = np.clip(1 - np.abs(np.sqrt(dx * dx + dy * dy) - 1) * r, 0, 1).astype(np.float32)
    return g


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gpu_matches_the_opencv_twin(device, seed):
    g = sparse_scene(seed)
    inputs = {**INPUTS, "silhouette": "gbuffer.silhouette"}
    # line_width 20 at H = 120: R = (20·120/480 − 2)/2 = 1.5, so the widening passes are compared too.
    for params in ({"line_width": 8.0}, {"line_width": 20.0, "softness": 0.5},
                   {"normal_threshold": 20.0, "depth_threshold": 0.03},
                   # per-type widths at H = 120 (line_width 20: 5 px): depth 2 px (R = 0), creases
                   # 10 px (R = 4), id lines 6 px (R = 2)
                   {"line_width": 20.0, "depth_width": 0.4, "crease_width": 2.0, "id_width": 1.2}):
        gpu, cpu = lines_of(device, g, params, inputs)
        # The input is sparse: a map of all lines (or none) must not pass the F1 check below.
        share = float((cpu["edges"] > 0.5).mean())
        assert 0.01 < share < 0.3, (params, share)
        assert edge_scores(np.ones_like(cpu["edges"]), cpu["edges"], tolerance=1).f1 < 0.5, params
        assert edge_scores(np.zeros_like(cpu["edges"]), cpu["edges"], tolerance=1).f1 < 0.5, params
        scores = edge_scores(gpu["edges"], cpu["edges"], tolerance=1)
        assert scores.f1 >= 0.99, (params, scores)
        assert_twins_agree(gpu["edges"], cpu["edges"], "sobel_edges")
        assert_twins_agree(gpu["edge_type"], cpu["edge_type"], "sobel_edges")
        assert np.isfinite(gpu["edges"]).all() and np.isfinite(gpu["edge_type"]).all()


@pytest.mark.parametrize("line_width", [4.0, 1.0])  # 1 px and 0.25 px at H = 120
def test_thin_lines_match_the_twin(device, line_width):
    g = sparse_scene(0)
    gpu, cpu = lines_of(device, g, {"line_width": line_width}, {**INPUTS, "silhouette": "gbuffer.silhouette"})
    assert_twins_agree(gpu["edges"], cpu["edges"], "sobel_edges")
    assert_twins_agree(gpu["edge_type"], cpu["edge_type"], "sobel_edges")
    share = np.float32(line_width * 120 / 480 / 2)
    assert cpu["edge_type"][..., 1:].max() == pytest.approx(share, abs=1e-6)  # each core pixel: W / 2


def test_nan_and_inf_never_produce_nan(device):
    g = flat_scene()
    g.depth[5, 5] = np.nan
    g.depth[6, 6] = np.inf
    g.depth[7, 7] = -np.inf
    g.normal[8, 8] = (np.nan, np.inf, -np.inf)
    g.id[9, 9] = np.nan
    for out in lines_of(device, g, {"line_width": 40.0}):  # R = 1 at H = 48: widening runs
        assert np.isfinite(out["edges"]).all() and np.isfinite(out["edge_type"]).all()


def test_soft_threshold_value_on_a_hand_made_step(device):
    # Step 3 → 3.6: g = ln(1.2)/2 on the two columns beside it; with threshold 0.1 and softness
    # 0.25 the line coverage is smoothstep(0.075, 0.125, g).
    g = flat_scene()
    g.depth[:, C + 1:] = 3.6
    strength = np.log(1.2) / 2
    t = (strength - 0.075) / 0.05
    expected = t * t * (3 - 2 * t)
    for out in lines_of(device, g):
        np.testing.assert_allclose(out["edges"][:, [C, C + 1]], expected, atol=1e-4)
        assert out["edges"][:, : C].max() == 0 and out["edges"][:, C + 2:].max() == 0


def test_a_mesh_built_from_arrays_with_two_ids_keeps_its_id_lines(device):
    """The object count comes from the ids themselves, not from how the mesh was loaded."""
    from npr_post import Mesh, Stylizer, load_pipeline, orbit_camera

    def box(x0, z):
        corners = np.array([[x, y, z] for x in (x0, x0 + 1) for y in (0, 1)], np.float32)
        return corners

    positions = np.concatenate([box(-1, 0), box(0, 0)])  # two quads side by side at one depth
    faces = np.array([[0, 2, 1], [1, 2, 3], [4, 6, 5], [5, 6, 7]], np.uint32)
    normals = np.tile([0, 0, 1], (8, 1)).astype(np.float32)
    ids = np.repeat([1.0, 2.0], 4).astype(np.float32)
    mesh = Mesh(positions=positions, rest=positions, normals=normals, uvs=np.zeros((8, 2), np.float32),
                object_id=ids, faces=faces)
    stylizer = Stylizer(device)
    with stylizer.render(mesh, orbit_camera([0, 0.5, 0], 1.2, size=(480, 360), azimuth=0, elevation=0)) as gpu:
        types = stylizer.run(load_pipeline("comic"), gpu, names={"edge_type"})["edge_type"]
    assert types[..., 3].max() > 0.7  # the id line where the two objects meet (1.5 px: 0.75 a pixel)


def test_check_and_tune_from_python_with_default_camera_options(tmp_path):
    """The library entry points run at one sample per pixel whatever CameraOptions says."""
    from npr_post.nodes import load_pipeline
    from npr_post.tools.check_edges import check_input
    from npr_post.tools.inputs import CameraOptions
    from npr_post.tools.tune import parse_sweeps, tune_input

    pipeline = load_pipeline("comic")
    report = check_input("spot", pipeline, CameraOptions(size=(64, 64)))
    assert report["size"] == [64, 64] and report["passed"]
    outcome = tune_input("spot", pipeline, parse_sweeps(["edges.depth_threshold=0.1,0.2"], pipeline),
                         tmp_path / "t", CameraOptions(size=(64, 64)))
    assert len(outcome.result.rows) == 2


def test_edge_scores_on_maps_worked_out_by_hand():
    """Precision, recall and F1 of line maps whose answers are counted by hand: a line one pixel
    off is found within a tolerance of 1 and not of 0; empty against empty agrees; nothing
    drawn finds nothing; a coverage equal to the threshold is a line."""
    reference = np.zeros((20, 20), np.float32)
    reference[2:18, 5] = 1.0
    shifted = np.roll(reference, 1, axis=1)  # the line at column 6
    near = edge_scores(shifted, reference, tolerance=1)
    assert (near.precision, near.recall, near.f1) == (1.0, 1.0, 1.0)
    exact = edge_scores(shifted, reference, tolerance=0)
    assert (exact.precision, exact.recall, exact.f1) == (0.0, 0.0, 0.0)
    half = np.zeros_like(reference)
    half[2:10, 5] = 1.0  # half the line, in place: every pixel right, half the line found
    scores = edge_scores(half, reference, tolerance=0)
    assert (scores.precision, scores.recall) == (1.0, 0.5) and abs(scores.f1 - 2 / 3) < 1e-12
    empty = np.zeros_like(reference)
    assert edge_scores(empty, empty).f1 == 1.0
    assert edge_scores(empty, reference).precision == 0.0 and edge_scores(empty, reference).recall == 0.0
    assert edge_scores(np.full((4, 4), 0.5), np.full((4, 4), 0.5), threshold=0.5).predicted == 16
