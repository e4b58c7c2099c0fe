"""Foreign G-buffers: fractional alpha kept as coverage, normals reconstructed from depth,
deep files flattened, and every real file of ../shared/data/exr/gbuffer stylised."""

from __future__ import annotations

import numpy as np
import OpenEXR
import pytest
from conftest import assert_one_line_error
from helpers import sphere_mesh

from npr_post import orbit_camera, read_gbuffer, render_gbuffer
from npr_post.io.mesh import mesh_from_arrays

W = H = 160


def write_exr(path, channels: dict, header: dict | None = None):
    base = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File({**base, **(header or {})}, {k: np.ascontiguousarray(v) for k, v in channels.items()}).write(str(path))


def _imath(matrix):
    return np.ascontiguousarray(np.asarray(matrix).T, dtype=np.float32)


def _exr_header(g):
    from npr_post.core.camera import to_exr_matrices

    camera, ndc = to_exr_matrices(g.world_to_camera, g.world_to_ndc)
    return {"worldToCamera": _imath(camera), "worldToNDC": _imath(ndc)}


# ---- fractional coverage ------------------------------------------------------------------


def test_fractional_alpha_is_kept_as_coverage_and_reaches_the_colour_alpha(cli, tmp_path):
    z = np.full((12, 16), 3.0, np.float32)
    alpha = np.full((12, 16), 0.4, np.float32)
    alpha[:, :4] = 0.0  # background
    alpha[:, 12:] = 1.0
    write_exr(tmp_path / "soft.exr", {"A": alpha, "Z": z})
    notes = []
    g = read_gbuffer(tmp_path / "soft.exr", assumptions=notes)
    np.testing.assert_array_equal(g.coverage, alpha)
    assert np.all(g.depth[:, 4:] == 3.0) and np.all(g.depth[:, :4] == 1e10)
    assert any("fractional alpha kept" in n for n in notes), notes
    code, _, err = cli("stylize", tmp_path / "soft.exr", "-p", "toon", "-o", tmp_path / "soft.exr.out.exr")
    assert code == 0, err
    a = OpenEXR.File(str(tmp_path / "soft.exr.out.exr")).channels()["RGBA"].pixels[..., 3]
    np.testing.assert_allclose(a[:, 4:12], 0.4, atol=1e-3)
    np.testing.assert_allclose(a[:, 12:], 1.0, atol=1e-3)
    assert np.all(a[:, :4] == 0)


# ---- normals from depth -------------------------------------------------------------------


@pytest.fixture(scope="module")
def sphere_gbuffer():
    vertices, faces = sphere_mesh([0, 0, 0], 1.0, subdivisions=6)
    camera = orbit_camera([0, 0, 0], 1.0, size=(W, H), distance=3.0)
    return render_gbuffer(mesh_from_arrays(vertices, faces), camera)


def _analytic_normals(g):
    """The unit sphere's true camera-space normal at each pixel's surface point."""
    from npr_post.core.gbuffer import Frame, view_vectors

    ray = -view_vectors(Frame.of(g)).astype(np.float64)
    ray /= -ray[..., 2:3]  # z = −1: the point at planar depth Z is Z · ray
    point = ray * g.depth[..., None]
    centre = (g.world_to_camera @ np.array([0, 0, 0, 1.0]))[:3]
    normal = point - centre
    return normal / np.linalg.norm(normal, axis=-1, keepdims=True)


def _interior(coverage, pixels):
    import cv2

    return cv2.erode((coverage > 0).astype(np.uint8), np.ones((2 * pixels + 1, 2 * pixels + 1), np.uint8)) > 0


def _angles(a, b):
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1, 1)))


