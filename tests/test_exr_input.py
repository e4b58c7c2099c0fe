"""EXR G-buffers from other tools: roles by name, conventions, and files that fight back."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys

import numpy as np
import OpenEXR
import pytest
from conftest import assert_one_line_error

from npr_post import load_mesh, orbit_camera, read_gbuffer, render_gbuffer, write_gbuffer
from npr_post.io.exr import read_layout

LIMIT_BYTES = 3 * 2**30  # address space for a child reading a hostile file
LIMIT_SECONDS = 90


def _limited():
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT_BYTES, LIMIT_BYTES))


def run_limited(*args):
    """`python -m npr_post ARGS` in a child with a memory and a time limit."""
    return subprocess.run([sys.executable, "-m", "npr_post", *map(str, args)], capture_output=True, text=True,
                          timeout=LIMIT_SECONDS, preexec_fn=_limited, env=dict(os.environ))


def write_exr(path, channels: dict, header: dict | None = None):
    base = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File({**base, **(header or {})}, {k: np.ascontiguousarray(v) for k, v in channels.items()}).write(str(path))


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    """A native G-buffer of spot, on disk and in memory."""
    folder = tmp_path_factory.mktemp("native")
    mesh = load_mesh("spot")
    g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(72, 64), azimuth=215))
    write_gbuffer(g, folder / "native.exr")
    return folder / "native.exr", g


def _imath(matrix):
    return np.ascontiguousarray(np.asarray(matrix).T, dtype=np.float32)


def _exr_header(g):
    """worldToCamera and worldToNDC with OpenEXR's meaning, as another tool would write them."""
    from npr_post.core.camera import to_exr_matrices

    camera, ndc = to_exr_matrices(g.world_to_camera, g.world_to_ndc)
    return {"worldToCamera": _imath(camera), "worldToNDC": _imath(ndc)}


def test_blender_layout_gives_the_same_gooch_image(cli, tmp_path, native):
    path, g = native
    world_normal = g.normal @ g.world_to_camera[:3, :3]  # camera → world: the rotation's transpose
    half = lambda a: np.asarray(a, dtype=np.float16)  # noqa: E731
    layer = "RenderLayer"  # any view-layer name, not only ViewLayer
    channels = {
        f"{layer}.Depth.Z": g.depth,
        f"{layer}.Normal.X": world_normal[..., 0].astype(np.float32),
        f"{layer}.Normal.Y": world_normal[..., 1].astype(np.float32),
        f"{layer}.Normal.Z": world_normal[..., 2].astype(np.float32),
        f"{layer}.Combined.B": half(g.coverage * 0.3), f"{layer}.Combined.G": half(g.coverage * 0.5),
        f"{layer}.Combined.R": half(g.coverage * 0.7), f"{layer}.Combined.A": half(g.coverage),
        f"{layer}.UV.U": g.uv[..., 0], f"{layer}.UV.V": g.uv[..., 1],
        f"{layer}.IndexOB.X": g.id,
    }
    write_exr(tmp_path / "blender.exr", channels, _exr_header(g))
    code, out, _ = cli("inspect", tmp_path / "blender.exr", "--json")
    roles = json.loads(out)["roles"]
    assert roles["depth"] == [f"{layer}.Depth.Z"] and roles["normal"][0] == f"{layer}.Normal.X"
    assert roles["coverage"] == [f"{layer}.Combined.A"] and roles["id"] == [f"{layer}.IndexOB.X"]
    for name in ("native", "blender"):
        source = path if name == "native" else tmp_path / "blender.exr"
        code, _, err = cli("stylize", source, "-p", "gooch", "-o", tmp_path / f"{name}.png", "--light=0.4,0.8,0.45")
        assert code == 0, err
    import cv2

    a = cv2.imread(str(tmp_path / "native.png"), cv2.IMREAD_UNCHANGED).astype(int)
    b = cv2.imread(str(tmp_path / "blender.png"), cv2.IMREAD_UNCHANGED).astype(int)
    assert np.abs(a - b).max() <= 2


def test_data_window_half_channels_and_background_from_depth(tmp_path):
    depth = np.full((20, 30), 2.5, np.float16)
    depth[:, :5] = 0  # background as some tools write it
    write_exr(tmp_path / "offset.exr", {"Z": depth},
              {"dataWindow": (np.array([10, 5], np.int32), np.array([39, 24], np.int32)),
               "displayWindow": (np.array([0, 0], np.int32), np.array([49, 39], np.int32))})
    notes = []
    g = read_gbuffer(tmp_path / "offset.exr", assumptions=notes)
    assert g.size == (50, 40)
    assert g.coverage[5:25, 15:40].all() and g.coverage.sum() == 20 * 25
    assert np.all(g.depth[g.coverage == 1] == 2.5) and np.all(g.depth[g.coverage == 0] == 1e10)
    assert any("coverage from depth" in n for n in notes) and any("planar depth" in n for n in notes)


