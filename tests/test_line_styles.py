"""Per-type line styling: widths per line type in sobel_edges, colours and opacities per type in
composite. Expected widths come from geometry (a box seen edge-on), colours from hand-computed
over operations."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import write_obj
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

TYPED = {"base": "gbuffer.beauty", "edge_type": "gbuffer.beauty"}


def test_composite_with_edge_type_matches_its_twin(device):
    g = random_gbuffer(53, 41, seed=3)
    params = {"silhouette_color": (1.0, 0.0, 0.0), "depth_color": (0.0, 1.0, 0.0), "crease_color": (0.0, 0.0, 1.0),
              "id_color": (0.5, 0.5, 0.0), "depth_opacity": 0.5, "id_opacity": 0.25}
    assert_twins_agree(run_gpu(device, g, "composite", params, TYPED)["color"],
                       run_cpu(g, "composite", params, TYPED)["color"], "composite")


def test_typed_layers_by_hand():
    """One pixel, worked out on paper: surface S = (0.2, 0.4, 0.6, 1), premultiplied; types
    (silhouette 0.5, depth 1, crease 0, id 0); the depth line green at opacity 0.5, the
    silhouette red. Depth layer, a = 0.5: (0, 0.5, 0, 0.5) + 0.5·S = (0.1, 0.7, 0.3, 1);
    silhouette layer, a = 0.5: (0.5, 0, 0, 0.5) + 0.5·that = (0.55, 0.35, 0.15, 1).
    (The twin is held to the GPU by the test above.)"""
    from npr_post.nodes.composite import COMPOSITE, composite_cpu

    params = {**COMPOSITE.defaults(), "silhouette_color": (1.0, 0.0, 0.0), "depth_color": (0.0, 1.0, 0.0),
              "depth_opacity": 0.5}
    inputs = {"base": np.array([[[0.2, 0.4, 0.6, 1.0]]], np.float32), "lines": np.zeros((1, 1), np.float32),
              "edge_type": np.array([[[0.5, 1.0, 0.0, 0.0]]], np.float32)}
    out = composite_cpu(inputs, params, None)["color"]
    np.testing.assert_allclose(out[0, 0], [0.55, 0.35, 0.15, 1.0], atol=1e-6)


def _box(path):
    """A 2 × 1.5 × 2 box: seen from azimuth 45° two faces meet at a vertical crease in the
    middle and the outline is an axis-aligned rectangle."""
    x, y, z = 1.0, 0.75, 1.0
    vertices = np.array([[-x, -y, -z], [x, -y, -z], [x, y, -z], [-x, y, -z],
                         [-x, -y, z], [x, -y, z], [x, y, z], [-x, y, z]], np.float64)
    faces = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [3, 7, 6], [3, 6, 2], [0, 4, 7], [0, 7, 3], [1, 2, 6], [1, 6, 5]])
    write_obj(path, vertices, faces)


PIPELINE = """
[pipeline]
name = "typed"
outputs = { color = "composite.color", edge_type = "edges.edge_type" }

[nodes.shade]
type = "toon"
inputs = { ndotl = "gbuffer.ndotl" }
params = { levels = 1, ambient = 1.0, base_color = [1.0, 1.0, 1.0] }

[nodes.edges]
type = "sobel_edges"
inputs = { depth = "gbuffer.depth", normal = "gbuffer.normal", silhouette = "gbuffer.silhouette" }
params = { line_width = 1.0, crease_width = %(crease)s, depth_edges = false }