def test_normals_are_reconstructed_from_depth_and_the_camera(tmp_path, sphere_gbuffer):
    g = sphere_gbuffer
    write_exr(tmp_path / "depth.exr", {"A": g.coverage, "Z": g.depth}, _exr_header(g))
    notes = []
    back = read_gbuffer(tmp_path / "depth.exr", assumptions=notes)
    inside = _interior(g.coverage, 3)
    assert inside.sum() > 5000
    angles = _angles(back.normal[inside].astype(np.float64), _analytic_normals(g)[inside])
    assert (angles <= 2.0).mean() >= 0.98, np.percentile(angles, [50, 98, 100])
    # Near the rim too, the nearer one-sided difference keeps the background out.
    rim = (g.coverage > 0) & ~inside
    rim_angles = _angles(back.normal[rim].astype(np.float64), _analytic_normals(g)[rim])
    assert np.median(rim_angles) < 5.0, np.percentile(rim_angles, [50, 90])
    assert np.all(back.normal[g.coverage == 0] == 0)
    facing = (back.normal * -_analytic_normals(g)).sum(-1)  # never away from the truth
    assert np.all(facing[g.coverage > 0] < 0.5)
    assert any("normals reconstructed from depth" in n and "pixel rays" in n for n in notes), notes


def test_fractional_pixels_take_the_normal_of_the_nearest_solid_one(tmp_path, sphere_gbuffer):
    """A soft rim (alpha < 1, its depth a mixture) is not differenced: its depth may be anything."""
    g = sphere_gbuffer
    soft = (g.coverage > 0) & ~_interior(g.coverage, 2)
    alpha = np.where(soft, np.float32(0.6), g.coverage).astype(np.float32)
    normals = []
    for name, depth in (("true", g.depth), ("mixed", np.where(soft, g.depth + 0.3, g.depth).astype(np.float32))):
        write_exr(tmp_path / f"{name}.exr", {"A": alpha, "Z": depth}, _exr_header(g))
        notes = []
        normals.append(read_gbuffer(tmp_path / f"{name}.exr", assumptions=notes).normal)
    np.testing.assert_array_equal(normals[0], normals[1])
    assert any("those of the nearest pixel with both" in n for n in notes), notes
    assert np.all(normals[0][soft][:, 2] > 0)


def test_half_depth_is_smoothed_before_reconstructing_normals(tmp_path, sphere_gbuffer):
    g = sphere_gbuffer
    covered = g.coverage > 0
    half = np.where(covered, g.depth, 0).astype(np.float16)  # steps of 2^-10 of the depth
    write_exr(tmp_path / "half.exr", {"A": g.coverage, "Z": half}, _exr_header(g))
    notes = []
    back = read_gbuffer(tmp_path / "half.exr", assumptions=notes)
    inside = _interior(g.coverage, 3)
    angles = _angles(back.normal[inside].astype(np.float64), _analytic_normals(g)[inside])
    assert np.median(angles) < 1.5 and (angles <= 5.0).mean() >= 0.9, np.percentile(angles, [50, 90, 100])
    assert any("HALF depth smoothed" in n for n in notes), notes


def test_normals_from_depth_without_a_camera_are_orthographic_and_say_so(tmp_path):
    # A plane tilted about the vertical axis, seen orthographically: z grows to the right.
    h, w = 20, 30
    z = np.broadcast_to(5.0 + np.arange(w, dtype=np.float32) * 0.1, (h, w)).astype(np.float32)
    write_exr(tmp_path / "plane.exr", {"Z": z})
    notes = []
    g = read_gbuffer(tmp_path / "plane.exr", assumptions=notes)
    n = g.normal[g.coverage > 0]
    assert np.all(n[:, 2] > 0) and np.all(n[:, 0] > 0)  # faces the camera, leans toward +x (z grows: farther)
    np.testing.assert_allclose(np.abs(n[:, 1]), 0, atol=1e-5)
    assert np.ptp(n, axis=0).max() < 1e-5  # a plane: one normal everywhere
    assert any("orthographic: no camera" in n for n in notes), notes


def test_light_without_normals_or_depth_is_an_error(cli, tmp_path):
    write_exr(tmp_path / "ids.exr", {"A": np.ones((8, 8), np.float32), "id": np.ones((8, 8), np.float32)})
    code, _, err = cli("stylize", tmp_path / "ids.exr", "-p", "toon", "-o", tmp_path / "o.png", "--light=1,0,1")
    assert_one_line_error(code, err, 3, "neither depth nor normals")


