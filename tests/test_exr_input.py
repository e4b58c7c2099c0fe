"""EXR G-buffers from other tools: roles by name, conventions, and files that fight back."""

from __future__ import annotations

import json
import signal

import numpy as np
import OpenEXR
import pytest
from child_batch import run_batch
from conftest import SHARED_DATA, assert_one_line_error

from npr_post import load_mesh, orbit_camera, read_gbuffer, render_gbuffer, write_gbuffer
from npr_post.io.exr import read_layout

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


@pytest.mark.parametrize("convention", ["inverse", "ndc"])
def test_inverse_and_ndc_depth_read_back_as_planar(tmp_path, native, convention):
    """1/z (inverse) and GL's window depth d = (z_ndc + 1)/2, z_ndc = (P22·(−z) + P23)/z for a
    planar depth z (ndc), computed here from the camera: both read back as the planar depth,
    and the background (no surface, Z = 0 or d = 1 past the far plane) as 1e10."""
    _, g = native
    covered = g.coverage == 1
    projection = g.world_to_ndc @ np.linalg.inv(g.world_to_camera)
    if convention == "inverse":
        stored = np.where(covered, 1.0 / g.depth, 0.0)
    else:
        stored = np.where(covered, ((projection[2, 2] * -g.depth + projection[2, 3]) / g.depth + 1) / 2, 1.0)
    write_exr(tmp_path / "depth.exr", {"A": g.coverage, "Z": stored.astype(np.float32), "N.X": g.normal[..., 0],
                                       "N.Y": g.normal[..., 1], "N.Z": g.normal[..., 2]}, _exr_header(g))
    notes = []
    back = read_gbuffer(tmp_path / "depth.exr", depth_convention=convention, assumptions=notes)
    assert np.abs(back.depth[covered] / g.depth[covered] - 1).max() < 1e-4
    assert (back.depth[~covered] == 1e10).all()
    assert any("ndc depth converted" in n for n in notes) == (convention == "ndc")
    # Our own file read with --depth-convention is read that way too, not as stored.
    own = read_gbuffer(native[0], depth_convention="inverse")
    assert np.abs(own.depth[covered] * g.depth[covered] - 1).max() < 1e-4


def test_coverage_without_alpha_is_where_the_depth_is_a_surface(tmp_path):
    """No A channel: a texel is covered where Z is finite, positive and short of the 1e10
    background; Z = 0, −1, NaN or 1e10 there is background depth, and an A past 1 is 1."""
    z = np.full((4, 4), 2.0, np.float32)
    z[:, 2:] = 1e10
    normal = np.zeros((4, 4), np.float32)
    write_exr(tmp_path / "z.exr", {"Z": z, "N.X": normal, "N.Y": normal, "N.Z": normal + 1})
    assert read_gbuffer(tmp_path / "z.exr").coverage.sum() == 8
    z[0, :] = [0.0, -1.0, np.nan, 3.0]
    alpha = np.full((4, 4), 1.5, np.float32)
    write_exr(tmp_path / "za.exr", {"A": alpha, "Z": z, "N.X": normal, "N.Y": normal, "N.Z": normal + 1})
    back = read_gbuffer(tmp_path / "za.exr")
    assert back.coverage.max() == 1.0
    np.testing.assert_array_equal(back.depth[0, :3], 1e10)
    assert back.depth[0, 3] == 3.0