def test_two_candidates_are_an_error_until_mapped(cli, tmp_path):
    z = np.full((8, 8), 3.0, np.float32)
    write_exr(tmp_path / "two.exr", {"beauty.Depth.Z": z, "shadow.Depth.Z": z * 2})
    code, _, err = cli("stylize", tmp_path / "two.exr", "-p", "toon", "-o", tmp_path / "o.png")
    assert_one_line_error(code, err, 3, "two candidates for depth")
    assert "beauty.Depth.Z" in err and "shadow.Depth.Z" in err
    code, _, err = cli("stylize", tmp_path / "two.exr", "-p", "toon", "-o", tmp_path / "o.png",
                       "--map", "depth=shadow.Depth.Z")
    assert code == 0, err
    code, _, err = cli("inspect", tmp_path / "two.exr", "--map", "depth=nope")
    assert_one_line_error(code, err, 2, "no channel 'nope'")


def test_packed_and_world_normals_and_euclidean_depth(tmp_path, native):
    _, g = native
    covered = g.coverage == 1
    # Packed camera-space normals: n' = (n + 1) / 2.
    packed = np.where(covered[..., None], (g.normal + 1) / 2, 0).astype(np.float32)
    # Euclidean depth: distance along each pixel's ray.
    projection = g.world_to_ndc @ np.linalg.inv(g.world_to_camera)
    h, w = g.depth.shape
    cols, rows = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)
    rx, ry = (cols * 2 - 1) / projection[0, 0], (1 - rows * 2) / projection[1, 1]
    distance = np.where(covered, g.depth * np.sqrt(rx * rx + ry * ry + 1), 1e10).astype(np.float32)
    write_exr(tmp_path / "conv.exr", {"A": g.coverage, "Z": distance, "N.X": packed[..., 0], "N.Y": packed[..., 1],
                                      "N.Z": packed[..., 2]}, _exr_header(g))
    notes = []
    back = read_gbuffer(tmp_path / "conv.exr", depth_convention="euclidean", assumptions=notes)
    assert np.abs(back.depth[covered] / g.depth[covered] - 1).max() < 1e-4
    assert np.abs(back.normal[covered] - g.normal[covered]).max() < 1e-3
    assert any("packed" in n for n in notes) and any("euclidean depth converted" in n for n in notes)


def test_native_files_read_back_with_no_assumptions(native):
    path, g = native
    notes = []
    back = read_gbuffer(path, assumptions=notes)
    assert notes == []
    for name, array in g.channels().items():
        np.testing.assert_array_equal(back.channels()[name], array)


@pytest.mark.shared_data
def test_real_gbuffer_files_get_their_roles_and_stylise(shared_data, tmp_path):
    expected = {
        "OpenImageIO/rgbaz.exr": {"depth": ["Z"], "coverage": ["A"]},
        "openexr/v1.7.test.1.exr": {"depth": ["Z"]},
        "openexr/sample.exr": {"depth": ["Z"]},
        "gaffer/multipart.exr": {"depth": ["customDepth:Z"]},
        "gaffer/imitateProductionLayers2.exr": {"depth": ["depth_main:depth.Z"]},
        "gaffer/channelTestNukePartPerLayer.exr": {"depth": ["depth.main:Z"]},
        "gaffer/channelTestMultiViewNukeSinglePart.exr": {"depth": ["depth.Z"]},
        "openexr-images/singlepart.0001.exr": {"depth": ["Z"], "coverage": ["A"]},
        "openexr-images/multipart.0001.exr": {"depth": ["depth_right:Z"]},
        "Cryptomatte/cornellBox_CryptoWildcard.0001.exr": {"normal": ["normals.X", "normals.Y", "normals.Z"]},
    }
    for name, roles in expected.items():
        path = shared_data / "exr" / "gbuffer" / name
        if not path.exists():
            continue
        found = read_layout(path).describe()["roles"]
        for role, channels in roles.items():
            assert found.get(role) == channels, (name, role, found)
        result = run_limited("stylize", path, "-p", "gooch", "-o", tmp_path / "out.png")
        assert result.returncode == 0, (name, result.stderr)
        assert "Traceback" not in result.stderr


BAD = "bad"


def _files(shared_data, folder):
    root = shared_data / "exr" / folder
    return sorted(p for p in root.rglob("*") if p.is_file())