def test_own_files_keep_their_coverage_bit_for_bit(tmp_path, sphere_gbuffer):
    from npr_post import write_gbuffer

    write_gbuffer(sphere_gbuffer, tmp_path / "own.exr")
    notes = []
    back = read_gbuffer(tmp_path / "own.exr", assumptions=notes)
    assert notes == [] and set(np.unique(back.coverage)) == {0.0, 1.0}
    np.testing.assert_array_equal(back.coverage, sphere_gbuffer.coverage)
    np.testing.assert_array_equal(back.normal, sphere_gbuffer.normal)


# ---- normal spaces and camera matrices ----------------------------------------------------

# worldToCamera (OpenGL's): a quarter turn about X (world +Y turns to camera +Z), the eye 5 units back.
QUARTER_TURN = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, -5], [0, 0, 0, 1]], np.float64)


def _normals_facing(share: float, shape=(10, 20)) -> np.ndarray:
    """Unit normals of which the first `share` of the pixels face +Z, the rest away."""
    n = np.empty(shape + (3,), np.float32)
    n[...] = (0.0, 0.8, -0.6)
    n.reshape(-1, 3)[:round(share * n.size / 3)] = (0.0, 0.6, 0.8)
    return n


def _read_normals(tmp_path, name, normal, channel_names=("N.X", "N.Y", "N.Z"), header=None):
    from npr_post.core.camera import to_exr_matrices

    channels = dict(zip(channel_names, np.moveaxis(normal, -1, 0)))
    camera, _ = to_exr_matrices(QUARTER_TURN, np.eye(4))  # the file's conventions: the reader undoes them
    write_exr(tmp_path / name, {"Z": np.full(normal.shape[:2], 5.0, np.float32), **channels},
              {"worldToCamera": _imath(camera), **(header or {})})
    notes = []
    return read_gbuffer(tmp_path / name, assumptions=notes).normal, notes


@pytest.mark.parametrize("share, space", [(0.65, "camera"), (0.55, "world")])
def test_the_normal_space_is_guessed_from_how_many_face_the_camera(tmp_path, share, space):
    """No attribute and no Blender name: more than 60 % of the normals facing +Z are camera space."""
    n = _normals_facing(share)
    normal, notes = _read_normals(tmp_path, "n.exr", n)
    expected = n if space == "camera" else n @ QUARTER_TURN[:3, :3].T.astype(np.float32)
    np.testing.assert_allclose(normal, expected, atol=1e-6)
    assert f"{space}-space normals ({share:.0%} of them face +Z; override with --normal-space)" in notes, notes


def test_the_normal_space_attribute_and_blender_names_outrank_the_guess(tmp_path):
    n = _normals_facing(1.0)  # all facing +Z: the guess would say camera space
    turned = n @ QUARTER_TURN[:3, :3].T.astype(np.float32)
    normal, notes = _read_normals(tmp_path, "attr.exr", n, header={"npr_post/normalSpace": "world"})
    np.testing.assert_allclose(normal, turned, atol=1e-6)
    assert "world-space normals turned into camera space with worldToCamera" in notes, notes
    normal, notes = _read_normals(tmp_path, "blender.exr", n, ("ViewLayer.Normal.X", "ViewLayer.Normal.Y",
                                                               "ViewLayer.Normal.Z"))
    np.testing.assert_allclose(normal, turned, atol=1e-6)
    assert "Blender normals are world space" in notes, notes
    normal, notes = _read_normals(tmp_path, "kept.exr", _normals_facing(0.0), header={"npr_post/normalSpace": "camera"})
    np.testing.assert_allclose(normal, _normals_facing(0.0), atol=1e-6)  # the guess would have said world


