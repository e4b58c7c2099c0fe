"""--samples N: N×N samples per pixel, resolved in the same process — anti-aliased alpha that
follows the covered area, lines that keep their width in output pixels, data left unfiltered."""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest
from conftest import assert_one_line_error
from helpers import pixel_rays, sphere_mesh

from npr_post import Stylizer, load_mesh, load_pipeline, orbit_camera
from npr_post.io.mesh import mesh_from_arrays
from npr_post.tools.inputs import DEFAULT_SAMPLES

W = H = 160
K = 24  # sub-sample rays per pixel side for the covered area


@pytest.fixture(scope="module")
def sphere():
    vertices, faces = sphere_mesh([0, 0, 0], 1.0, subdivisions=6)
    return mesh_from_arrays(vertices, faces), orbit_camera([0, 0, 0], 1.0, size=(W, H), distance=3.0)


@functools.lru_cache(maxsize=4)
def _covered_area_of(matrices: bytes) -> np.ndarray:
    world_to_camera, world_to_ndc = np.frombuffer(matrices).reshape(2, 4, 4)
    return _covered_area(world_to_camera, world_to_ndc)


def covered_area(camera) -> np.ndarray:
    """See _covered_area; computed once per camera (14 M rays)."""
    return _covered_area_of(np.stack([camera.world_to_camera, camera.world_to_ndc]).astype(np.float64).tobytes())


def _covered_area(world_to_camera, world_to_ndc) -> np.ndarray:
    """Each pixel's covered share of the analytic unit sphere: K×K rays through the pixel, built
    from the camera's own matrices (the centres of a K× finer grid), tested against |p| = 1
    (independent of the renderer)."""
    origin, direction = pixel_rays(world_to_camera, world_to_ndc, W * K, H * K)
    b = direction @ origin
    hit = b * b - (origin @ origin - 1.0) > 0  # the ray's closest approach is inside the sphere
    return hit.reshape(H, K, W, K).mean(axis=(1, 3))


def alpha_of(device, sphere, samples, pipeline="toon"):
    mesh, camera = sphere
    stylizer = Stylizer(device)
    with stylizer.render(mesh, camera, silhouette_width="2", samples=samples) as gpu:
        return stylizer.run(load_pipeline(pipeline), gpu, names={"color", "edges"})


@pytest.mark.parametrize("samples,bound", [(1, 0.25), (DEFAULT_SAMPLES, 0.05), (4, 0.02)])
def test_alpha_at_the_rim_follows_the_covered_area(device, sphere, samples, bound):
    """Mean absolute error of the output alpha against each rim pixel's covered area: 0.20 with
    one sample; with N×N supersamples each holding its 4x-multisampled covered share, 0.025 at
    the default N = 2 and 0.009 at N = 4 (a plain N×N grid gave 0.071 and 0.022)."""
    area = covered_area(sphere[1])
    rim = (area > 0) & (area < 1)
    assert rim.sum() > 400
    alpha = alpha_of(device, sphere, samples)["color"][..., 3]
    assert alpha.shape == (H, W)
    assert np.abs(alpha - area)[rim].mean() <= bound


def test_lines_keep_their_width_in_output_pixels(device, sphere):
    """comic's outline, measured as area over length, at 720²: 3 px wide by the default width
    (2 × 720 / 480), whatever N: the silhouette alone (its depth line is merged into it)."""
    from dataclasses import replace

    mesh, camera = sphere
    camera = replace(camera, width=720, height=720)
    stylizer = Stylizer(device)
    widths = {}
    for samples in (1, 2, 3):
        with stylizer.render(mesh, camera, silhouette_width="2", samples=samples) as gpu:
            images = stylizer.run(load_pipeline("comic"), gpu, names={"color", "edges"})
        covered = images["color"][..., 3].sum()  # ≈ the disc's area in output pixels
        widths[samples] = images["edges"].sum() / (2 * np.pi * np.sqrt(covered / np.pi))
    assert abs(widths[1] - 3.0) < 0.45, widths
    for samples in (2, 3):
        assert abs(widths[samples] / widths[1] - 1) < 0.15, widths