@pytest.mark.shared_data
def test_hostile_files_end_in_exit_3_with_one_line(shared_data, tmp_path):
    files = _files(shared_data, BAD)
    assert files
    for path in files:
        for command in (["inspect", path], ["stylize", path, "-p", "toon", "-o", tmp_path / "o.png"]):
            result = run_limited(*command)
            assert result.returncode == 3, (path.name, command[0], result.returncode, result.stderr[-500:])
            lines = [line for line in result.stderr.splitlines() if line.startswith("npr-post: error")]
            assert len(lines) == 1 and "Traceback" not in result.stderr, (path.name, result.stderr[-500:])
            assert not (tmp_path / "o.png").exists()


@pytest.mark.shared_data
def test_edge_files_are_handled_or_refused_clearly(shared_data):
    for path in _files(shared_data, "edge"):
        result = run_limited("inspect", path)
        assert result.returncode in (0, 3), (path.name, result.returncode, result.stderr[-300:])
        assert "Traceback" not in result.stderr
        if result.returncode == 3:
            assert len([l for l in result.stderr.splitlines() if l.startswith("npr-post: error")]) == 1


def test_seeded_byte_mutations_never_crash(tmp_path, native):
    path, _ = native
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(1234)
    outcomes = []
    for trial in range(10):
        mutated = bytearray(data)
        for position in rng.integers(0, len(data), size=int(rng.integers(1, 9))):
            mutated[position] = int(rng.integers(0, 256))
        target = tmp_path / f"m{trial}.exr"
        target.write_bytes(bytes(mutated))
        command = ["inspect", target] if trial % 2 else ["stylize", target, "-p", "toon", "-o", tmp_path / "o.png"]
        result = run_limited(*command)
        outcomes.append(result.returncode)
        assert result.returncode in (0, 3), (trial, result.returncode, result.stderr[-400:])
        assert "Traceback" not in result.stderr
        errors = [line for line in result.stderr.splitlines() if line.startswith("npr-post: error")]
        assert len(errors) == (1 if result.returncode == 3 else 0)
    assert 3 in outcomes  # the mutations did damage something


def test_map_checks_its_channel_count(cli, tmp_path, native):
    path, _ = native
    code, _, err = cli("inspect", path, "--map", "normal=N.X")
    assert_one_line_error(code, err, 2, "normal takes 3 channels, got 1")
    code, _, err = cli("inspect", path, "--map", "depth=Z,A")
    assert_one_line_error(code, err, 2, "depth takes 1 channel, got 2")


def test_inputs_without_a_silhouette_still_check_and_tune(cli, tmp_path, native):
    path, g = native
    bare = tmp_path / "bare.exr"
    write_exr(bare, {"A": g.coverage, "Z": g.depth, "N.X": g.normal[..., 0], "N.Y": g.normal[..., 1],
                     "N.Z": g.normal[..., 2]}, _exr_header(g))
    code, out, err = cli("check-edges", bare, "--json")
    assert code == 0, err
    assert json.loads(out)["f1"] >= 0.99
    code, out, err = cli("tune", bare, "--sweep", "edges.depth_threshold=0.05,0.2", "-o", tmp_path / "t")
    assert code == 0, err
    assert "against the OpenCV twin instead" in err and "scored against opencv" in out


def test_singular_matrices_are_ignored_with_a_note(tmp_path):
    z = np.full((6, 6), 2.0, np.float32)
    write_exr(tmp_path / "singular.exr", {"Z": z}, {"worldToCamera": np.zeros((4, 4), np.float32),
                                                   "worldToNDC": np.eye(4, dtype=np.float32)})
    notes = []
    g = read_gbuffer(tmp_path / "singular.exr", assumptions=notes)
    assert any("worldToCamera" in n for n in notes) and np.all(g.depth == 2.0)


def test_multi_view_files_read_the_chosen_view(cli, tmp_path):
    z = np.full((4, 5), 2.0, np.float32)
    write_exr(tmp_path / "views.exr", {"Z": z, "left.Z": z * 3}, {"multiView": ["right", "left"]})
    assert read_gbuffer(tmp_path / "views.exr").depth.max() == 2.0  # the default (first) view
    assert read_gbuffer(tmp_path / "views.exr", view="left").depth.max() == 6.0
    code, out, _ = cli("inspect", tmp_path / "views.exr", "--view", "left", "--json")
    assert code == 0 and json.loads(out)["roles"]["depth"] == ["left.Z"]
    code, _, err = cli("inspect", tmp_path / "views.exr", "--view", "centre")
    assert_one_line_error(code, err, 2, "no view 'centre'")
