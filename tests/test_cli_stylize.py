"""`npr-post stylize`, `nodes` and `pipelines` from the command line."""

from __future__ import annotations

import json

import cv2
import numpy as np
import OpenEXR
import pytest
from conftest import assert_one_line_error, run_subprocess

from npr_post.io.images import srgb_encode

VIEW = ["--size", "96x80", "--azimuth", "215"]


def _png(path):
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    return np.concatenate([image[..., 2::-1], image[..., 3:]], axis=-1)  # BGRA → RGBA


@pytest.mark.parametrize("pipeline", ["toon", "gooch", "hatching"])
def test_mesh_and_saved_gbuffer_give_the_same_image(cli, tmp_path, pipeline):
    # One sample per pixel, as the EXR holds: the same pixels, rendered or read back.
    code, _, err = cli("stylize", "spot", "-p", pipeline, "-o", tmp_path / "direct.png", "--samples", "1", *VIEW)
    assert code == 0, err
    code, _, err = cli("render", "spot", "-o", tmp_path / "spot.exr", *VIEW)
    assert code == 0, err
    code, _, err = cli("stylize", tmp_path / "spot.exr", "-p", pipeline, "-o", tmp_path / "again.png")
    assert code == 0, err
    direct, again = _png(tmp_path / "direct.png"), _png(tmp_path / "again.png")
    np.testing.assert_array_equal(direct, again)
    assert direct.shape == (80, 96, 4) and direct.dtype == np.uint8
    assert set(np.unique(direct[..., 3])) == {0, 255}  # alpha from coverage


def test_exr_output_is_linear_and_the_png_is_its_srgb_encoding(cli, tmp_path):
    assert cli("stylize", "spot", "-p", "gooch", "-o", tmp_path / "c.exr", *VIEW)[0] == 0
    assert cli("stylize", "spot", "-p", "gooch", "-o", tmp_path / "c.png", *VIEW)[0] == 0
    exr = OpenEXR.File(str(tmp_path / "c.exr"), separate_channels=True)
    channels = exr.channels()
    assert sorted(channels) == ["A", "B", "G", "R"]
    assert all(c.pixels.dtype == np.float32 for c in channels.values())
    alpha = channels["A"].pixels
    premultiplied = np.stack([channels[n].pixels for n in "RGB"], axis=-1)
    png = _png(tmp_path / "c.png")
    np.testing.assert_array_equal(png[..., 3], np.round(np.clip(alpha, 0, 1) * 255))
    assert np.all(premultiplied[alpha == 0] == 0)  # EXR colour is premultiplied
    on = alpha > 0
    straight = premultiplied[on] / alpha[on][:, None]
    assert np.abs(png[on][:, :3].astype(int) - np.round(srgb_encode(straight) * 255)).max() <= 1


def test_set_overrides_a_parameter_of_a_bundled_pipeline(cli, tmp_path):
    assert cli("stylize", "spot", "-p", "toon", "-o", tmp_path / "5.png", *VIEW)[0] == 0
    assert cli("stylize", "spot", "-p", "toon", "-o", tmp_path / "2.png", "--set", "toon.levels=2",
               "--set", "toon.base_color=[0.2,0.8,0.3]", *VIEW)[0] == 0
    five, two = _png(tmp_path / "5.png"), _png(tmp_path / "2.png")
    surface = five[..., 3] == 255
    assert len(np.unique(two[surface][:, :3], axis=0)) < len(np.unique(five[surface][:, :3], axis=0))
    assert two[surface][:, 1].mean() > two[surface][:, 0].mean()  # greener


def test_every_pipeline_problem_is_reported_before_any_gl(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[pipeline]\noutputs = { color = "t.color" }\n[nodes.t]\ntype = "toon"\n'
                   'inputs = { ndotl = "gbuffer.ndtol" }\nparams = { level = 3 }\n')
    # No EGL library at all: exit 2 proves validation finished before any context was asked for.
    result = run_subprocess("stylize", "spot", "-p", bad, "-o", tmp_path / "o.png", "--set", "t.ambient=7",
                            env={"NPR_POST_LIBEGL": "libnoegl.so.9"})
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 3 and all(line.startswith("npr-post: error: ") for line in lines)
    assert "did you mean 'ndotl'" in result.stderr and "did you mean 'levels'" in result.stderr
    assert "out of range" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "o.png").exists()