@pytest.mark.parametrize("samples", [1, DEFAULT_SAMPLES, 3, 4])
def test_the_outline_closes_the_rim_no_pinholes(device, sphere, samples):
    """comic's 3 px outline lies outside the rim and the fill inside it, so together they cover
    every pixel the sphere touches (analytic covered area > 0): alpha 1 there, over any plate.
    A supersample covered at its centre but not wholly hides the line (depth-tested at the
    centre); without area_lines.frag its uncovered part held nothing, and the resolve left
    pinholes of alpha 0.8–0.95 between fill and outline (277 of these pixels at N = 2, 481 at 4)."""
    mesh, camera = sphere
    stylizer = Stylizer(device)
    with stylizer.render(mesh, camera, silhouette_width="3px", samples=samples) as gpu:
        alpha = stylizer.run(load_pipeline("comic"), gpu, names={"color"})["color"][..., 3]
    touched = covered_area(camera) > 0
    assert touched.sum() > 10_000
    holes = touched & (alpha < 254 / 255)
    assert holes.sum() == 0, (holes.sum(), alpha[holes].min())


def _shapes():
    import trimesh

    torus = trimesh.creation.torus(major_radius=0.6, minor_radius=0.25, major_sections=64, minor_sections=32)
    vertices, faces = sphere_mesh([0, 0, 0], 1.0, subdivisions=5)
    centres = vertices[faces].mean(axis=1)
    flipped = faces.copy()
    band = np.abs(centres[:, 0]) < 0.2
    flipped[band] = flipped[band][:, ::-1]  # inconsistently wound: one-face records, not contour edges
    return {"sphere": mesh_from_arrays(vertices, faces),
            "torus": mesh_from_arrays(np.asarray(torus.vertices, np.float32), np.asarray(torus.faces, np.int64)),
            "spot": load_mesh("spot"),
            "open": mesh_from_arrays(vertices, faces[centres[:, 1] < 0.6]),  # its top cut off: a boundary outline
            "flipped": mesh_from_arrays(vertices, flipped),
            "sheet": _wavy_sheet()}


def _wavy_sheet(n: int = 40):
    """A wavy square sheet, an open mesh whose outline is its front-facing boundary."""
    u, v = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    vertices = np.stack([u, v, 0.15 * np.sin(3 * u) * np.cos(2 * v)], -1).reshape(-1, 3).astype(np.float32)
    index = np.arange(n * n).reshape(n, n)
    a, b, c, d = index[:-1, :-1].ravel(), index[:-1, 1:].ravel(), index[1:, 1:].ravel(), index[1:, :-1].ravel()
    return mesh_from_arrays(vertices, np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]))


@pytest.mark.parametrize("samples", [2, 3])
@pytest.mark.parametrize("shape", ["sphere", "torus", "spot", "open", "flipped", "sheet"])
def test_the_rim_drawn_over_the_outline_edges_is_the_rim_drawn_over_the_box(device, monkeypatch, shape, samples):
    """Where no clip plane cuts the mesh, the area pass's rim draws (fill, lines, shares) are
    quads around the edges the picture's outline lies on — contour edges and one-face edges —
    instead of the mesh's screen box, so every partly covered texel is within their reach. The
    coverage, colour and lines are bit for bit the box's: the torus's hole has an outline too,
    spot's ears and horns edge-on slivers, the open sphere's top a boundary outline of back
    faces, the flipped band inconsistently wound edges, the sheet's outline its front faces'
    boundary (area_pass.OUTLINE_REACH 0.25 instead of 1 fails, and so does leaving out the
    one-face edges the silhouette's test does not append)."""
    from npr_post.gpu.gbuffer_pass import GpuMesh

    mesh = _shapes()[shape]
    camera = orbit_camera(*mesh.bounding_sphere(), size=(200, 150), azimuth=35, elevation=25)
    stylizer = Stylizer(device)
    pipeline = load_pipeline("comic")
    results = []
    with stylizer.upload_mesh(mesh) as gpu_mesh:
        assert gpu_mesh.unclipped(camera)
        assert (gpu_mesh.edge_count > gpu_mesh.paired) == (shape in ("open", "flipped", "sheet"))
        for on_edges in (True, False):
            if not on_edges:
                monkeypatch.setattr(GpuMesh, "unclipped", lambda self, camera: False)
            with stylizer.render(gpu_mesh, camera, silhouette_width="2", samples=samples) as gpu:
                coverage = stylizer.coverage(gpu)
                results.append((coverage, stylizer.run(pipeline, gpu, names={"color", "edges"})))
    (quads, images), (box, box_images) = results
    rim = (box > 0) & (box < 1)
    assert rim.sum() > 200
    np.testing.assert_array_equal(quads, box)
    for name in images:
        np.testing.assert_array_equal(images[name], box_images[name], err_msg=name)


