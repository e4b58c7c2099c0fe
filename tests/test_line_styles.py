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
    from npr_post.io.exr.decode import read_header  # noqa: F401  (our reader reads the data back)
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