[nodes.composite]
type = "composite"
inputs = { base = "shade.color", edge_type = "edges.edge_type" }
params = { silhouette_color = [1.0, 0.0, 0.0], crease_color = [0.0, 0.0, 1.0] }
"""


@pytest.mark.parametrize("silhouette_px,crease_px", [(6, 2), (2, 6)])
def test_silhouette_and_crease_widths_and_colours_apart(cli, tmp_path, silhouette_px, crease_px):
    """Width = coverage area over line length, within 15 %: the outline's length is the
    rectangle's perimeter, the crease's the box's height on screen."""
    import cv2

    _box(tmp_path / "box.obj")
    height = 480
    (tmp_path / "typed.toml").write_text(PIPELINE % {"crease": float(crease_px)})  # line_width 1: 1 px at 480
    code, _, err = cli("stylize", tmp_path / "box.obj", "-p", tmp_path / "typed.toml", "-o", tmp_path / "c.png",
                       "--output", f"edge_type={tmp_path / 't.exr'}", "--size", f"640x{height}", "--samples", "1",
                       "--projection", "orthographic", "--azimuth", "45", "--elevation", "0",
                       "--silhouette-width", f"{silhouette_px}px", "--crease-angle", "30")
    assert code == 0, err
    import OpenEXR

    with OpenEXR.File(str(tmp_path / "t.exr"), separate_channels=True) as exr:
        channels = exr.parts[0].channels
        types = np.stack([channels[c].pixels for c in ("R", "G", "B", "A")], axis=-1)
    colour = cv2.imread(str(tmp_path / "c.png"), cv2.IMREAD_UNCHANGED)
    silhouette, crease = types[..., 0], types[..., 2]
    rows, cols = np.nonzero(silhouette > 0.5)
    box_w, box_h = cols.max() - cols.min() + 1, rows.max() - rows.min() + 1
    perimeter = 2 * (box_w + box_h) - 4 * silhouette_px  # the centre line of a band silhouette_px wide
    assert silhouette.sum() / perimeter == pytest.approx(silhouette_px, rel=0.15)
    # Away from the outline (where the normals also jump, against the background's zero):
    margin = silhouette_px + crease_px + 2
    inner = crease[rows.min() + margin:rows.max() - margin + 1, cols.min() + margin:cols.max() - margin + 1]
    assert inner.sum() / inner.shape[0] == pytest.approx(crease_px, rel=0.15)
    # Colours as set: red where only the silhouette is, blue on the crease (BGRA from OpenCV).
    only_sil = (silhouette > 0.99) & (crease < 0.01)
    assert (colour[only_sil][:, 2] > 240).all() and (colour[only_sil][:, :2] < 15).all()
    middle = np.zeros_like(crease, bool)
    middle[rows.min() + silhouette_px + 2:rows.max() - silhouette_px - 1] = True
    on_crease = middle & (crease > 0.99) & (silhouette < 0.01)
    assert on_crease.sum() > 0.5 * (box_h - 2 * silhouette_px) * max(crease_px - 1, 1)
    assert (colour[on_crease][:, 0] > 240).all() and (colour[on_crease][:, 1:3] < 15).all()


def _crease_scene(size: int):
    """A size × size G-buffer: two planes meeting at a 90° crease between two middle columns."""
    g = random_gbuffer(size, size, seed=0, background_share=0.0)
    g.depth[:] = 3.0
    g.id[:] = 1.0
    half = np.radians(45.0)
    middle = size // 2
    g.normal[:, :middle] = (np.sin(half), 0.0, np.cos(half))
    g.normal[:, middle:] = (-np.sin(half), 0.0, np.cos(half))
    return g