def test_unclipped_says_whether_a_clip_plane_cuts_the_mesh(device):
    """A clip plane cuts an outline of its own into the picture, on no edge of the mesh: the
    area pass then draws its rim over the whole box (GpuMesh.unclipped is False). (The near
    plane's hole in a sphere shows its inside, covered: that the box path matters is shown on
    a cut against the background, test_a_near_plane_cut_against_the_background_gets_its_covered_share.)"""
    from dataclasses import replace

    vertices, faces = sphere_mesh([0, 0, 0], 1.0, subdivisions=3)
    camera = orbit_camera([0, 0, 0], 1.0, size=(64, 64), distance=3.0)
    with Stylizer(device).upload_mesh(mesh_from_arrays(vertices, faces)) as gpu_mesh:
        assert gpu_mesh.unclipped(camera)
        assert not gpu_mesh.unclipped(replace(camera, near=2.5))
        assert not gpu_mesh.unclipped(replace(camera, far=3.5))


def _floor_area(camera, rotation, half: float = 1.0, margin: float = 0.03):
    """(covered share, whether every ray of the pixel meets the floor's plane inside |x|, |z| ≤
    half − margin) of each pixel, for the square |x|, |z| ≤ half of y = 0 turned by `rotation`
    (world = rotation @ floor), cut by the camera's near plane: K×K rays through the pixel,
    built from the camera's own matrices, kept where they meet the square at a view depth past
    `camera.near` (independent of the renderer)."""
    width, height = camera.width, camera.height
    origin, direction = pixel_rays(camera.world_to_camera, camera.world_to_ndc, width * K, height * K)
    local_origin, local_direction = rotation.T @ origin, direction @ rotation  # (floor coordinates)
    t = -local_origin[1] / local_direction[..., 1]
    hit, local = origin + t[..., None] * direction, local_origin + t[..., None] * local_direction
    depth = -(np.concatenate([hit, np.ones_like(t)[..., None]], -1) @ camera.world_to_camera.T)[..., 2]
    inside = (t > 0) & (np.abs(local[..., 0]) <= half) & (np.abs(local[..., 2]) <= half)
    away = (t > 0) & (np.abs(local[..., 0]) <= half - margin) & (np.abs(local[..., 2]) <= half - margin)
    covered = inside & (depth >= camera.near)
    return (covered.reshape(height, K, width, K).mean(axis=(1, 3)),
            away.reshape(height, K, width, K).all(axis=(1, 3)))


def test_a_near_plane_cut_against_the_background_gets_its_covered_share(device, monkeypatch):
    """The near plane cuts a tilted floor seen from above: the cut is an outline against the
    background on no edge of the mesh, so the area pass draws its rim over the box
    (GpuMesh.unclipped is False), and the cut's pixels get their covered share as the mesh's
    own boundary's do. Drawn over the outline edges' quads instead, the cut keeps the N×N grid's
    stair-steps (mean error 0.057 at N = 2 against 0.020 over the box; analytic area, K² rays)."""
    from dataclasses import replace

    from npr_post.gpu.gbuffer_pass import GpuMesh

    n = 8
    u, v = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    tilt = np.radians(25.0)  # (turned about the view's forward axis, so that the cut is a slant in the image)
    rotation = np.array([[np.cos(tilt), -np.sin(tilt), 0], [np.sin(tilt), np.cos(tilt), 0], [0, 0, 1]])
    vertices = (np.stack([u, np.zeros_like(u), v], -1).reshape(-1, 3) @ rotation.T).astype(np.float32)
    index = np.arange(n * n).reshape(n, n)
    a, b, c, d = index[:-1, :-1].ravel(), index[:-1, 1:].ravel(), index[1:, 1:].ravel(), index[1:, :-1].ravel()
    floor = mesh_from_arrays(vertices, np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]))
    camera = orbit_camera([0, 0, 0], 1.5, size=(W, H), distance=2.0, azimuth=0, elevation=40)
    camera = replace(camera, near=2.8)  # (the eye 3 from the centre: the near part of the floor cut off)
    area, away = _floor_area(camera, rotation)
    cut = away & (area > 0) & (area < 1)  # partly covered only for the near plane
    assert cut.sum() > 100
    stylizer = Stylizer(device)
    errors = {}
    with stylizer.upload_mesh(floor) as gpu_mesh:
        assert not gpu_mesh.unclipped(camera)
        for path in ("box", "quads"):
            if path == "quads":
                monkeypatch.setattr(GpuMesh, "unclipped", lambda self, camera: True)
            with stylizer.render(gpu_mesh, camera, silhouette_width="2", samples=2) as gpu:
                shares = stylizer.coverage(gpu).reshape(H, 2, W, 2).mean(axis=(1, 3))  # (the box resolve)
                errors[path] = float(np.abs(shares - area)[cut].mean())
    assert errors["box"] < 0.03 and errors["box"] < 0.5 * errors["quads"], errors


