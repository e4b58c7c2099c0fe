"""`npr-post render`: exit codes, one-line errors, safe output files."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh
from conftest import assert_one_line_error, run_subprocess
from helpers import sphere_mesh, write_obj


def _binary_ply(path):
    trimesh.creation.icosphere(2).export(path, encoding="binary")
    return path.read_bytes()


BAD_MESHES = {
    "empty.obj": (b"", "empty"),
    "comments.obj": (b"# nothing here\n# still nothing\n", "no triangles"),
    "garbage.obj": (bytes(np.random.default_rng(1).integers(0, 256, 600, dtype=np.uint8)), "binary"),
    "garbage.ply": (bytes(np.random.default_rng(2).integers(0, 256, 600, dtype=np.uint8)), "not a PLY"),
    "garbage.stl": (bytes(np.random.default_rng(3).integers(0, 256, 600, dtype=np.uint8)), "STL"),
    "garbage.glb": (bytes(np.random.default_rng(4).integers(0, 256, 600, dtype=np.uint8)), "GLB"),
    "nan.obj": (b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or Inf"),
    "inf.obj": (b"v 0 0 0\nv 1 inf 0\nv 0 1 0\nf 1 2 3\n", "NaN or Inf"),
    "index.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "vertex"),
    "index.ply": (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                  b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                  b"0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "face index 7"),
    "degenerate.obj": (b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 1 2\n", "degenerate"),
    "mesh.xyz": (b"0 0 0\n", "unsupported format"),
}


@pytest.mark.parametrize("name", sorted(BAD_MESHES))
def test_bad_meshes_exit_3_with_one_line(cli, tmp_path, name):
    data, fragment = BAD_MESHES[name]
    (tmp_path / name).write_bytes(data)
    code, out, err = cli("render", tmp_path / name, "-o", tmp_path / "out.exr", "--size", "32x32")
    assert_one_line_error(code, err, 3, fragment)
    assert name in err
    assert not (tmp_path / "out.exr").exists()


def test_truncated_binary_ply(cli, tmp_path):
    data = _binary_ply(tmp_path / "full.ply")
    (tmp_path / "cut.ply").write_bytes(data[: len(data) // 2])
    code, _, err = cli("render", tmp_path / "cut.ply", "-o", tmp_path / "out.exr")
    assert_one_line_error(code, err, 3, "cut.ply")


def test_missing_mesh(cli, tmp_path):
    code, _, err = cli("render", tmp_path / "nope.obj", "-o", tmp_path / "out.exr")
    assert_one_line_error(code, err, 3, "does not exist")


@pytest.mark.parametrize("flags,fragment", [
    (["--size", "0x10"], "positive"),
    (["--size", "12"], "WxH"),
    (["--size", "99999x10"], "limit"),
    (["--fov", "180"], "180 degrees"),
    (["--distance", "-1"], "greater than 0"),
    (["--distance", "0.0005"], "between 0.001 and 10000"),
    (["--azimuth", "2e6"], "within ±1e6 degrees"),
    (["--crease-angle", "200"], "between 0 and 180"),
    (["--silhouette-width", "-1"], "between 0 and 32"),
    (["--ortho-height", "0"], "greater than 0"),
    (["--light", "1,2"], "X,Y,Z"),
    (["--light", "0,0,0"], "non-zero"),
    (["--compression", "dwaa"], "invalid choice"),
    (["--bogus"], "unrecognized"),
])
def test_bad_flags_exit_2(cli, tmp_path, flags, fragment):
    code, _, err = cli("render", "spot", "-o", tmp_path / "out.exr", *flags)
    assert_one_line_error(code, err, 2, fragment)


def test_a_size_takes_either_case_of_x(cli, tmp_path):
    from npr_post.io.gbuffer_file import read_camera

    code, _, err = cli("render", "spot", "-o", tmp_path / "out.exr", "--size", "64X48")
    assert code == 0, err
    assert read_camera(tmp_path / "out.exr")[2] == (64, 48)


def test_output_must_be_exr(cli, tmp_path):
    code, _, err = cli("render", "spot", "-o", tmp_path / "out.png")
    assert_one_line_error(code, err, 2, ".exr")


def test_refuses_to_write_over_its_input(cli, tmp_path):
    vertices, faces = sphere_mesh([0, 0, 0], 1, subdivisions=1)
    write_obj(tmp_path / "m.obj", vertices, faces)
    before = (tmp_path / "m.obj").read_bytes()
    os.link(tmp_path / "m.obj", tmp_path / "m.exr")  # the same file under an .exr name
    code, _, err = cli("render", tmp_path / "m.obj", "-o", tmp_path / "m.exr")
    assert_one_line_error(code, err, 2, "refusing")
    assert (tmp_path / "m.obj").read_bytes() == before


def test_failed_write_leaves_no_file_and_keeps_the_old_one(cli, tmp_path, monkeypatch):
    import OpenEXR

    out = tmp_path / "out.exr"
    out.write_bytes(b"previous")

    def crash(self, path):
        with open(path, "wb") as handle:
            handle.write(b"half")
        raise RuntimeError("disk full")

    monkeypatch.setattr(OpenEXR.File, "write", crash)
    code, _, err = cli("render", "spot", "-o", out, "--size", "16x16")
    assert_one_line_error(code, err, 2, "disk full")
    assert out.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.exr"]


def test_missing_output_folder(cli, tmp_path):
    code, _, err = cli("render", "spot", "-o", tmp_path / "no" / "out.exr", "--size", "16x16")
    assert_one_line_error(code, err, 2, "does not exist")


def test_render_writes_the_file_with_normal_permissions(cli, tmp_path):
    code, out, err = cli("render", "spot", "-o", tmp_path / "spot.exr", "--size", "64x48")
    assert code == 0, err
    assert "spot.exr" in out
    mode = (tmp_path / "spot.exr").stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask


@pytest.mark.parametrize("scale,offset", [(1e-4, 0.0), (1e5, 0.0), (1.0, 1e4), (1e-3, -50.0)])
def test_tiny_huge_and_off_centre_models_are_framed(ctx, scale, offset):
    from npr_post import orbit_camera, render_gbuffer
    from npr_post.io.mesh import mesh_from_arrays

    vertices, faces = sphere_mesh([0, 0, 0], 1.0, subdivisions=3)
    mesh = mesh_from_arrays(vertices * scale + offset, faces)
    g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(64, 64)))
    # A sphere exactly fits the frame: its disk covers π/4 of a square image.
    assert abs(g.coverage.mean() - np.pi / 4) < 0.05
    assert np.isfinite(g.depth).all()


def test_entry_point_in_a_subprocess(tmp_path):
    result = run_subprocess("render", "spot", "-o", tmp_path / "s.exr", "--size", "32x32", "--debug")
    assert result.returncode == 0, result.stderr
    assert "OpenGL" in result.stderr  # --debug names the driver
    bad = tmp_path / "bad.obj"
    bad.write_text("# nothing\n")
    result = run_subprocess("render", bad, "-o", tmp_path / "b.exr")
    assert_one_line_error(result.returncode, result.stderr, 3, "no triangles")


def test_no_gl_context_exits_4(tmp_path):
    result = run_subprocess("render", "spot", "-o", tmp_path / "s.exr", env={"NPR_POST_LIBEGL": "libnoegl.so.9"})
    assert_one_line_error(result.returncode, result.stderr, 4, "libnoegl.so.9")
    assert not (tmp_path / "s.exr").exists()


def test_debug_lists_the_gpu_passes(tmp_path):
    """--debug prints the pipeline's GPU passes on the input, numbered, fused: comic's last pass
    carries sobel_edges, toon and composite in one shader."""
    result = run_subprocess("--debug", "stylize", "spot", "-p", "comic", "-o", tmp_path / "c.png", "--size", "32x32")
    assert result.returncode == 0, result.stderr
    listed = [line.split("pass ", 1)[1] for line in result.stderr.splitlines() if line.startswith("npr-post: pass ")]
    assert [entry.split(":")[0] for entry in listed] == [str(k + 1) for k in range(len(listed))]
    assert len(listed) >= 2 and "toon" in listed[-1] and "composite" in listed[-1]
    # At the default 2×2 samples the last pass resolves them; 64 supersamples high, the core is
    # left to the widening (Stage.left_out).
    assert listed[-1].endswith("(resolving 2x2 samples)") and "core" not in listed[0]