@pytest.mark.parametrize("size", [240, 480, 1920])
@pytest.mark.parametrize("pixels", [1.0, 3.0])
def test_crease_width_in_pixels_at_any_size(device, size, pixels):
    """Width = a row's coverage (the line is vertical): 1.0 ± 0.15 px and 3.0 ± 0.45 px."""
    g = _crease_scene(size)
    params = {"line_width": pixels * 480 / size, "depth_edges": False}
    inputs = {"depth": "gbuffer.depth", "normal": "gbuffer.normal"}
    maps = [run_gpu(device, g, "sobel_edges", params, inputs)["edges"]]
    if size <= 480:  # the twin too (at 1920² it takes seconds; the twin is held to the GPU elsewhere)
        maps.append(run_cpu(g, "sobel_edges", params, inputs)["edges"])
    for edges in maps:
        widths = edges[size // 4:3 * size // 4].sum(axis=1)
        assert widths.mean() == pytest.approx(pixels, rel=0.15), (size, pixels)
        assert widths.std() < 0.05


@pytest.mark.parametrize("size", [240, 360, 1080, 1920])
def test_the_default_width_scales_with_the_image(device, size):
    """line_width 2 is 2·H/480 px at every height (the Sobel core no longer floors it at 2 px)."""
    g = _crease_scene(size)
    inputs = {"depth": "gbuffer.depth", "normal": "gbuffer.normal"}
    edges = run_gpu(device, g, "sobel_edges", {"depth_edges": False}, inputs)["edges"]
    assert edges[size // 2].sum() == pytest.approx(2 * size / 480, rel=0.15)


@pytest.mark.parametrize("mesh", ["spot", "box"])
def test_a_saved_silhouette_redrawn_three_times_wider_matches_a_render_at_that_width(cli, tmp_path, mesh):
    """render at --silhouette-width 2, then stylize the EXR with edges.silhouette_width=6: the
    silhouette is the one a render at 6 draws (F1 ≥ 0.98 within 1 px; coverages close)."""
    from npr_post.tools.edge_metrics import edge_scores

    if mesh == "box":
        _box(tmp_path / "box.obj")
        mesh = tmp_path / "box.obj"
    view = ["--size", "480x360", "--azimuth", "30", "--elevation", "20"]
    assert cli("render", mesh, "-o", tmp_path / "g.exr", "--silhouette-width", "2", *view)[0] == 0
    import OpenEXR

    def types_of(args, name):
        (tmp_path / "typ.toml").write_text(
            '[pipeline]\nname = "t"\noutputs = { color = "c.color", edge_type = "edges.edge_type" }\n'
            '[nodes.edges]\ntype = "sobel_edges"\ninputs = { depth = "gbuffer.depth", normal = "gbuffer.normal", '
            'silhouette = "gbuffer.silhouette", silhouette_proximity = "gbuffer.silhouette_proximity" }\n'
            '[nodes.shade]\ntype = "toon"\ninputs = { ndotl = "gbuffer.ndotl" }\n'
            '[nodes.c]\ntype = "composite"\ninputs = { base = "shade.color", edge_type = "edges.edge_type" }\n')
        code, _, err = cli("stylize", *args, "-p", tmp_path / "typ.toml", "-o", tmp_path / f"{name}.png",
                           "--output", f"edge_type={tmp_path / name}.exr")
        assert code == 0, err
        with OpenEXR.File(str(tmp_path / f"{name}.exr"), separate_channels=True) as exr:
            return exr.parts[0].channels["R"].pixels  # the silhouette channel

    redrawn = types_of([tmp_path / "g.exr", "--set", "edges.silhouette_width=6"], "redrawn")
    rendered = types_of([mesh, *view, "--silhouette-width", "6", "--samples", "1"], "rendered")
    as_saved = types_of([tmp_path / "g.exr"], "saved")
    scores = edge_scores(redrawn, rendered, tolerance=1)
    assert scores.f1 >= 0.98, scores
    assert abs(float(redrawn.sum()) - float(rendered.sum())) < 0.05 * float(rendered.sum())
    assert rendered.sum() > 2.4 * as_saved.sum()  # three times the width: the redraw did something


@pytest.mark.parametrize("merge", [True, False])
def test_the_outline_is_the_silhouette_alone_when_merged(device, tmp_path, merge):
    """An orthographic sphere: its outline's depth line sits half a line inside the rim, beside
    the silhouette drawn outward from it. Merged (the default) nothing is drawn inside the disc
    more than 1 px from the rim; unmerged the depth line is there (the look that bulged where
    silhouette and depth line were offset)."""
    import npr_post
    from npr_post.gpu.stylizer import Stylizer
    from npr_post.nodes import load_pipeline

    from helpers import sphere_mesh

    vertices, faces = sphere_mesh((0.0, 0.0, 0.0), 1.0, subdivisions=5)
    write_obj(tmp_path / "s.obj", vertices, faces, normals=vertices)
    mesh = npr_post.load_mesh(tmp_path / "s.obj")
    size = 480
    camera = npr_post.orbit_camera((0.0, 0.0, 0.0), 1.0, size=(size, size), azimuth=0, elevation=0,
                                   projection="orthographic", ortho_height=2.4)
    pipeline = load_pipeline("comic", [f"edges.merge_outline={'true' if merge else 'false'}", "edges.line_width=4"])
    stylizer = Stylizer(device)
    with stylizer.render(mesh, camera, silhouette_width="4") as gpu:
        images = stylizer.run(pipeline, gpu, names={"color", "edge_type"})
    depth_lines = images["edge_type"][..., 1]  # (the rim's grazing normals fire creases there too)
    rows, cols = np.mgrid[0:size, 0:size]
    centre = (size - 1) / 2
    radius = np.sqrt(images["color"][..., 3].sum() / np.pi)
    inside = np.hypot(rows - centre, cols - centre)
    ring = (inside < radius - 1.5) & (inside > radius - 4)  # 1.5-4 px inside the rim
    if merge:
        assert depth_lines[ring].max() < 0.05
    else:
        assert depth_lines[ring].max() > 0.5


def test_a_file_without_the_proximity_is_no_reason_to_warn(cli, tmp_path):
    """Older files and other tools' have no silhouetteProximity: comic reads 0 there, silently,
    and keeps the silhouette as stored; a missing silhouette is still said."""
    from npr_post.io.gbuffer_file import write_gbuffer

    g = random_gbuffer(64, 48, seed=1)
    assert g.silhouette_proximity is None
    g.silhouette = np.zeros((48, 64), np.float32)
    write_gbuffer(g, tmp_path / "old.exr")
    code, _, err = cli("stylize", tmp_path / "old.exr", "-p", "comic", "-o", tmp_path / "c.png")
    assert code == 0, err
    assert "proximity" not in err
    g.silhouette = None
    write_gbuffer(g, tmp_path / "bare.exr")
    code, _, err = cli("stylize", tmp_path / "bare.exr", "-p", "comic", "-o", tmp_path / "d.png")
    assert code == 0 and "no silhouette" in err and "proximity" not in err


def test_a_hand_edited_proximity_reads_back_in_0_1(tmp_path):
    """silhouetteProximity p re-draws the silhouette at distance 1/p − 1 from the contour: a value
    past 1 (or NaN, ±Inf) from an edited file must not widen the silhouette past its pixel."""
    from npr_post import read_gbuffer
    from npr_post.io.gbuffer_file import write_gbuffer

    g = random_gbuffer(6, 1, seed=2, background_share=0.0)
    g.silhouette = np.zeros((1, 6), np.float32)
    stored = np.array([[5.0, -1.0, np.inf, -np.inf, np.nan, 0.25]], np.float32)
    g.silhouette_proximity = stored
    write_gbuffer(g, tmp_path / "edited.exr")
    back = read_gbuffer(tmp_path / "edited.exr").silhouette_proximity
    np.testing.assert_array_equal(back, [[1.0, 0.0, 1.0, 0.0, 0.0, 0.25]])


def _three_depth_creases(size: int = 480):
    """Three vertical 90° creases, one in each third of the image, on surfaces at planar depths
    2, 6 and 10 (the steps between the thirds are depth lines, which the tests turn off)."""
    g = _crease_scene(size)
    third = size // 3
    half = np.radians(45.0)
    for k, z in enumerate((2.0, 6.0, 10.0)):
        columns = slice(k * third, (k + 1) * third)
        g.depth[:, columns] = z
        middle = k * third + third // 2
        g.normal[:, k * third:middle] = (np.sin(half), 0.0, np.cos(half))
        g.normal[:, middle:(k + 1) * third] = (-np.sin(half), 0.0, np.cos(half))
    return g, third


BY_DEPTH = {"line_width": 4.0, "depth_edges": False, "near_depth": 2.0, "far_depth": 10.0, "far_width": 0.25}


@pytest.mark.parametrize("across", ["vertical", "horizontal"])
def test_width_by_depth_thins_lines_linearly_between_near_and_far(device, across):
    """4 px at depth 2 (near_depth), 4 · 0.25 = 1 px at 10 (far_depth), 4 · (1 + (0.25 − 1)/2)
    = 2.5 px at 6, halfway: each within 15 % as a row's coverage; off, all three are 4 px.
    Vertical creases take their width from the horizontal widening, horizontal ones (the scene
    transposed) from the vertical one."""
    size = 480
    g, third = _three_depth_creases(size)
    if across == "horizontal":
        g.depth = np.ascontiguousarray(g.depth.T)
        g.normal = np.ascontiguousarray(g.normal.transpose(1, 0, 2)[..., [1, 0, 2]])
    inputs = {"depth": "gbuffer.depth", "normal": "gbuffer.normal"}
    rows = slice(size // 4, 3 * size // 4)
    for params, expected in ((BY_DEPTH, (4.0, 2.5, 1.0)), ({**BY_DEPTH, "far_depth": 0.0}, (4.0, 4.0, 4.0))):
        edges = run_gpu(device, g, "sobel_edges", params, inputs)["edges"]
        edges = edges if across == "vertical" else edges.T
        for k, pixels in enumerate(expected):
            widths = edges[rows, k * third + 8:(k + 1) * third - 8].sum(axis=1)
            assert widths.mean() == pytest.approx(pixels, rel=0.15), (k, params["far_depth"])


def test_width_by_depth_matches_its_twin(device):
    g = random_gbuffer(71, 53, seed=5)
    z = g.depth[g.coverage > 0]
    # 6.6 px at 53 rows: both widenings reach 3 px, so each one's depths count
    params = {"line_width": 60.0, "near_depth": float(np.quantile(z, 0.2)), "far_depth": float(np.quantile(z, 0.8)),
              "far_width": 0.2, "normal_threshold": 10.0}
    inputs = {"depth": "gbuffer.depth", "normal": "gbuffer.normal", "id": "gbuffer.id"}
    gpu, cpu = run_gpu(device, g, "sobel_edges", params, inputs), run_cpu(g, "sobel_edges", params, inputs)
    assert cpu["edges"].sum() < run_cpu(g, "sobel_edges", {**params, "far_depth": 0.0}, inputs)["edges"].sum() * 0.9
    for output in ("edges", "edge_type"):
        assert_twins_agree(gpu[output], cpu[output], "sobel_edges", output)


def _disc_over_plane(size: int = 240, line_px: float = 6.0):
    """A disc at depth 2 over a plane at depth 5 (an inner contour, as an ear over a head),
    with the silhouette pass's band drawn outward from the rim on the plane, `line_px` wide."""
    g = random_gbuffer(size, size, seed=0, background_share=0.0)
    rows, cols = np.mgrid[0:size, 0:size].astype(np.float32) + 0.5
    r = np.hypot(rows - size / 2, cols - size / 2)
    rim = size / 4
    disc = r < rim
    g.depth[:] = np.where(disc, 2.0, 5.0)
    g.normal[:] = (0.0, 0.0, 1.0)
    g.id[:] = 1.0
    g.silhouette = np.where(disc, 0.0, np.clip(line_px + 0.5 - (r - rim), 0.0, 1.0)).astype(np.float32)
    return g, r, rim


@pytest.mark.parametrize("merge", [True, False])
def test_an_inner_contour_is_one_line(device, merge):
    """Merged (the default), the depth line of an inner contour is left to the silhouette, so
    nothing is drawn on the near side more than 1 px inside the rim; unmerged the depth line,
    centred on the rim, reaches half its width (3 px) onto the disc."""
    g, r, rim = _disc_over_plane()
    params = {"line_width": 6.0 * 480 / 240, "merge_outline": merge}  # 6 px at 240 rows
    inputs = {"depth": "gbuffer.depth", "normal": "gbuffer.normal", "silhouette": "gbuffer.silhouette"}
    out = run_gpu(device, g, "sobel_edges", params, inputs)
    assert_twins_agree(out["edges"], run_cpu(g, "sobel_edges", params, inputs)["edges"], "sobel_edges")
    inside = (r < rim - 1.5) & (r > rim - 4)
    if merge:
        assert out["edges"][inside].max() == 0
        assert out["edge_type"][..., 1].max() == 0  # no depth line anywhere: all of it is the outline
    else:
        assert out["edges"][inside].max() > 0.5


@pytest.mark.shared_data
def test_no_lumps_on_the_bunny(device, shared_data):
    """comic on the Stanford bunny at 1080 rows (4.5-px lines): no pixel of its outline (the
    silhouette and depth lines) lies more than 1 px outside the union of the silhouette as the
    silhouette pass drew it and the depth lines' centres, found independently: the pixels
    beside a depth step whose Sobel-of-log-depth response passes comic's threshold (a step of
    Z → k·Z gives ln(k)/2 on its two sides, computed here from the pixel pairs). Where the
    silhouette and a depth line were drawn as two offset lines, the depth line's inner half
    sticks out of that union."""
    import cv2

    from npr_post import Stylizer, load_mesh, orbit_camera
    from npr_post.nodes import load_pipeline

    mesh = load_mesh(shared_data / "meshes" / "stanford-bunny.obj")
    pipeline = load_pipeline("comic")
    threshold = pipeline.nodes["edges"].params["depth_threshold"]
    stylizer = Stylizer(device)
    size = (1080, 1080)
    camera = orbit_camera(*mesh.bounding_sphere(), size=size, azimuth=30, elevation=15)
    with stylizer.render(mesh, camera, silhouette_width="2") as gpu:
        images = stylizer.run(pipeline, gpu, names={"edge_type"})
        saved = stylizer.read(gpu)
    silhouette, depth = saved.silhouette, saved.depth
    outline = (images["edge_type"][..., 0] > 0) | (images["edge_type"][..., 1] > 0)
    log_z = np.log(np.clip(np.where(np.isfinite(depth), depth, 1e10), 1e-30, 1e10))
    centres = np.zeros(depth.shape, bool)
    for axis in (0, 1):
        step = np.abs(np.diff(log_z, axis=axis)) / 2 > threshold
        first = np.zeros(depth.shape, bool)
        second = np.zeros(depth.shape, bool)
        if axis == 0:
            first[:-1], second[1:] = step, step
        else:
            first[:, :-1], second[:, 1:] = step, step
        centres |= first | second
    union = (silhouette > 0) | centres
    allowed = cv2.dilate(union.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert outline.sum() > 5000
    lumps = outline & ~allowed
    assert lumps.sum() == 0, f"{int(lumps.sum())} outline pixels outside; first at {np.argwhere(lumps)[0]}"


def test_the_silhouette_pass_thins_with_depth(device, tmp_path):
    """A mesh's silhouette takes sobel_edges' width by depth in the silhouette pass. Two boxes
    under one camera, the far one three times as far and as large: with the near box nearer
    than near_depth and the far one beyond far_depth, the far box's outline is far_width = 1/3
    as wide and the near one's unchanged (coverage area, within 15 %)."""
    import npr_post
    from npr_post.gpu.stylizer import Stylizer
    from npr_post.nodes import load_pipeline
    from npr_post.tools.inputs import CameraOptions, mesh_silhouette

    box = 0.5 * np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                          [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], np.float64)
    faces = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [3, 7, 6], [3, 6, 2], [0, 4, 7], [0, 7, 3], [1, 2, 6], [1, 6, 5]])
    # The eye at z = 10 looking down −z: the near box 2.5-3.5 units from it, the far one 7.5-10.5.
    near_box, far_box = box + (-0.9, 0.0, 7.0), 3.0 * box + (2.7, 0.0, 1.0)
    write_obj(tmp_path / "boxes.obj", np.concatenate([near_box, far_box]), np.concatenate([faces, faces + 8]))
    mesh = npr_post.load_mesh(tmp_path / "boxes.obj")
    centre, radius = mesh.bounding_sphere()  # clip planes around it
    camera = npr_post.orbit_camera(centre, radius, size=(640, 480), azimuth=0, elevation=0, distance=10.0 / radius,
                                   target=(0.0, 0.0, 0.0))
    pipeline = load_pipeline("comic", ["edges.near_depth=3.5", "edges.far_depth=7.5", f"edges.far_width={1 / 3}"])
    width, by_depth = mesh_silhouette(pipeline, CameraOptions())
    assert by_depth == pytest.approx((3.5, 7.5, 1 / 3))  # what a mesh input's render is given
    assert mesh_silhouette(load_pipeline("comic"), CameraOptions()) == (width, None)
    # A node redrawing the silhouette wider gets it drawn at that width (and with its own width
    # by depth); one that does not read the silhouette has no say.
    assert mesh_silhouette(load_pipeline("comic", ["edges.silhouette_width=6"]), CameraOptions()) == ("6", None)
    from npr_post.nodes import parse_pipeline

    unplugged = parse_pipeline(  # the composite reads the silhouette; the line node does not
        '[pipeline]\noutputs = { color = "c.color" }\n[nodes.edges]\ntype = "sobel_edges"\n'
        'inputs = { depth = "gbuffer.depth", normal = "gbuffer.normal" }\n'
        'params = { silhouette_width = 6.0, far_depth = 9.0 }\n[nodes.t]\ntype = "toon"\n'
        'inputs = { ndotl = "gbuffer.ndotl" }\n[nodes.c]\ntype = "composite"\n'
        'inputs = { base = "t.color", lines = "gbuffer.silhouette", edge_type = "edges.edge_type" }\n')
    assert mesh_silhouette(unplugged, CameraOptions(silhouette_width="2")) == ("2", None)
    stylizer = Stylizer(device)

    def silhouette(by_depth):
        with stylizer.render(mesh, camera, silhouette_width="6px", silhouette_by_depth=by_depth) as gpu:
            return stylizer.read(gpu).silhouette

    plain, thinned = silhouette(None), silhouette(by_depth)
    left, right = slice(0, 320), slice(320, 640)
    assert plain[:, left].sum() > 1000 and plain[:, right].sum() > 1000
    assert thinned[:, left].sum() == pytest.approx(plain[:, left].sum(), rel=0.02)
    assert thinned[:, right].sum() == pytest.approx(plain[:, right].sum() / 3, rel=0.15)


def test_a_crease_on_a_steep_surface_stays_beside_an_empty_silhouette(device):
    """A surface receding steeply (its log depth rises 0.09 a pixel: a Sobel response of 0.09,
    inside the depth line's soft threshold) with a 90° crease across it, and a silhouette input
    that holds no line there: no contour is near, so the crease is drawn as without one (the
    outline is only where the silhouette or the background is in the 3×3)."""
    size = 64
    g = _crease_scene(size)
    rows = np.arange(size, dtype=np.float32)[:, None]
    g.depth[:] = 2.0 * np.exp(0.09 * rows)  # steep, smooth
    g.silhouette = np.zeros((size, size), np.float32)
    inputs = {"depth": "gbuffer.depth", "normal": "gbuffer.normal"}
    params = {"line_width": 4.0 * 480 / size}  # 4 px
    plain = run_gpu(device, g, "sobel_edges", params, inputs)["edges"]
    with_silhouette = run_gpu(device, g, "sobel_edges", params, {**inputs, "silhouette": "gbuffer.silhouette"})["edges"]
    crease = plain[8:-8, size // 2 - 2:size // 2 + 2]
    assert crease.max() > 0.9
    np.testing.assert_allclose(with_silhouette[8:-8], plain[8:-8], atol=1e-6)
    g.silhouette[:, size // 2:size // 2 + 4] = 1.0  # a silhouette band on the crease's far side: outline
    merged = run_gpu(device, g, "sobel_edges", params, {**inputs, "silhouette": "gbuffer.silhouette"})
    assert merged["edge_type"][8:-8, size // 2 - 2:size // 2 + 2, 2].max() == 0