@pytest.mark.parametrize("channels, roles", [
    (["N.R", "N.G", "N.B", "P.R", "P.G", "P.B"], {"normal": ["N.R", "N.G", "N.B"], "pref": ["P.R", "P.G", "P.B"]}),
    (["normals.X", "normals.Y", "normals.Z"], {"normal": ["normals.X", "normals.Y", "normals.Z"]}),
    (["Normal.R", "Normal.G", "Normal.B", "layer.IndexOB.R"],
     {"normal": ["Normal.R", "Normal.G", "Normal.B"], "id": ["layer.IndexOB.R"]}),
    (["diffuse_albedo.R", "diffuse_albedo.G", "diffuse_albedo.B"],
     {"albedo": ["diffuse_albedo.R", "diffuse_albedo.G", "diffuse_albedo.B"]}),
], ids=["arnold-N-P", "normals-xyz", "normal-rgb-index", "arnold-albedo"])
def test_other_tools_channel_names_get_their_roles(tmp_path, channels, roles):
    """Names as Arnold, Nuke and Blender write them (roles.py's table), besides the depth Z."""
    plane = np.ones((4, 4), np.float32)
    write_exr(tmp_path / "names.exr", {"Z": plane, **{name: plane for name in channels}})
    found = {role: [c.name for c in infos] for role, infos in read_layout(tmp_path / "names.exr").roles.items()}
    assert found == {"depth": ["Z"], **roles}


def test_native_files_read_back_with_no_assumptions(native):
    path, g = native
    notes = []
    back = read_gbuffer(path, assumptions=notes)
    assert notes == []
    for name, array in g.channels().items():
        np.testing.assert_array_equal(back.channels()[name], array)


# Every file of ../shared/data/exr, with the outcome it must have. The npr-post runs go through one
# child process per module (child_batch: a memory and a time limit per file, one crash never hides
# the others); the pytest process itself never decodes a hostile file.


# gbuffer/: roles that read_layout must find (None: the header is refused) and `stylize -p gooch`'s
# exit code, with a fragment of its one error line when that is 3.
GBUFFER = {
    "Cryptomatte/cornellBox_CryptoWildcard.0001.exr": ({"normal": ["normals.X", "normals.Y", "normals.Z"]}, 0, ""),
    # Cryptomatte ids and a beauty only: no depth or normals, a flat card facing the camera
    "Cryptomatte/multichannel.exr": ({"coverage": ["A"], "beauty": ["R", "G", "B", "A"]}, 0, ""),
    "OpenImageIO/rgbaz.exr": ({"depth": ["Z"], "coverage": ["A"]}, 0, ""),
    "OpenImageIO/tinydeep.exr": ({"depth": ["Z"], "coverage": ["A"]}, 0, ""),  # deep: flattened
    "gaffer/channelTestMultiViewNukeCompat.exr": ({"depth": ["rgba.left:Z"], "coverage": ["rgba.left:A"]}, 0, ""),
    "gaffer/channelTestMultiViewNukeSinglePart.exr": ({"depth": ["depth.Z"]}, 0, ""),
    "gaffer/channelTestNukePartPerLayer.exr": ({"depth": ["depth.main:Z"]}, 0, ""),
    "gaffer/imitateProductionLayers2.exr": ({"depth": ["depth_main:depth.Z"]}, 0, ""),
    "gaffer/multipart.exr": ({"depth": ["customDepth:Z"]}, 0, ""),
    "gaffer/representativeDeepImage.exr": ({"depth": ["Z"], "coverage": ["A"]}, 0, ""),  # deep: flattened
    "openexr/sample.exr": ({"depth": ["Z"]}, 0, ""),
    "openexr/v1.7.test.1.exr": ({"depth": ["Z"]}, 0, ""),
    "openexr-images/Balls.exr": ({"depth": ["Z"], "coverage": ["A"]}, 0, ""),  # deep: flattened
    "openexr-images/multipart.0001.exr": ({"depth": ["depth_right:Z"]}, 0, ""),
    "openexr-images/singlepart.0001.exr": ({"depth": ["Z"], "coverage": ["A"]}, 0, ""),
}