@pytest.mark.parametrize("args,fragment", [
    (["-p", "toonn"], "did you mean 'toon'"),
    (["-p", "toon", "--output", "edges=e.png"], "no output 'edges'"),
    (["-p", "toon", "--output", "e.png"], "NAME=PATH"),
    (["-p", "toon", "--output", "color=x.png"], "already written"),
    (["-p", "toon", "--set", "toon.levels"], "node.param=value"),
])
def test_usage_errors_exit_2(cli, tmp_path, args, fragment):
    code, _, err = cli("stylize", "spot", "-o", tmp_path / "o.png", *args)
    assert_one_line_error(code, err, 2, fragment)


def test_output_format_and_input_protection(cli, tmp_path):
    code, _, err = cli("stylize", "spot", "-p", "toon", "-o", tmp_path / "o.tiff")
    assert_one_line_error(code, err, 2, "image format")
    assert cli("render", "spot", "-o", tmp_path / "g.exr", "--size", "16x16")[0] == 0
    before = (tmp_path / "g.exr").read_bytes()
    code, _, err = cli("stylize", tmp_path / "g.exr", "-p", "toon", "-o", tmp_path / "g.exr")
    assert_one_line_error(code, err, 2, "refusing")
    assert (tmp_path / "g.exr").read_bytes() == before


def test_a_role_the_input_lacks_is_named(cli, tmp_path):
    from npr_post import load_mesh, orbit_camera, render_gbuffer, write_gbuffer

    mesh = load_mesh("spot")
    g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(16, 16)), silhouette_width=None)
    write_gbuffer(g, tmp_path / "g.exr")  # a G-buffer without the silhouette channel
    pipeline = tmp_path / "sil.toml"
    pipeline.write_text('[pipeline]\noutputs = { color = "c.color" }\n[nodes.t]\ntype = "toon"\n'
                        'inputs = { ndotl = "gbuffer.silhouette" }\n[nodes.c]\ntype = "composite"\n'
                        'inputs = { base = "t.color" }\n')
    code, _, err = cli("stylize", tmp_path / "g.exr", "-p", pipeline, "-o", tmp_path / "o.png")
    assert_one_line_error(code, err, 3, "silhouette")
    # An optional input on a missing role reads 0, with a warning: comic works on such a file.
    code, _, err = cli("stylize", tmp_path / "g.exr", "-p", "comic", "-o", tmp_path / "o.png")
    assert code == 0 and "warning: the input has no silhouette: edges.silhouette reads 0" in err


def test_light_relights_a_saved_gbuffer(cli, tmp_path):
    assert cli("render", "spot", "-o", tmp_path / "g.exr", *VIEW)[0] == 0
    assert cli("stylize", tmp_path / "g.exr", "-p", "gooch", "-o", tmp_path / "same.png")[0] == 0
    assert cli("stylize", tmp_path / "g.exr", "-p", "gooch", "-o", tmp_path / "relit.png",
               "--light=-1,0.2,0.5")[0] == 0
    assert cli("stylize", "spot", "-p", "gooch", "-o", tmp_path / "mesh.png", "--light=-1,0.2,0.5", "--samples", "1",
               *VIEW)[0] == 0
    same, relit, mesh = (_png(tmp_path / f"{n}.png").astype(int) for n in ("same", "relit", "mesh"))
    assert np.abs(relit - same).mean() > 2
    assert np.abs(relit - mesh).max() <= 1


def test_nodes_and_pipelines_listings(cli):
    code, out, _ = cli("nodes", "--json")
    nodes = {n["type"]: n for n in json.loads(out)}
    assert {"toon", "gooch", "hatching", "composite"} <= set(nodes)
    levels = next(p for p in nodes["toon"]["params"] if p["name"] == "levels")
    assert levels["default"] == 5 and levels["range"] == "[1, 64]"
    code, out, _ = cli("nodes")
    assert code == 0 and "hatching" in out and "param  spacing" in out
    code, out, _ = cli("pipelines", "--json")
    assert {p["name"] for p in json.loads(out)} >= {"toon", "gooch", "hatching"}
    assert all(p["doc"] for p in json.loads(out))