@pytest.mark.parametrize("matrices, note", [
    ({"worldToNDC": np.eye(4)}, "ignored worldToNDC: it is only usable with worldToCamera"),
    ({"worldToCamera": np.diag([1.0, 0.0, 1.0, 1.0]), "worldToNDC": np.eye(4)}, "ignored worldToCamera: not invertible"),
    # invertible as a 4×4 (a permutation), but its rotation part is singular
    ({"worldToCamera": np.eye(4)[[0, 3, 2, 1]]}, "ignored worldToCamera: not invertible"),
    ({"worldToCamera": np.full((4, 4), np.inf)}, "ignored worldToCamera: not a finite 4x4 matrix"),
])
def test_unusable_camera_matrices_are_ignored_and_said(cli, tmp_path, matrices, note):
    """Such a file reads as one without a camera (the same G-buffer), and a depth convention that
    needs the camera is refused."""
    z = np.full((6, 8), 5.0, np.float32)
    write_exr(tmp_path / "plain.exr", {"Z": z})
    write_exr(tmp_path / "odd.exr", {"Z": z}, {name: _imath(m) for name, m in matrices.items()})
    notes = []
    odd, plain = read_gbuffer(tmp_path / "odd.exr", assumptions=notes), read_gbuffer(tmp_path / "plain.exr")
    assert note in notes, notes
    np.testing.assert_array_equal(odd.world_to_camera, plain.world_to_camera)
    np.testing.assert_array_equal(odd.world_to_ndc, plain.world_to_ndc)
    code, _, err = cli("stylize", tmp_path / "odd.exr", "-p", "toon", "-o", tmp_path / "o.png",
                       "--depth-convention", "ndc")
    assert_one_line_error(code, err, 3, "needs the worldToCamera and worldToNDC")


# ---- deep files ---------------------------------------------------------------------------


def _deep(values_by_pixel, shape=(2, 3)):
    """{channel: object array of per-pixel sample arrays (None: no samples)}."""
    channels = {}
    for name in ("Z", "A", "R"):
        cells = np.empty(shape, dtype=object)
        for (y, x), samples in values_by_pixel.items():
            cells[y, x] = np.array(samples[name], np.float32)
        channels[name] = cells
    return channels