def test_the_built_in_path_beats_rendering_bigger_and_area_downscaling(device, sphere):
    """What a user would do by hand — render N× and cv2.resize with INTER_AREA — gives the same
    colour inside the surface; at the rim the built-in path's alpha is nearer the covered area,
    since each supersample also knows its own covered share."""
    from dataclasses import replace

    mesh, camera = sphere
    stylizer = Stylizer(device)
    from npr_post.nodes import parse_pipeline

    # Hard bands, no lines: a rim texel's borrowed neighbour data would move a depth line or an
    # antialiased band edge (fwidth looks across the 2×2 quad) by a texel.
    pipeline = parse_pipeline('[pipeline]\noutputs = { color = "c.color" }\n'
                              '[nodes.t]\ntype = "toon"\ninputs = { ndotl = "gbuffer.ndotl" }\n'
                              'params = { levels = 5, antialias = false }\n'
                              '[nodes.c]\ntype = "composite"\ninputs = { base = "t.color" }\n')
    with stylizer.render(mesh, camera, silhouette_width="2", samples=3) as gpu:
        built_in = stylizer.run(pipeline, gpu, names={"color"})["color"]
    big = replace(camera, width=W * 3, height=H * 3)
    with stylizer.render(mesh, big, silhouette_width="2") as gpu:  # relative widths scale with the height
        by_hand = cv2.resize(stylizer.run(pipeline, gpu, names={"color"})["color"], (W, H),
                             interpolation=cv2.INTER_AREA)
    inside = (built_in[..., 3] == 1) & (by_hand[..., 3] == 1)
    assert inside.mean() > 0.5
    np.testing.assert_allclose(built_in[inside], by_hand[inside], atol=2e-6)
    area = covered_area(camera)
    rim = (area > 0) & (area < 1)
    assert np.abs(built_in[..., 3] - area)[rim].mean() < 0.5 * np.abs(by_hand[..., 3] - area)[rim].mean()


def test_the_supersamples_shares_read_back_and_box_to_the_output_alpha(device, sphere):
    """With --samples 2 the coverage role holds each supersample's share of 4 (the area pass
    writes it into pref_coverage's A): read back, it is one of 0, ¼, ½, ¾, 1 at the texture size, fractional at the rim,
    and its 2×2 means (cv2.resize INTER_AREA) are the output alpha of a shading node."""
    mesh, camera = sphere
    stylizer = Stylizer(device)
    with stylizer.render(mesh, camera, samples=2) as gpu:
        alpha = stylizer.run(load_pipeline("toon"), gpu, names={"color"})["color"][..., 3]
        shares = stylizer.coverage(gpu)
    assert shares.shape == (2 * H, 2 * W) and shares.dtype == np.float32
    assert set(np.unique(shares)) <= {0.0, 0.25, 0.5, 0.75, 1.0}
    assert ((shares > 0) & (shares < 1)).sum() > 100
    np.testing.assert_allclose(cv2.resize(shares, (W, H), interpolation=cv2.INTER_AREA), alpha, atol=1e-6)