# edge/: valid files of unusual structure; `inspect`'s exit code, with a fragment when it is 3.
EDGE = {
    "Cryptomatte/special_chars.exr": (0, ""),
    "OpenImageIO/bad.exr": (0, ""),  # a valid file despite its name
    "OpenImageIO/deep-nosamples.exr": (0, ""),  # deep, flattened: no samples, all background
    "OpenImageIO/deep-onesample.exr": (0, ""),  # deep, flattened
    "OpenImageIO/multipart-preview.exr": (0, ""),
    "OpenImageIO/normal.exr": (0, ""),
    "OpenImageIO/rowsperstrip-zero.exr": (0, ""),
    "OpenImageIO/tiny-az.exr": (0, ""),
    "gaffer/defaultNegativeDisplayWindow.exr": (0, ""),
    "gaffer/floatValues.exr": (0, ""),
    "gaffer/invalidMultiViewAttribute.exr": (0, ""),
    "gaffer/layers.10x10.exr": (0, ""),
    "gaffer/negativeDisplayWindow.exr": (0, ""),
    "gaffer/singlePartBogusName.exr": (0, ""),
    "gaffer/unsupportedMultipart.exr": (0, ""),
    "gaffer/weirdPartNames.exr": (0, ""),
    # A valid deep file whose deepImageState attribute the OpenEXR binding cannot read: refused,
    # though today's line calls the header damaged.
    "openexr/11.deep.exr": (3, "11.deep.exr"),
    "openexr/lineOrder_decreasing.exr": (0, ""),
    "openexr/manifest_id.exr": (0, ""),
    "openexr-images/AllHalfValues.exr": (0, ""),
    "openexr-images/BrightRingsNanInf.exr": (0, ""),
    "openexr-images/ColorCodedLevels.exr": (0, ""),
    # Sub-sampled luminance/chroma channels (RY, BY at 2x2): refused, though today's line calls
    # a channel damaged ("did not arrive in full").
    "openexr-images/Rec709_YC.exr": (3, "Rec709_YC.exr"),
    "openexr-images/WideFloatRange.exr": (0, ""),
    "openexr-images/singlepart.0007.exr": (0, ""),
    "openexr-images/stripes.exr": (0, ""),
    "openexr-images/t08.exr": (0, ""),
    "openexr-images/t09.exr": (0, ""),
    "openexr-images/t13.exr": (0, ""),
    "openexr-images/t14.exr": (0, ""),
    "openexr-images/t15.exr": (0, ""),
    "tinyexr/2by2.exr": (0, ""),
    "tinyexr/flaga.exr": (0, ""),
    "tinyexr/piz-bug-issue-100.exr": (0, ""),
    "tinyexr/tiled_half_1x1_alpha.exr": (0, ""),
}

# bad/: malformed and hostile files. Both `inspect` and `stylize -p toon` must end in exit 3 with
# one error line holding these fragments. The size refusals matter most: a bomb must be refused
# by the estimate, not by a MemoryError that happens to give exit 3 too.
DAMAGED = ("did not arrive in full", "did not arrive in full")  # stylize names the channel too
HEADER = ("damaged header", "damaged header")
CONTRADICTORY = ("contradictory header", "contradictory header")
NOT_EXR = ("not an EXR file", "unsupported format")  # stylize takes a non-EXR input for a mesh
# An unknown compression: OpenEXR 3.5 refuses the header, 3.4 the pixels (either is the file's damage).
UNKNOWN_COMPRESSION = (("damaged header", "did not arrive in full"),) * 2
SIZE = ("megapixel limit", "megapixel limit")
BAD = {
    "OpenImageIO/bomb.exr": SIZE,
    "OpenImageIO/incomplete.exr": DAMAGED,
    "OpenImageIO/partial.exr": DAMAGED,
    "openexr/comp_bad_bounds_piz.exr": HEADER,
    "openexr/comp_bad_neg_bounds_pxr24.exr": HEADER,
    "openexr/comp_bad_pos_bounds_pxr24.exr": HEADER,
    "openexr/comp_early_eof_piz.exr": HEADER,
    "openexr/comp_invalid_unknown.exr": UNKNOWN_COMPRESSION,
    "openexr/comp_short_decode_piz.exr": HEADER,
    "openexr/invalid.exr": ("not an EXR file", "not an EXR file"),
    "openexr/invalid_shared_attrs_multipart.exr": HEADER,
    "openexr/scanline_with_deepscanline_type.exr": CONTRADICTORY,
    "openexr/tiled.exr": DAMAGED,
    "openexr/tiled_with_scanlineimage_type.exr": CONTRADICTORY,
    "openexr/unfinished_multipart.exr": DAMAGED,
    "openexr-images/NULL_pointer": HEADER,
    "openexr-images/README.rst": NOT_EXR,
    "openexr-images/asan_heap-oob_7f171b7ab3a2_937_b4e2415c399c2ab39548de911223769d_exr": DAMAGED,
    "openexr-images/asan_heap-oob_7fce901e7498_737_927b67c9a1ecd5f997d3a2620fdbf639_exr": DAMAGED,
    "openexr-images/clusterfuzz-testcase-minimized-openexr_deeptiles_fuzzer-4690719340756992": NOT_EXR,
    "openexr-images/clusterfuzz-testcase-minimized-openexr_exrheader_fuzzer-5714896743038976": HEADER,
    "openexr-images/heap_overflow_exr": HEADER,
    "openexr-images/imf_test_deep_tile_file_fuzz_broken_exr": CONTRADICTORY,
    "openexr-images/imf_test_tile_file_fuzz_broken_memleak_exr": DAMAGED,
    "openexr-images/memory_DOS_1": SIZE,
    "openexr-images/oom_exr": HEADER,
    "openexr-images/openexr_2.2.0_heap_buffer_overflow_exr": DAMAGED,
    "openexr-images/openexr_2.5.1_null_deref_error": HEADER,
    "openexr-images/poc-bd9579c640a6ee867d140c2a4d3bbd6f0452d4726f3f25ed53bf666f558ed245_min": HEADER,
}
FOLDERS = {"gbuffer": GBUFFER, "edge": EDGE, "bad": BAD}
MUTATIONS = 10  # seeded byte mutations of the native file


