"""Lines end to end: resolution-independent width, the line pipelines, check-edges."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_one_line_error
from helpers import sphere_mesh

from npr_post import orbit_camera
from npr_post.io.mesh import load_mesh, mesh_from_arrays
from npr_post.nodes import load_pipeline, parse_pipeline
from npr_post.gpu.stylizer import Stylizer

SOBEL_ONLY = """
[pipeline]
outputs = { edges = "edges.edges" }
[nodes.edges]
type = "sobel_edges"
inputs = { depth = "gbuffer.depth", normal = "gbuffer.normal" }
"""


def _line_share(device, size, pipeline, silhouette_width):
    vertices, faces = sphere_mesh([0, 0, 0], 1.0, subdivisions=5)
    mesh = mesh_from_arrays(vertices, faces)
    stylizer = Stylizer(device)
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(size, size), distance=3.0),
                         silhouette_width=silhouette_width) as gpu:
        edges = stylizer.run(pipeline, gpu)["edges"]
        coverage = stylizer.coverage(gpu)
    circumference = 2 * np.sqrt(np.pi * coverage.sum())
    return edges.sum() / circumference / size  # line width as a share of the image


@pytest.mark.parametrize("case", ["sobel", "silhouette"])
def test_line_width_scales_with_the_image(device, case):
    if case == "sobel":
        pipeline, silhouette = parse_pipeline(SOBEL_ONLY), None
    else:
        pipeline = parse_pipeline('[pipeline]\noutputs = { edges = "edges.edges" }\n[nodes.edges]\n'
                                  'type = "sobel_edges"\ninputs = { depth = "gbuffer.depth", '
                                  'normal = "gbuffer.normal", silhouette = "gbuffer.silhouette" }\n'
                                  'params = { depth_edges = false, normal_edges = false }\n')
        silhouette = "2"
    # Line width is width x H / 480 px: 2 px at 480 (the bare 3x3 core, no widening), 6 px at
    # 1440 (widened by R = 2). A width fixed in pixels would give a ratio of 1/3.
    small = _line_share(device, 480, pipeline, silhouette)
    large = _line_share(device, 1440, pipeline, silhouette)
    assert large / small == pytest.approx(1.0, rel=0.15), (small * 480, large * 1440)


@pytest.mark.parametrize("name", ["comic", "technical", "sketch"])
def test_line_pipelines_expose_color_and_edges(name):
    pipeline = load_pipeline(name, ["edges.depth_threshold=0.2"])
    assert {"color", "edges"} <= set(pipeline.outputs)
    assert pipeline.nodes["edges"].type.name == "sobel_edges"
    assert pipeline.nodes["edges"].params["depth_threshold"] == 0.2
    assert "silhouette" in pipeline.sources()


def test_stylize_writes_edges_and_the_edge_type_map(cli, tmp_path):
    import OpenEXR

    code, out, err = cli("stylize", "spot", "-p", "comic", "-o", tmp_path / "c.png", "--size", "128x96",
                         "--azimuth", "215", "--output", f"edges={tmp_path / 'e.png'}",
                         "--output", f"edge_type={tmp_path / 't.exr'}")
    assert code == 0, err
    channels = OpenEXR.File(str(tmp_path / "t.exr"), separate_channels=True).channels()
    assert sorted(channels) == ["A", "B", "G", "R"]  # silhouette, depth, normal, id
    silhouette, depth = channels["R"].pixels, channels["G"].pixels
    # 2 x 96 / 480 = 0.4 px lines here: the silhouette drawn so, each Sobel core pixel covering
    # 0.2 (more at the default 2x2 samples, where a core pixel is a supersample's pair). Every
    # depth line of one mesh is at a contour, outer or inner, so all are left to the silhouette
    # (merge_outline).
    assert silhouette.max() > 0.3 and depth.max() == 0
    import cv2

    edges = cv2.imread(str(tmp_path / "e.png"), cv2.IMREAD_UNCHANGED)
    assert edges.ndim == 2 and edges.max() > 0.3 * 255  # an 8-bit grey map of 0.4-px lines


@pytest.mark.shared_data
@pytest.mark.parametrize("name", ["comic", "technical", "sketch"])
def test_every_shared_mesh_through_the_line_pipelines(device, shared_data, name):
    stylizer = Stylizer(device)
    pipeline = load_pipeline(name)
    for path in sorted((shared_data / "meshes").glob("*.obj")):
        mesh = load_mesh(path)
        with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(128, 128)),
                             silhouette_width="2") as gpu:
            images = stylizer.run(pipeline, gpu)
        assert np.isfinite(images["color"]).all(), path.name
        assert 0.002 < (images["edges"] > 0.1).mean() < 0.3, path.name  # 0.53 px lines at 128²


def test_check_edges_reports_agreement(cli, tmp_path):
    code, out, err = cli("check-edges", "spot", "--size", "160x120", "--azimuth", "215", "--json",
                         "--save", tmp_path / "maps")
    assert code == 0, err
    report = json.loads(out)
    assert report["f1"] >= report["min_f1"] == 0.99
    assert {"precision", "recall", "f1", "difference", "gpu_ms", "cpu_ms"} <= set(report)
    assert sorted(p.name for p in (tmp_path / "maps").iterdir()) == ["cpu_edges.png", "difference.png",
                                                                   "gpu_edges.png"]
    code, out, _ = cli("check-edges", "spot", "--size", "64x64")
    assert code == 0 and "f1" in out


def test_check_edges_exits_1_when_the_twins_disagree(cli, monkeypatch):
    from npr_post.nodes import sobel_edges

    real = sobel_edges.detect

    def shifted(*args):  # a twin with lines three pixels off
        return np.roll(real(*args), 3, axis=1)

    monkeypatch.setattr(sobel_edges, "detect", shifted)
    code, out, _ = cli("check-edges", "spot", "--size", "96x96", "--azimuth", "215", "--json")
    assert code == 1
    assert json.loads(out)["f1"] < 0.99


def test_check_edges_scores_within_its_tolerance_and_without_the_silhouette(cli, monkeypatch):
    """A twin one pixel off agrees within --tolerance 2 and not within 0; both sides draw
    without gbuffer.silhouette (the same channel merged on both would only inflate the score)."""
    from npr_post.nodes import load_pipeline, sobel_edges
    from npr_post.tools.check_edges import edge_node_pipeline

    assert "silhouette" in load_pipeline("comic").nodes["edges"].inputs
    assert "silhouette" not in edge_node_pipeline(load_pipeline("comic"), "edges").nodes["edges"].inputs
    real = sobel_edges.detect
    monkeypatch.setattr(sobel_edges, "detect", lambda *args: np.roll(real(*args), 1, axis=1))
    for tolerance, expected in (("0", 1), ("2", 0)):
        code, out, err = cli("check-edges", "spot", "--size", "96x96", "--azimuth", "215", "--json",
                             "--tolerance", tolerance)
        assert code == expected, (tolerance, out, err)


def test_check_edges_usage_errors(cli):
    code, _, err = cli("check-edges", "spot", "-p", "toon")
    assert_one_line_error(code, err, 2, "no node 'edges'")
    code, _, err = cli("check-edges", "spot", "--node", "composite")
    assert_one_line_error(code, err, 2, "no 'edges' output")
