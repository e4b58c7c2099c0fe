"""Passes drawn only inside their bbox (npr_post.core.bbox): bit for bit the result of drawing
every pass over the whole image, with every texel a run does not write poisoned."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import sphere_mesh

from npr_post import Stylizer, load_pipeline, orbit_camera
from npr_post.core.bbox import downscaled, edge_texels, grow, outside, union
from npr_post.core.camera import ChunkedPoints, box_points, screen_box
from npr_post.gpu.executor import Executor, reads_position
from npr_post.gpu.textures import read_value
from npr_post.graph.pipeline import bundled_pipelines
from npr_post.io.mesh import mesh_from_arrays


def test_grow_clamps_to_the_image_and_gives_none_for_all_of_it():
    assert grow((10, 20, 5, 6), 3, (100, 50)) == (7, 17, 11, 12)
    assert grow((1, 2, 5, 6), 3, (100, 50)) == (0, 0, 9, 11)
    assert grow((90, 40, 10, 10), 3, (100, 50)) == (87, 37, 13, 13)
    assert grow((2, 2, 96, 46), 2, (100, 50)) is None
    assert grow((0, 0, 0, 0), 2, (100, 50)) == (0, 0, 2, 2)
    assert grow((100, 50, 0, 0), 1, (100, 50)) == (99, 49, 1, 1)  # an empty box at the far edges
    assert grow((100, 10, 0, 5), 0, (100, 50)) == (100, 10, 0, 5)
    assert grow((0, 10, 100, 40), 0, (100, 50)) == (0, 10, 100, 40)  # all but the bottom rows: a box
    assert edge_texels((5, 7, 3, 2)) == (5, 7, 7, 8)
    assert edge_texels((5, 7, 0, 0)) == (5, 7, 5, 7)  # an empty box reads its corner texel


def test_union_and_downscaled():
    assert union([(10, 20, 5, 5), (0, 30, 2, 2)]) == (0, 20, 15, 12)
    # Samples 8..17 of a 2× image are output pixels 4..8; one more each side: 3..9.
    assert downscaled((8, 8, 10, 10), 2, (50, 50)) == (3, 3, 7, 7)
    assert downscaled((9, 9, 9, 9), 2, (50, 50)) == (3, 3, 7, 7)
    # Samples 9..18 are output pixels 4..9 (sample 18 is pixel 9's): 3..10, grown.
    assert downscaled((9, 9, 10, 10), 2, (50, 50)) == (3, 3, 8, 8)
    assert downscaled((0, 0, 7, 7), 3, (50, 50)) == (0, 0, 4, 4)  # samples 0..6: pixels 0..2


@pytest.mark.parametrize("box", [(10, 20, 5, 6), (0, 0, 5, 50), (0, 0, 100, 6), (95, 44, 5, 6), (30, 10, 0, 0)])
def test_the_strips_outside_a_box_cover_the_rest_of_the_image_once(box):
    size = (100, 50)
    count = np.zeros((size[1], size[0]), int)
    x, y, w, h = box
    count[y:y + h, x:x + w] += 1
    for sx, sy, sw, sh in outside(box, size):
        count[sy:sy + sh, sx:sx + sw] += 1
    assert (count == 1).all()


@pytest.mark.parametrize("shuffled", [False, True])
def test_chunked_points_give_the_exact_screen_box(shuffled):
    """ChunkedPoints projects only the runs that can hold an extreme point, and gets the very
    box of projecting every point, for a coherent vertex order and a shuffled one."""
    rng = np.random.default_rng(3)
    vertices, _ = sphere_mesh([0.2, -0.1, 0.0], 1.0, subdivisions=7)  # 163,842 vertices
    points = np.asarray(vertices, np.float32)
    if shuffled:
        points = points[rng.permutation(len(points))]
    chunked = box_points(points)
    assert isinstance(chunked, ChunkedPoints) and len(chunked) == -(-len(points) // 64)
    for _ in range(24):
        look_at = rng.uniform(-1.5, 1.5, 3) * [1, 1, 0]
        camera = orbit_camera(look_at, 1.0, size=(640, 360), distance=rng.uniform(2.2, 5.0),
                              azimuth=rng.uniform(0, 360), elevation=rng.uniform(-80, 80))
        assert screen_box(chunked, camera) == screen_box(points, camera)
    inside = orbit_camera([0, 0, 0], 1.0, size=(64, 48), distance=0.5)  # the eye inside the sphere
    assert screen_box(chunked, inside) is None and screen_box(points, inside) is None
    assert box_points(points[:100]).shape == (100, 3)  # small meshes keep every point


def test_which_nodes_look_at_the_pixel_position():
    from npr_post.nodes import REGISTRY as NODE_TYPES

    assert reads_position(NODE_TYPES["hatching"]) and reads_position(NODE_TYPES["paper"])
    for name in ("sobel_edges", "toon", "composite", "gooch"):  # (gooch reads the view vector as an input)
        assert not reads_position(NODE_TYPES[name]), name


POISON, BYTE_POISON = 1000.0, 0xFF  # what _poison_free_textures writes into float and 8-bit texels


def _poison_free_textures(pool) -> None:
    """Every free float or 8-bit texture of the pool set to 1000 (0xFF bytes for 8 bits): a
    run that reads a texel it did not write then differs from one that writes all of them.
    (Not NaN: GLSL's max, as the widening takes it, drops a NaN operand.)"""
    import moderngl

    for textures in pool._free.values():
        for texture in textures:
            if isinstance(texture, moderngl.Texture) and texture.samples == 0:
                width, height = texture.size
                if texture.dtype == "f4":
                    texture.write(np.full(width * height * texture.components, POISON, np.float32).tobytes())
                elif texture.dtype == "f1":
                    texture.write(bytes([BYTE_POISON]) * (width * height * texture.components))


def _stale_outside(value) -> bool:
    """Whether every texel of `value`'s texture outside its box still holds the poison the
    pool handed over (_poison_free_textures), and some texel inside does not."""
    texture = value.texture
    texels = np.frombuffer(texture.read(), np.float32 if texture.dtype == "f4" else np.uint8)
    texels = texels.reshape(texture.height, texture.width, texture.components)
    poison = POISON if texture.dtype == "f4" else BYTE_POISON
    x, y, width, height = value.bbox
    outside = np.ones(texels.shape[:2], bool)
    outside[y:y + height, x:x + width] = False
    return bool((texels[outside] == poison).all() and (texels[~outside] != poison).any())


def _runnable_on_a_mesh():
    return [name for name in bundled_pipelines() if name != "lines_over_beauty"]  # (a foreign render's beauty)


@pytest.mark.parametrize("samples, silhouette", [(1, "8"), (1, None), (2, "2")])
@pytest.mark.parametrize("shift", [0.0, 1.1])  # centred, and partly off the image's right edge
def test_every_bundled_pipeline_gives_the_same_bytes_inside_its_bboxes(device, samples, silhouette, shift):
    """(Without the silhouette pass, the G-buffer's bbox is the mesh's box and a pixel: then a
    reach declared too short, or a bbox grown too little, shows.)"""
    vertices, faces = sphere_mesh([shift, 0.1, 0.0], 0.45, subdivisions=4)
    mesh = mesh_from_arrays(vertices, faces)
    camera = orbit_camera([0, 0, 0], 1.0, size=(400, 300), distance=3.0, azimuth=20)  # (lines several px wide)
    stylizer = Stylizer(device)
    boxed, whole = stylizer.upload_mesh(mesh), stylizer.upload_mesh(mesh)
    whole.box_points = None  # no bbox: every pass over the whole image, as before
    try:
        for name in _runnable_on_a_mesh():
            # Lines about 6 px wide, so that the widening reads 3 texels out at this size.
            nodes = load_pipeline(name).nodes
            pipeline = load_pipeline(name, [f"{node}.line_width=10" for node, spec in nodes.items()
                                            if spec.type.name == "sobel_edges"])
            encoded = {n for n in pipeline.outputs if pipeline.output_is_color(n)}
            results = []
            for gpu_mesh in (whole, boxed):  # (the whole image first: the boxed run then gets its poisoned textures)
                _poison_free_textures(device.pool)  # (the G-buffer's own texels outside its box too)
                with stylizer.render(gpu_mesh, camera, silhouette_width=silhouette, samples=samples,
                                     albedo="albedo" in pipeline.sources()) as gpu:
                    assert (gpu.bbox is None) == (gpu_mesh is whole)
                    _poison_free_textures(device.pool)
                    results.append(stylizer.run(pipeline, gpu, encoded=encoded))
            for output in results[1]:
                assert np.abs(results[0][output]).max() <= 255  # (no poisoned texel in the whole-image run)
                np.testing.assert_array_equal(results[0][output], results[1][output], err_msg=f"{name}.{output}")
    finally:
        boxed.release()
        whole.release()


@pytest.mark.parametrize("samples", [1, 2])
def test_a_rendered_gbuffer_reads_back_whole(device, samples):
    """The G-buffer pass draws only inside its box and leaves the texels outside stale (here
    poisoned); a read-back fills them first (GpuGBuffer.complete), so every role, the
    supersampled coverage included, reads back as a render over the whole image gives it."""
    vertices, faces = sphere_mesh([0.3, 0.1, 0.0], 0.45, subdivisions=4)
    mesh = mesh_from_arrays(vertices, faces)
    camera = orbit_camera([0, 0, 0], 1.0, size=(200, 150), distance=3.0, azimuth=20)
    stylizer = Stylizer(device)
    boxed, whole = stylizer.upload_mesh(mesh), stylizer.upload_mesh(mesh)
    whole.box_points = None
    try:
        results = []
        for gpu_mesh in (whole, boxed):
            _poison_free_textures(device.pool)
            with stylizer.render(gpu_mesh, camera, silhouette_width="2", samples=samples, albedo=True) as gpu:
                assert (gpu.bbox is None) == (gpu_mesh is whole)
                if gpu_mesh is boxed:  # a read that skips the fill is refused, not wrong
                    boxed_roles = {name: value for name, value in gpu.roles.items() if value.bbox is not None}
                    assert {"depth", "normal", "coverage", "silhouette"} <= set(boxed_roles)
                    assert [name for name, value in boxed_roles.items() if not _stale_outside(value)] == []
                    with pytest.raises(ValueError, match="stale"):
                        read_value(gpu.roles["depth"], "float")
                coverage = stylizer.coverage(gpu)
                results.append((stylizer.read(gpu), coverage))
        (whole_gbuffer, whole_coverage), (boxed_gbuffer, boxed_coverage) = results
        np.testing.assert_array_equal(whole_coverage, boxed_coverage)
        for role in ("depth", "normal", "pref", "uv", "ndotl", "id", "coverage", "silhouette", "albedo"):
            np.testing.assert_array_equal(getattr(whole_gbuffer, role), getattr(boxed_gbuffer, role), err_msg=role)
    finally:
        boxed.release()
        whole.release()


def test_comic_draws_every_pass_inside_a_box_smaller_than_the_image(device, monkeypatch):
    """The lever itself: each of comic's passes is scissored (on llvmpipe a pass pays for
    every tile it covers), and so are sketch's hatching, technical's gooch and cel's highlights,
    which look at the position only where their result is not 0 (NodeType.zero_where); pencil's
    paper, whose grain covers the background too, is not."""
    vertices, faces = sphere_mesh([0.0, 0.0, 0.0], 0.4, subdivisions=4)
    mesh = mesh_from_arrays(vertices, faces)
    camera = orbit_camera([0, 0, 0], 1.0, size=(200, 120), distance=3.0)
    boxes = []
    real = Executor._pass_bbox

    def spy(gpu_pass, step_boxes):
        box = real(gpu_pass, step_boxes)
        boxes.append((gpu_pass.label, box))
        return box

    monkeypatch.setattr(Executor, "_pass_bbox", staticmethod(spy))
    stylizer = Stylizer(device)
    with stylizer.render(mesh, camera, silhouette_width="2") as gpu:
        stylizer.run(load_pipeline("comic"), gpu, names={"color"})
        assert len(boxes) >= 3
        for label, box in boxes:
            assert box is not None and box[2] * box[3] < 0.5 * 200 * 120, label
        # (nodes that look at the position, but give 0 where their coverage or base is 0)
        for name, node in (("sketch", "hatching"), ("technical", "gooch"), ("cel", "highlights")):
            boxes.clear()
            stylizer.run(load_pipeline(name), gpu, names={"color"})
            assert [box for label, box in boxes if node in label] and all(box for _, box in boxes), name
        boxes.clear()
        stylizer.run(load_pipeline("pencil"), gpu, names={"color"})
        assert any(box is None for label, box in boxes if "paper" in label)


@pytest.mark.parametrize("width, reach", [("8", 0.0), ("2", 12.0)])
def test_a_rendered_gbuffers_bbox_holds_everything_but_the_background(device, width, reach):
    """Every texel outside the bbox, and its edge, holds SPEC §2's background values; the
    silhouette's quads (8 px lines, or a 12 px proximity) reach past the mesh's box."""
    from npr_post.core.gbuffer import BACKGROUND_DEPTH

    vertices, faces = sphere_mesh([0.3, 0.0, 0.0], 0.5, subdivisions=4)
    camera = orbit_camera([0, 0, 0], 1.0, size=(240, 160), distance=3.0)
    stylizer = Stylizer(device)
    with stylizer.render(mesh_from_arrays(vertices, faces), camera, silhouette_width=width,
                         silhouette_reach=reach, albedo=True) as gpu:
        x, y, w, h = gpu.bbox
        gbuffer = stylizer.read(gpu)
    inside = np.zeros((160, 240), bool)
    inside[y + 1:y + h - 1, x + 1:x + w - 1] = True  # (rows are window y: the passes flip y)
    planes = {"coverage": gbuffer.coverage, "normal": gbuffer.normal, "ndotl": gbuffer.ndotl, "uv": gbuffer.uv,
              "pref": gbuffer.pref, "id": gbuffer.id, "silhouette": gbuffer.silhouette,
              "albedo": gbuffer.albedo, "depth": gbuffer.depth - BACKGROUND_DEPTH}
    if reach:
        planes["proximity"] = gbuffer.silhouette_proximity
    for name, plane in planes.items():
        assert plane is not None, name
        assert (plane[~inside] == 0).all(), name
    assert gbuffer.silhouette.max() > 0
    covered_cols = np.nonzero(gbuffer.coverage.any(axis=0))[0]
    reaching = gbuffer.silhouette_proximity if reach else gbuffer.silhouette
    lined_cols = np.nonzero(reaching.any(axis=0))[0]
    assert lined_cols.min() < covered_cols.min() - 2  # the quads do reach out


def test_of_arrays_finds_what_differs_from_the_first_texel_bit_for_bit():
    from npr_post.core.bbox import of_arrays

    size = (40, 30)
    planes = np.zeros((30, 40, 4), np.float32)
    plane = np.full((30, 40), np.nan, np.float32)
    assert of_arrays([planes, plane], size) == (0, 0, 1, 1)  # all background (NaN equal to NaN)
    planes[5, 7, 2] = 1.0
    plane[20, 30] = 2.0
    assert of_arrays([planes, plane], size) == (6, 4, 26, 18)  # texels 7..30 × 5..20, one more each side
    planes[12, 3, 0] = -0.0  # another bit pattern than +0
    assert of_arrays([planes, plane], size) == (2, 4, 30, 18)
    planes[0, 0, 1] = 5.0  # the corner on the surface: everything else differs from it
    assert of_arrays([planes], size) is None


def test_of_arrays_takes_a_known_foreground_box_without_searching():
    """`known`: outside it every array holds one value a channel (an autocropped file's data
    window): the box is it grown by a texel, unsearched. A known box that holds the first
    texel says nothing of that value: the arrays are searched."""
    from npr_post.core.bbox import of_arrays

    rng = np.random.default_rng(7)
    size = (50, 40)
    planes = np.zeros((40, 50, 4), np.float32)
    plane = np.zeros((40, 50), np.float32)
    planes[10:25, 12:30] = rng.random((15, 18, 4), dtype=np.float32)
    plane[8, 33] = 1.0
    full = of_arrays([planes, plane], size)
    assert full == (11, 7, 24, 19)
    assert of_arrays([planes, plane], size, known=(12, 8, 33, 24)) == full
    assert of_arrays([planes, plane], size, known=(5, 3, 45, 35)) == (4, 2, 43, 35)
    assert of_arrays([planes, plane], size, known=(5, 3, 60, 35)) == (4, 2, 46, 35)  # clipped to the image
    assert of_arrays([planes, plane], size, known=(0, 0, 29, 24)) == full  # holds texel (0, 0): searched


def _sphere_gbuffer(stylizer):
    """A CPU G-buffer as an EXR's would be (read back from a render): a sphere off centre at
    300×200, its silhouette and proximity (16 px out) and albedo."""
    vertices, faces = sphere_mesh([0.5, 0.2, 0.0], 0.4, subdivisions=4)
    camera = orbit_camera([0, 0, 0], 1.0, size=(300, 200), distance=3.0)
    with stylizer.render(mesh_from_arrays(vertices, faces), camera, silhouette_width="2", silhouette_reach=16.0,
                         albedo=True) as gpu:
        return stylizer.read(gpu)


def test_an_upload_writes_only_its_box_and_reads_back_whole(device):
    """An upload writes each texture only inside the bbox of its arrays: the texels outside
    keep the poison the pool handed over (read from the textures themselves), each role says
    they are stale (TextureValue.bbox), and a read-back fills them first, so every role reads
    back as uploaded. (That the pipelines give the bytes of an upload that writes every texel
    is test_an_uploaded_gbuffers_bbox_changes_no_byte.)"""
    stylizer = Stylizer(device)
    gbuffer = _sphere_gbuffer(stylizer)
    _poison_free_textures(device.pool)
    with stylizer.upload(gbuffer) as gpu:
        box = gpu.bbox
        assert box is not None and box[2] * box[3] < 0.5 * 300 * 200
        assert {value.bbox for value in gpu.roles.values()} == {box}
        for name, value in gpu.roles.items():
            assert _stale_outside(value), name
        with pytest.raises(ValueError, match="stale"):
            read_value(gpu.roles["depth"], "float")
        back = stylizer.read(gpu)
    for role in ("depth", "normal", "pref", "uv", "ndotl", "id", "coverage", "silhouette", "albedo",
                 "silhouette_proximity"):
        np.testing.assert_array_equal(getattr(back, role), getattr(gbuffer, role), err_msg=role)


def test_completing_some_roles_fills_only_their_textures(device):
    """GpuGBuffer.complete(names) fills the textures of the roles named and no other: the
    coverage's texture (pref_coverage) is filled, so pref, which shares it, is whole too, and
    reads back as uploaded over every texel (the poisoned stale ones included); the depth's
    texture is not drawn into, and depth still says it is stale outside the box."""
    stylizer = Stylizer(device)
    gbuffer = _sphere_gbuffer(stylizer)
    _poison_free_textures(device.pool)
    with stylizer.upload(gbuffer) as gpu:
        box = gpu.bbox
        assert box is not None
        gpu.complete(["coverage"])
        assert gpu.roles["coverage"].bbox is None and gpu.roles["pref"].bbox is None
        assert gpu.roles["depth"].bbox == box and gpu.roles["normal"].bbox == box
        np.testing.assert_array_equal(read_value(gpu.roles["coverage"], "float"), gbuffer.coverage)
        np.testing.assert_array_equal(read_value(gpu.roles["pref"], "vec3"), gbuffer.pref)
        with pytest.raises(ValueError, match="stale"):
            read_value(gpu.roles["depth"], "float")
        gpu.complete()
        assert all(value.bbox is None for value in gpu.roles.values())
        np.testing.assert_array_equal(read_value(gpu.roles["depth"], "float"), gbuffer.depth)


def test_a_covered_border_uploads_whole(device):
    """A G-buffer whose border is on the surface and the same everywhere (an opaque backdrop
    facing the camera, no UVs or rest positions): a box of what differs would say nothing of
    the coverage outside it, and gooch (whose specular turns with the view vector pixel by
    pixel) and hatching (strokes across the screen) must shade the whole backdrop. The upload
    writes every texel, with no box, and each node agrees with its numpy twin over the whole
    image. (Found in review: the box had been taken for "the coverage is 0 outside".)"""
    from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

    gbuffer = random_gbuffer(40, 30, seed=2, background_share=0.0)
    gbuffer.beauty = gbuffer.albedo = gbuffer.silhouette = gbuffer.silhouette_proximity = None
    inside = (slice(10, 20), slice(12, 28))
    for role in ("normal", "ndotl", "uv", "pref", "depth"):
        array = getattr(gbuffer, role)
        patch = array[inside].copy()
        array[...] = array[0, 0]
        array[inside] = patch
    assert (gbuffer.coverage == 1).all()
    with Stylizer(device).upload(gbuffer) as gpu:
        assert gpu.bbox is None and all(value.bbox is None for value in gpu.roles.values())
    for name in ("gooch", "hatching"):
        assert_twins_agree(run_gpu(device, gbuffer, name)["color"], run_cpu(gbuffer, name)["color"], name)


def _whole_or_boxed_upload(patch, whole: bool) -> None:
    """An upload with no box at all (every texel written, no role boxed) when `whole`: setting
    GpuGBuffer.bbox to None no longer does it, since each role carries its own box."""
    import npr_post.gpu.textures as textures

    if whole:
        patch.setattr(textures, "of_arrays", lambda arrays, size, known=None: None)


def test_an_uploaded_gbuffers_bbox_changes_no_byte(device, monkeypatch):
    """An EXR's G-buffer (here one read back from a render) gets its bbox from its arrays; every
    bundled pipeline gives the same bytes with it (the upload's textures poisoned outside it)
    as over the whole image."""
    stylizer = Stylizer(device)
    gbuffer = _sphere_gbuffer(stylizer)
    # (and comic drawing the saved silhouette again, 10 px out, from its proximity)
    for name, overrides in [(name, []) for name in _runnable_on_a_mesh()] + [("comic", ["edges.silhouette_width=24"])]:
        pipeline = load_pipeline(name, overrides)
        encoded = {n for n in pipeline.outputs if pipeline.output_is_color(n)}
        results = []
        for whole in (True, False):
            with monkeypatch.context() as patch:
                _whole_or_boxed_upload(patch, whole)
                _poison_free_textures(device.pool)  # (the upload's own texels outside its box too)
                with stylizer.upload(gbuffer) as gpu:
                    assert whole == (gpu.bbox is None) == all(v.bbox is None for v in gpu.roles.values())
                    assert whole or gpu.bbox[2] * gpu.bbox[3] < 0.5 * 300 * 200
                    results.append(stylizer.run(pipeline, gpu, encoded=encoded))
        for output in results[1]:
            np.testing.assert_array_equal(results[0][output], results[1][output], err_msg=f"{name}.{output}")


@pytest.mark.shared_data
def test_other_tools_files_give_the_same_bytes_with_their_bbox(device, shared_data, monkeypatch):
    """Every real file of ../shared/data/exr/gbuffer that stylises, through toon and comic (and
    lines_over_beauty where it has a beauty pass): the same bytes with the bbox of its arrays
    as over the whole image."""
    from test_exr_input import GBUFFER

    from npr_post import read_gbuffer

    stylizer = Stylizer(device)
    bounded = 0
    for name, (_, code, _) in sorted(GBUFFER.items()):
        if code != 0:
            continue
        gbuffer = read_gbuffer(shared_data / "exr" / "gbuffer" / name)
        if gbuffer.size[0] * gbuffer.size[1] > 2_500_000:
            continue  # (the largest: the time, not the case)
        names = ["toon", "comic"] + (["lines_over_beauty"] if gbuffer.beauty is not None else [])
        for pipeline_name in names:
            pipeline = load_pipeline(pipeline_name)
            results = []
            for whole in (True, False):
                with monkeypatch.context() as patch:
                    _whole_or_boxed_upload(patch, whole)
                    _poison_free_textures(device.pool)
                    with stylizer.upload(gbuffer) as gpu:
                        assert not whole or all(v.bbox is None for v in gpu.roles.values())
                        bounded += not whole and gpu.bbox is not None
                        results.append(stylizer.run(pipeline, gpu, names={"color"}, encoded={"color"}))
            np.testing.assert_array_equal(results[0]["color"], results[1]["color"], err_msg=f"{name} {pipeline_name}")
    assert bounded > 0  # some of them are bounded


FILTERS = {  # nodes in no bundled pipeline, or in one whose other passes run over the whole image
    "kuwahara": '[nodes.filter]\ntype = "kuwahara"\ninputs = { color = "toon.color" }\nparams = { radius = 6.0 }\n',
    "xdog": '[nodes.filter]\ntype = "xdog"\ninputs = { color = "toon.color" }\nparams = { sigma = 2.0 }\n',
    "anisotropic_kuwahara": '[nodes.filter]\ntype = "anisotropic_kuwahara"\ninputs = { color = "toon.color" }\n'
                            'params = { radius = 5.0 }\n',
}


@pytest.mark.parametrize("name", sorted(FILTERS))
def test_filters_over_a_colour_give_the_same_bytes_inside_their_bboxes(device, name):
    """(Both give 0 off the surface, so a reach declared too short would not show here: their
    Stage.reach is their specialised loop bound, read from the shader. Reads left unclamped do.)"""
    from npr_post.nodes import parse_pipeline

    text = ('[pipeline]\nname = "t"\noutputs = { color = "filter.color" }\n'
            '[nodes.toon]\ntype = "toon"\ninputs = { ndotl = "gbuffer.ndotl" }\n' + FILTERS[name])
    pipeline = parse_pipeline(text)
    vertices, faces = sphere_mesh([0.4, 0.1, 0.0], 0.45, subdivisions=4)
    mesh = mesh_from_arrays(vertices, faces)
    camera = orbit_camera([0, 0, 0], 1.0, size=(400, 300), distance=3.0)
    stylizer = Stylizer(device)
    results = []
    for keep in (False, True):  # (the whole image first: the boxed run then gets its poisoned textures)
        gpu_mesh = stylizer.upload_mesh(mesh)
        if not keep:
            gpu_mesh.box_points = None
        with stylizer.render(gpu_mesh, camera) as gpu:
            _poison_free_textures(device.pool)
            results.append(stylizer.run(pipeline, gpu, encoded={"color"})["color"])
        gpu_mesh.release()
    assert results[1][..., 3].any()
    np.testing.assert_array_equal(results[0], results[1])


@pytest.mark.parametrize("samples", [3, 5])
def test_three_and_five_samples_give_the_same_bytes_inside_their_bboxes(device, samples):
    """--samples 5 resolves in a pass of its own (Executor.resolving_passes), after the run's
    outputs got their texels outside the bbox; 3 in the last pass's shader, whose box is the
    samples' box downscaled (core.bbox.downscaled)."""
    vertices, faces = sphere_mesh([1.1, 0.1, 0.0], 0.45, subdivisions=4)
    mesh = mesh_from_arrays(vertices, faces)
    camera = orbit_camera([0, 0, 0], 1.0, size=(200, 150), distance=3.0, azimuth=20)
    stylizer = Stylizer(device)
    pipeline = load_pipeline("comic", ["edges.line_width=10"])
    results = []
    for keep in (False, True):  # (the whole image first: the boxed run then gets its poisoned textures)
        gpu_mesh = stylizer.upload_mesh(mesh)
        if not keep:
            gpu_mesh.box_points = None
        with stylizer.render(gpu_mesh, camera, silhouette_width="2", samples=samples) as gpu:
            _poison_free_textures(device.pool)
            results.append(stylizer.run(pipeline, gpu, encoded={"color"}))
        gpu_mesh.release()
    for output in results[1]:
        np.testing.assert_array_equal(results[0][output], results[1][output], err_msg=output)


@pytest.mark.parametrize("target", [[-3.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, -3.0, 0.0], [0.0, 3.0, 0.0]])
def test_a_mesh_wholly_off_the_image_leaves_it_empty_after_a_frame_that_was_not(device, target):
    """A pan on one Stylizer: the frame on the mesh leaves its pooled textures behind, and the next
    frame, with the mesh wholly past one edge (its box empty at that edge), must not show them."""
    vertices, faces = sphere_mesh([0.0, 0.0, 0.0], 0.45, subdivisions=3)
    mesh = mesh_from_arrays(vertices, faces)
    stylizer = Stylizer(device)
    gpu_mesh = stylizer.upload_mesh(mesh)
    try:
        for look_at, drawn in (([0.0, 0.0, 0.0], True), (target, False)):
            camera = orbit_camera(look_at, 1.0, size=(96, 64), distance=3.0)
            for name in ("comic", "cel", "sketch"):
                with stylizer.render(gpu_mesh, camera, silhouette_width="2", samples=1) as gpu:
                    x, y, w, h = gpu.bbox
                    assert 0 <= x <= 96 and 0 <= y <= 64 and x + w <= 96 and y + h <= 64
                    color = stylizer.run(load_pipeline(name), gpu, names={"color"}, encoded={"color"})["color"]
                assert (color[..., 3] > 0).any() == drawn, name
    finally:
        gpu_mesh.release()


@pytest.mark.parametrize("type_name", sorted(n for n, t in __import__("npr_post.nodes", fromlist=["REGISTRY"])
                                             .REGISTRY.items() if t.zero_where))
def test_a_zero_where_declaration_holds_on_the_gpu(device, type_name):
    """NodeType.zero_where: with that input 0 everywhere and every other input random (NaN and
    Inf in places), every output of the node is 0, as the bbox takes it to be."""
    from dataclasses import replace

    from node_harness import beauty_gbuffer, random_gbuffer, run_gpu

    from npr_post.nodes import REGISTRY

    node_type = REGISTRY[type_name]
    gbuffer = random_gbuffer(61, 37, seed=5, background_share=0.0)
    wired = node_type.example[node_type.zero_where].split(".")[1]
    if wired == "beauty":
        gbuffer = beauty_gbuffer(np.zeros(4, np.float32), 61, 37)
    else:
        gbuffer = replace(gbuffer, **{wired: np.zeros_like(getattr(gbuffer, wired))})
    gbuffer.normal[3, 5] = np.nan
    gbuffer.ndotl[7, 9] = np.inf
    for name, value in run_gpu(device, gbuffer, type_name).items():
        assert (value == 0).all(), (type_name, name, np.abs(value).max())