def _mutation_command(trial: int) -> str:
    return "inspect" if trial % 2 else "stylize"


def _mutate(data: bytes, rng) -> bytes:
    mutated = bytearray(data)
    for position in rng.integers(0, len(data), size=int(rng.integers(1, 9))):
        mutated[position] = int(rng.integers(0, 256))
    return bytes(mutated)


@pytest.fixture(scope="module")
def batch(tmp_path_factory, native):
    """Every npr-post run of this module's data-driven tests, in one child: key → (Result, output
    path or None). Keys: (folder, command, file) for ../shared/data files present on disk,
    ("mutation", command, trial) for the seeded mutations."""
    folder = tmp_path_factory.mktemp("batch")
    jobs, outputs = {}, {}

    def add(key, argv, output=None):
        jobs[key] = argv
        outputs[key] = output

    root = SHARED_DATA / "exr"
    for name in GBUFFER:
        if (root / "gbuffer" / name).is_file():
            out = folder / f"gbuffer-{len(jobs)}.png"
            add(("gbuffer", "stylize", name), ["stylize", root / "gbuffer" / name, "-p", "gooch", "-o", out], out)
            add(("gbuffer", "inspect", name), ["inspect", root / "gbuffer" / name])
    for name in EDGE:
        if (root / "edge" / name).is_file():
            add(("edge", "inspect", name), ["inspect", root / "edge" / name])
    for name in BAD:
        if (root / "bad" / name).is_file():
            add(("bad", "inspect", name), ["inspect", root / "bad" / name])
            out = folder / f"bad-{len(jobs)}.png"
            add(("bad", "stylize", name), ["stylize", root / "bad" / name, "-p", "toon", "-o", out], out)
    data = native[0].read_bytes()
    rng = np.random.default_rng(1234)
    for trial in range(MUTATIONS):
        target = folder / f"m{trial}.exr"
        target.write_bytes(_mutate(data, rng))
        if _mutation_command(trial) == "inspect":
            add(("mutation", "inspect", trial), ["inspect", target])
        else:
            out = folder / f"m{trial}.png"
            add(("mutation", "stylize", trial), ["stylize", target, "-p", "toon", "-o", out], out)
    results = run_batch(jobs)
    return {key: (results[key], outputs[key]) for key in jobs}


def _result(batch, key):
    """The (Result, output path) of one run; a child that died in it fails the test here."""
    if key not in batch:
        pytest.skip(f"{key[2]} is not in this copy of the shared data "
                    "(test_every_shared_file_has_an_expected_outcome says which)")
    result, out = batch[key]
    assert result.crashed is None, (key, result.describe())
    return result, out