def test_gbuffer_outputs_are_point_sampled_not_averaged(device, sphere):
    """A G-buffer role as an output takes the sample at the pixel's centre: a depth is never
    the mean of the surface and the 1e10 background."""
    from npr_post.nodes import parse_pipeline

    pipeline = parse_pipeline('[pipeline]\noutputs = { color = "t.color", depth = "gbuffer.depth" }\n'
                              '[nodes.t]\ntype = "toon"\ninputs = { ndotl = "gbuffer.ndotl" }\n')
    mesh, camera = sphere
    stylizer = Stylizer(device)
    with stylizer.render(mesh, camera, samples=3) as gpu:
        depth = stylizer.run(pipeline, gpu)["depth"]
    with stylizer.render(mesh, camera, samples=1) as gpu:
        single = stylizer.run(pipeline, gpu)["depth"]
    assert set(np.unique(depth[depth > 1e9])) == {1e10}  # no blend with the background
    both = (single < 1e9) & (depth < 1e9)
    # A rim texel may take its front-most covered neighbour's depth (the area pass's spread), so a
    # handful of silhouette texels may differ; everywhere else it is the same centre sample.
    differs = ~np.isclose(depth[both], single[both], rtol=1e-3)
    assert differs.mean() < 1e-3


def test_samples_on_an_exr_input_is_a_usage_error(cli, tmp_path):
    code, _, _ = cli("render", "spot", "-o", tmp_path / "spot.exr", "--size", "32x32")
    assert code == 0
    code, _, err = cli("stylize", tmp_path / "spot.exr", "-p", "comic", "-o", tmp_path / "x.png", "--samples", "2")
    assert_one_line_error(code, err, 2, "needs a mesh input")


@pytest.mark.parametrize("value", ["0", "9", "-1", "2.5", "nan"])
def test_bad_samples_exit_2(cli, tmp_path, value):
    code, _, err = cli("stylize", "spot", "-p", "comic", "-o", tmp_path / "x.png", f"--samples={value}")
    assert_one_line_error(code, err, 2, "between 1 and 8" if value in ("0", "9", "-1") else "expected a whole number")


def test_a_rim_pixel_has_the_surface_colour_not_the_background_data(device, sphere):
    """Unpremultiplied, a partly covered pixel's colour is the surface's there: gooch's colour
    at the rim is that of the nearest fully covered pixel, whatever share of it is covered.
    Without the rim fill, a supersample covered in part but not at its centre is shaded from
    the background's data (normal 0, N·L 0) and pulls the colour away."""
    from scipy import ndimage

    mesh, camera = sphere
    stylizer = Stylizer(device)
    with stylizer.render(mesh, camera, samples=DEFAULT_SAMPLES) as gpu:
        color = stylizer.run(load_pipeline("gooch"), gpu, names={"color"})["color"]
    alpha = color[..., 3]
    rim = (alpha > 0.02) & (alpha < 0.98)
    assert rim.sum() > 100
    straight = color[..., :3] / np.maximum(alpha, 1e-6)[..., None]
    _, (rows, cols) = ndimage.distance_transform_edt(alpha < 1, return_indices=True)
    nearest_inside = straight[rows, cols]
    error = np.abs(straight - nearest_inside).max(axis=-1)[rim]
    # Measured 0.012 and 0.025 with the fill, 0.095 and 0.22 without it.
    assert np.percentile(error, 90) < 0.03 and error.max() < 0.06, (np.percentile(error, 90), error.max())


@pytest.mark.parametrize("shift", [0.0, 0.9])  # centred, and half off the right edge
def test_the_area_pass_scissored_to_the_mesh_box_changes_nothing(device, sphere, shift):
    """The area pass draws only inside the mesh's screen box (core.camera.screen_box); the result
    is bit for bit that of drawing the whole image, and the box holds every covered pixel."""
    from dataclasses import replace

    from npr_post.core.camera import screen_box

    mesh, camera = sphere
    small = mesh_from_arrays(mesh.positions * 0.4 + np.array([shift, 0.2, 0.0], np.float32), mesh.faces)
    camera = replace(camera, width=200, height=150)
    stylizer = Stylizer(device)
    outputs = []
    for keep_box in (True, False):
        gpu_mesh = stylizer.upload_mesh(small)
        if not keep_box:
            gpu_mesh.box_points = None  # the whole image, as before the box
        with stylizer.render(gpu_mesh, camera, silhouette_width="2", samples=2) as gpu:
            outputs.append(stylizer.run(load_pipeline("comic"), gpu, names={"color", "edges"}))
        gpu_mesh.release()
    for name in ("color", "edges"):
        np.testing.assert_array_equal(outputs[0][name], outputs[1][name])
    supersampled = replace(camera, width=400, height=300)
    x, y, w, h = screen_box(small.positions, supersampled)
    assert 0 < w * h < 0.5 * 400 * 300
    # Rows of the read-back image are window y (the geometry passes flip y into the matrix).
    with stylizer.render(small, supersampled) as gpu:
        rows, cols = np.nonzero(stylizer.read(gpu).coverage > 0)
    assert x <= cols.min() and cols.max() < x + w and y <= rows.min() and rows.max() < y + h