def test_deep_files_are_flattened_front_to_back(cli, tmp_path):
    channels = _deep({
        (0, 0): {"Z": [5, 2], "A": [1, 0.5], "R": [1, 0.25]},  # stored back to front: sorted by Z
        (0, 1): {"Z": [3], "A": [0.3], "R": [0.3]},  # never reaches alpha 0.5: the front sample's depth
        (1, 2): {"Z": [4, 6, 1], "A": [0.2, 1, 0.25], "R": [0.2, 0.5, 0.25]},
    })
    header = {"compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.deepscanline}
    OpenEXR.File(header, channels).write(str(tmp_path / "deep.exr"))
    notes = []
    g = read_gbuffer(tmp_path / "deep.exr", assumptions=notes)
    np.testing.assert_allclose(g.coverage[0, :2], [1.0, 0.3], atol=1e-6)
    # (1, 2): z 1 (a .25), z 4 (a .2: composited .4), z 6 (a 1: composited 1 → its depth).
    assert g.coverage[1, 2] == pytest.approx(1.0)
    np.testing.assert_allclose([g.depth[0, 0], g.depth[0, 1], g.depth[1, 2]], [2.0, 3.0, 6.0])
    assert g.coverage[1, 0] == 0 and g.depth[1, 0] == 1e10
    assert any(n.startswith("deep part 0 flattened: 6 samples (at most 3 a pixel)") for n in notes), notes
    code, out, err = cli("inspect", tmp_path / "deep.exr")
    assert code == 0, err
    assert "deep samples: 6 (at most 3 a pixel, 3 pixels empty)" in out, out


def test_deep_colour_composites_over(tmp_path):
    """Every other channel is composited like A ("over", premultiplied): at (1, 2), sorted by Z,
    R = 0.25 + 0.75 · (0.2 + 0.8 · 0.5)."""
    from npr_post.io.exr import read_layout, read_pixels

    channels = _deep({(1, 2): {"Z": [4, 6, 1], "A": [0.2, 1, 0.25], "R": [0.2, 0.5, 0.25]}})
    OpenEXR.File({"compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.deepscanline}, channels).write(
        str(tmp_path / "deep.exr"))
    planes = read_pixels(read_layout(tmp_path / "deep.exr"), every_channel=True)
    assert planes["R"][1, 2] == pytest.approx(0.25 + 0.75 * (0.2 + 0.8 * 0.5))
    assert planes["A"][1, 2] == pytest.approx(1.0)
    assert np.isnan(planes["R"][0, 0])  # no samples: background


def test_deep_sample_sizes_are_checked_before_decoding(tmp_path, monkeypatch):
    """The chunk headers' unpacked sizes count toward the limits before the binding decodes."""
    from npr_post.core.errors import InputError
    from npr_post.io.exr import read_layout

    many = {(y, x): {"Z": list(range(1, 201)), "A": [0.01] * 200, "R": [0.0] * 200} for y in range(2) for x in range(3)}
    OpenEXR.File({"compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.deepscanline}, _deep(many)).write(
        str(tmp_path / "deep.exr"))
    layout = read_layout(tmp_path / "deep.exr")
    assert layout.parts[0].deep_bytes == 6 * 200 * 3 * 4
    with pytest.raises(InputError, match="megapixel limit"):
        read_layout(tmp_path / "deep.exr", max_megapixels=1e-3)  # 3600 samples over 4 x 1000


def _deep_file_bytes(tmp_path) -> tuple[bytearray, int]:
    """A valid 40-line deep scanline file (ZIPS: a chunk a line) and where its offset table starts."""
    from npr_post.io.exr.decode import raw_header

    samples = {(y, x): {"Z": [1.0 + y, 2.0 + y], "A": [0.5, 0.5], "R": [0.1, 0.2]} for y in range(40) for x in range(3)}
    path = tmp_path / "valid_deep.exr"
    OpenEXR.File({"compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.deepscanline},
                 _deep(samples, shape=(40, 3))).write(str(path))
    return bytearray(path.read_bytes()), raw_header(path).end


@pytest.mark.parametrize("damage, fragment", [
    ("offset past the end", "deep chunk offset"),
    ("unpacked size of 2^51 bytes", "declares a deep chunk of 2251799813685248 bytes"),
    ("chunk count past the file", "chunk count 1073741824 does not fit the file"),
])
def test_damaged_deep_chunk_tables_are_refused_before_decoding(cli, tmp_path, damage, fragment):
    """A deep file's offset table, chunk headers and chunkCount are read by hand before the
    binding sees the file (it would allocate what they claim): each lie is one line, exit 3."""
    data, table = _deep_file_bytes(tmp_path)
    offsets = np.frombuffer(bytes(data[table:table + 8 * 40]), "<u8")
    assert np.all(np.diff(offsets.astype(np.int64)) > 0) and offsets[-1] < len(data)  # the table we think it is
    if damage == "offset past the end":
        data[table + 8 * 7:table + 8 * 8] = (len(data) + 1000).to_bytes(8, "little")
    elif damage.startswith("unpacked size"):
        # A single-part deep scanline chunk: y (4 bytes), then three 64-bit sizes, the last the
        # unpacked sample data's.
        start = int(offsets[3]) + 4 + 16
        assert int.from_bytes(data[start:start + 8], "little") == 3 * (2 * 4 + 2 * 4 + 2 * 4)  # Z, A, R floats
        data[start:start + 8] = (1 << 51).to_bytes(8, "little")
    else:
        at = data.find(b"chunkCount\0int\0") + len(b"chunkCount\0int\0") + 4
        assert int.from_bytes(data[at:at + 4], "little") == 40
        data[at:at + 4] = (1 << 30).to_bytes(4, "little")
    (tmp_path / "damaged.exr").write_bytes(bytes(data))
    for command in (("inspect",), ("stylize", "-p", "toon", "-o", tmp_path / "out.png")):
        code, _, err = cli(command[0], tmp_path / "damaged.exr", *command[1:])
        assert_one_line_error(code, err, 3, fragment)
    assert not (tmp_path / "out.png").exists()


# ---- every real file ----------------------------------------------------------------------
# Every file under ../shared/data/exr/gbuffer stylising through toon to covered pixels (deep ones
# flattened; the Cryptomatte-only multichannel.exr refused: no depth or normals) is checked in
# tests/test_exr_input.py, from the one batch that already runs them all.