def _assert_no_error_line(result, name):
    errors = [line for line in result.err.splitlines() if line.startswith("npr-post: error")]
    assert result.crashed is None and result.code == 0, (name, result.describe())
    assert not errors and "Traceback" not in result.err, (name, result.err[-500:])


@pytest.mark.shared_data
@pytest.mark.parametrize("folder", sorted(FOLDERS))
def test_every_shared_file_has_an_expected_outcome(shared_data, folder):
    root = shared_data / "exr" / folder
    on_disk = {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()}
    listed = set(FOLDERS[folder])
    assert not on_disk - listed, f"files in {root} with no expected outcome here: {sorted(on_disk - listed)}"
    assert not listed - on_disk, f"files listed here but not in {root}: {sorted(listed - on_disk)}"


@pytest.mark.shared_data
@pytest.mark.parametrize("name", sorted(GBUFFER))
def test_real_gbuffer_files_get_their_roles_and_stylise(shared_data, batch, name):
    roles, code, fragment = GBUFFER[name]
    path = shared_data / "exr" / "gbuffer" / name
    stylized, out = _result(batch, ("gbuffer", "stylize", name))
    inspected, _ = _result(batch, ("gbuffer", "inspect", name))
    if roles is None:  # the header is refused: inspect says so too
        assert_one_line_error(inspected.code, inspected.err, 3, fragment)
    else:
        _assert_no_error_line(inspected, name)
        found = read_layout(path).describe()["roles"]
        for role, channels in roles.items():
            assert found.get(role) == channels, (name, role, found)
    if code == 0:
        _assert_no_error_line(stylized, name)
        assert out.is_file()
        import cv2

        image = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)  # the toon picture has covered pixels
        assert image.ndim == 3 and image.shape[2] == 4 and (image[..., 3] > 0).any(), name
        if "deep" in name.lower() or name.endswith("Balls.exr"):
            assert "flattened" in stylized.err, stylized.err
    else:
        assert_one_line_error(stylized.code, stylized.err, code, fragment)
        assert not out.exists()


@pytest.mark.shared_data
@pytest.mark.parametrize("command", ["inspect", "stylize"])
@pytest.mark.parametrize("name", sorted(BAD))
def test_hostile_files_end_in_exit_3_with_one_line(shared_data, batch, name, command):
    result, out = _result(batch, ("bad", command, name))
    fragment = BAD[name][0 if command == "inspect" else 1]
    accepted = fragment if isinstance(fragment, tuple) else (fragment,)
    assert_one_line_error(result.code, result.err, 3)
    assert any(f.lower() in result.err.lower() for f in accepted), result.err
    assert out is None or not out.exists()


@pytest.mark.shared_data
@pytest.mark.parametrize("name", sorted(EDGE))
def test_edge_files_are_handled_or_refused_clearly(shared_data, batch, name):
    code, fragment = EDGE[name]
    result, _ = _result(batch, ("edge", "inspect", name))
    if code == 0:
        _assert_no_error_line(result, name)
    else:
        assert_one_line_error(result.code, result.err, code, fragment)


@pytest.mark.parametrize("trial", range(MUTATIONS), ids=lambda t: f"m{t}")
def test_seeded_byte_mutations_never_crash(batch, trial):
    command = _mutation_command(trial)
    result, out = _result(batch, ("mutation", command, trial))
    assert result.code in (0, 3), (trial, command, result.describe())
    assert "Traceback" not in result.err
    errors = [line for line in result.err.splitlines() if line.startswith("npr-post: error")]
    assert len(errors) == (1 if result.code == 3 else 0), result.err
    if out is not None:
        assert out.exists() == (result.code == 0)


def test_the_mutations_did_damage_something(batch):
    assert 3 in [result.code for key, (result, _) in batch.items() if key[0] == "mutation"]