def test_the_screen_box_is_the_whole_image_when_a_point_is_behind_the_eye(sphere):
    from npr_post.core.camera import screen_box

    _, camera = sphere
    eye = np.linalg.inv(camera.world_to_camera)[:3, 3]
    behind = eye + (eye - 0.0) * 0.5  # further out, behind the camera looking at the origin
    assert screen_box(np.array([[0, 0, 0], behind], np.float32), camera) is None
    assert screen_box(np.zeros((0, 3), np.float32), camera) == (0, 0, 0, 0)


@pytest.mark.parametrize("name,exact,separately,samples", [
    ("technical", True, [], 2), ("comic", False, [], 2), ("technical", True, [], 3), ("comic", False, [], 3),
    ("technical", True, [], 4), ("sketch", True, [False], 2)])  # (sketch's lines come before its last pass)
def test_the_last_pass_resolves_its_samples_as_the_separate_resolve_does(device, name, exact, separately, samples):
    """Supersampled, the last pass evaluates its steps at each output pixel's N×N samples and
    writes their mean (the colour encoded after it), with no N×-size colour texture and no
    resolve pass; unfused, the separate resolve does it. The same pixels, bit for bit, except
    where a node antialiases with fwidth (toon: its neighbours are N samples away there, scaled
    by 1/N), which moves comic's band edges a little: within the golden images' rule (at most 1 %
    of the pixels off by more than 0.016; with fwidth left unscaled, 3.4 % were)."""
    from npr_post import load_mesh
    import npr_post.gpu.stylizer as stylizer_module

    mesh = load_mesh("spot")
    camera = orbit_camera(*mesh.bounding_sphere(), size=(160, 120), azimuth=215)
    pipeline = load_pipeline(name)
    resolved = []
    original = stylizer_module.resolve

    def counting(device, value, samples, mode, encode=False):
        resolved.append(encode)
        return original(device, value, samples, mode, encode)

    stylizer_module.resolve = counting
    try:
        images = {}
        for fuse in (True, False):
            stylizer = Stylizer(device, fuse=fuse)
            with stylizer.render(mesh, camera, silhouette_width="2", samples=samples) as gpu:
                images[fuse] = stylizer.run(pipeline, gpu, names={"color", "edges"}, encoded={"color"})
            if fuse:
                in_shader, resolved[:] = list(resolved), []
    finally:
        stylizer_module.resolve = original
    assert in_shader == separately and resolved == [True, False]  # unfused: colour (encoded) and edges
    for output in ("color", "edges"):
        fused, separate = (images[f][output].astype(np.float64) for f in (True, False))
        difference = np.abs(fused - separate) / (255 if output == "color" else 1)
        if exact:
            assert difference.max() == 0, output
        else:
            off = difference.max(axis=-1) if difference.ndim == 3 else difference
            assert (off > 0.016).mean() <= 0.01 and off.max() < 0.25, output
    assert images[True]["color"][..., 3].max() == 255


def test_more_than_four_samples_keep_the_separate_resolve(device):
    """N = 2–4 resolve in the last pass's shader (measured faster); N > 4, never measured, keeps
    the resolve pass."""
    from npr_post.gpu.executor import IN_SHADER_RESOLVE

    plan = load_pipeline("comic").plan()
    executor = Stylizer(device).executor
    for samples in (2, 3, 4):
        assert executor.resolving_passes(plan, {"color"}, 720, samples)[1] is not None
    passes, resolved = executor.resolving_passes(plan, {"color"}, 1080, 5)
    assert 5 not in IN_SHADER_RESOLVE and resolved is None and not any(p.encodes for p in passes)