def test_the_batch_runner_names_a_crashed_job_and_runs_the_rest():
    """child_batch itself: a segfault, an abort, a hang and an exit each end one child and are
    reported on their own job; the jobs after them still run; fd 2 is captured; the memory limit holds."""
    jobs = {"first": ["ok", "one"], "segv": ["segv"], "after segv": ["ok", "two", "3"], "hang": ["sleep", "30"],
            "abort": ["abort"], "greedy": ["allocate", "4"], "exit": ["exit", "0"], "last": ["ok", "three"]}
    results = run_batch(jobs, seconds=1, memory_bytes=2**31, entry="child_batch:fake_cli")
    assert set(results) == set(jobs)
    assert (results["first"].code, results["first"].out, results["first"].err) == (0, "one\n", "from C: one\n")
    assert results["segv"].code == -signal.SIGSEGV and "SIGSEGV" in results["segv"].crashed
    assert "Fatal Python error" in results["segv"].err  # faulthandler's stack, in that job's own stderr
    assert (results["after segv"].code, results["after segv"].err) == (3, "from C: two\n")
    assert results["hang"].code == -signal.SIGALRM and "timed out" in results["hang"].crashed
    assert results["abort"].code == -signal.SIGABRT
    assert results["exit"].crashed is not None  # exit 0, but the child vanished mid-job: not a success
    assert results["greedy"].code == 1 and "MemoryError" in results["greedy"].err  # 4 GiB over a 2 GiB limit
    assert results["last"].crashed is None and results["last"].out == "three\n"


@pytest.mark.parametrize("command", ["inspect", "stylize"])
def test_an_input_that_is_not_a_regular_file_says_what_it_is(cli, tmp_path, command):
    """A folder or a device given as the EXR is not called missing (found by trying
    `inspect /dev/zero`: "does not exist")."""
    (tmp_path / "shot.exr").mkdir()
    for path, fragment in ((tmp_path / "shot.exr", "is a folder, not a file"), ("/dev/zero", "is not a regular file"),
                           (tmp_path / "gone.exr", "does not exist")):
        args = [command, path] + (["-p", "comic", "-o", tmp_path / "c.png"] if command == "stylize" else [])
        code, _, err = cli(*args)
        assert_one_line_error(code, err, 3, fragment)
    assert not (tmp_path / "c.png").exists()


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


def test_the_textures_are_reserved_from_the_header_while_the_pixels_decode(device, tmp_path):
    """load_input hands `prepare` the G-buffer's size and the roles it will assemble (those the
    pipeline reads), and stylize's reservation leaves its run nothing to allocate: at a size no
    other test uses, so the session's pool holds none of it before. A file that fails before
    its header is checked never calls it."""
    from npr_post.nodes import load_pipeline
    from npr_post.tools.inputs import load_input

    mesh = load_mesh("spot")
    g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(77, 59), azimuth=215))
    path = tmp_path / "native.exr"
    write_gbuffer(g, path)
    pipeline = load_pipeline("comic")  # reads the silhouette and its proximity, not the albedo the file has
    calls = []

    def prepare(stylizer, size, upload_roles):
        calls.append((size, upload_roles & {"silhouette", "silhouette_proximity", "albedo", "beauty"}))
        stylizer.reserve(pipeline, size, encoded={"color"}, upload_roles=upload_roles)

    before = device.pool.created
    loaded = load_input(str(path), pipeline, device=device, roles=pipeline.sources(), prepare=prepare)
    assert calls == [(g.size, {"silhouette", "silhouette_proximity"})]
    created = device.pool.created
    assert created - before > 5  # the upload's planes and the run's textures, made by the reservation
    with loaded.gpu:
        loaded.stylizer.run(pipeline, loaded.gpu, encoded={"color"})
    assert device.pool.created == created

    damaged = tmp_path / "damaged.exr"
    damaged.write_bytes(path.read_bytes()[:40])
    calls.clear()
    with pytest.raises(Exception) as caught:
        load_input(str(damaged), pipeline, device=device, roles=pipeline.sources(), prepare=prepare)
    assert calls == [] and "damaged.exr" in str(caught.value)


def test_a_header_whose_data_does_not_fill_its_window_reserves_nothing(device, tmp_path):
    """A display window larger than the data (a damaged or hostile header as often as a crop)
    gets no textures before its pixels have decoded."""
    from npr_post.nodes import load_pipeline
    from npr_post.tools.inputs import load_input

    depth = np.full((16, 24), 3.0, np.float32)
    path = tmp_path / "cropped.exr"
    write_exr(path, {"Z": depth}, {"dataWindow": ((0, 0), (23, 15)), "displayWindow": ((0, 0), (63, 47))})
    calls = []
    pipeline = load_pipeline("comic")
    loaded = load_input(str(path), pipeline, device=device, roles=pipeline.sources(),
                        prepare=lambda *args, **kwargs: calls.append(args))
    loaded.gpu.release()
    assert calls == [] and loaded.gpu.size == (64, 48)


def test_a_header_up_to_8k_is_prepared_for_if_its_data_fills_its_window_or_in_a_batch():
    from types import SimpleNamespace

    from npr_post.tools.inputs import PREPARE_MAX_PIXELS, preparable

    def layout(width, height, data=None):
        window = (0, 0, width - 1, height - 1)
        part = SimpleNamespace(display_window=window, data_window=data or window)
        return SimpleNamespace(size=(width, height), parts=[part], roles={"depth": [], "silhouette": []})

    assert preparable(layout(1920, 1080)) == ((1920, 1080), {"depth", "silhouette"})
    assert preparable(layout(7680, 4320)) is not None and 7680 * 4320 == PREPARE_MAX_PIXELS
    assert preparable(layout(7681, 4320)) is None
    assert preparable(layout(1920, 1080, data=(0, 0, 99, 99))) is None
    assert preparable(layout(1920, 1080, data=(0, 0, 99, 99)), windowed=True) == ((1920, 1080), {"depth", "silhouette"})
    assert preparable(layout(7681, 4320, data=(0, 0, 99, 99)), windowed=True) is None


@pytest.mark.parametrize("second_window", [(3, 2, 12, 9), (5, 4, 16, 13)])
def test_our_windowed_planes_are_the_placed_channels_with_background_for_nan(second_window):
    """_packed_windows (our own windowed files) against each channel placed in the display
    window by hand (numpy), NaN and the outside made the role's background: one
    window for every channel (merged in one pass), and the depth and UVs in a second part
    with a window of their own (placed component by component)."""
    from types import SimpleNamespace

    from npr_post.core.gbuffer import LAYOUT, ROLES
    from npr_post.io.exr.conventions import _packed_windows
    from npr_post.io.exr.decode import DisplayChannels

    display, first = (0, 0, 17, 13), (3, 2, 12, 9)
    rng = np.random.default_rng(5)
    windows, roles = {}, {}
    for role, (plane, swizzle) in LAYOUT.items():
        part = 1 if role in ("depth", "uv") else 0
        data = second_window if part else first
        roles[role] = []
        for component in swizzle:
            name = f"{role}.{component}"
            pixels = rng.random((data[3] - data[1] + 1, data[2] - data[0] + 1), dtype=np.float32)
            pixels[rng.random(pixels.shape) < 0.1] = np.nan
            windows[name] = (pixels, data)
            roles[role].append(SimpleNamespace(part=part, qualified=name))
    layout = SimpleNamespace(roles=roles)
    packed = _packed_windows(layout, DisplayChannels(display, windows))
    for role, (plane, swizzle) in LAYOUT.items():
        first_component = "xyzw".index(swizzle[0])
        for offset, channel in enumerate(roles[role]):
            pixels, (x0, y0, x1, y1) = windows[channel.qualified]  # (inside the display, whose origin is 0, 0)
            expected = np.full((display[3] + 1, display[2] + 1), ROLES[role][1], np.float32)
            expected[y0:y1 + 1, x0:x1 + 1] = np.where(np.isnan(pixels), ROLES[role][1], pixels)
            np.testing.assert_array_equal(packed[plane][..., first_component + offset], expected,
                                          err_msg=channel.qualified)
