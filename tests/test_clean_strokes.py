"""clean_strokes: the minimum stroke length. Expected strokes come from SciPy's labelling and
bounding boxes (scipy.ndimage, independent of the OpenCV labelling the node uses), on drawn
dashes of known sizes and on comic's lines of real renders."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import lines_pipeline
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

INPUTS = {"lines": "gbuffer.silhouette", "line_type": "gbuffer.beauty"}


def _reach(mask: np.ndarray) -> np.ndarray:
    """Per 8-connected component of `mask` (scipy.ndimage), its bounding-box diagonal, as a
    (labels, diagonals) pair with diagonals indexed by label (0: the background, 0)."""
    from scipy import ndimage

    labels, count = ndimage.label(mask, structure=np.ones((3, 3)))
    diagonals = np.zeros(count + 1)
    for index, box in enumerate(ndimage.find_objects(labels), start=1):
        diagonals[index] = np.hypot(box[0].stop - box[0].start, box[1].stop - box[1].start)
    return labels, diagonals


def _dashes(size: int = 480) -> np.ndarray:
    """Anti-aliased strokes on a size² map: dashes 2-30 px long (horizontal, vertical,
    diagonal), one-pixel specks, an arc, and a long line with a short dash touching it."""
    import cv2

    image = np.zeros((size, size), np.uint8)
    rng = np.random.default_rng(7)
    for length in (2, 3, 5, 7, 9, 12, 16, 20, 30):
        for angle in (0.0, 45.0, 90.0, 30.0):
            x, y = rng.uniform(40, size - 40, 2)
            dx, dy = length * np.cos(np.radians(angle)) / 2, length * np.sin(np.radians(angle)) / 2
            cv2.line(image, (int(x - dx), int(y - dy)), (int(x + dx), int(y + dy)), 255, 2, cv2.LINE_AA)
    for x, y in rng.integers(10, size - 10, (20, 2)):
        image[y, x] = 160  # specks
    cv2.ellipse(image, (size // 2, size // 2), (60, 40), 0, 0, 120, 255, 3, cv2.LINE_AA)
    cv2.line(image, (20, size - 30), (size - 20, size - 30), 255, 3, cv2.LINE_AA)
    cv2.line(image, (200, size - 30), (204, size - 36), 255, 2, cv2.LINE_AA)  # a dash touching it
    return image.astype(np.float32) / 255


def _gbuffer(lines: np.ndarray):
    height, width = lines.shape
    g = random_gbuffer(width, height, seed=2, background_share=0.0)
    g.silhouette = lines
    g.beauty = np.stack([lines, 0.5 * lines, lines, np.ones_like(lines)], axis=-1).astype(np.float32)
    return g


@pytest.mark.parametrize("ink_level", [0.0, 0.25])
@pytest.mark.parametrize("min_length", [3.0, 8.0, 20.0])
def test_every_stroke_shorter_than_the_minimum_goes_and_every_other_stays(device, min_length, ink_level):
    """The ink (coverage above ink_level) of a stroke shorter than min_length goes, of a longer
    one stays as it was; what is left has no component, ink and fringe together, shorter than
    min_length; fainter pixels stay only where their covered region holds ink that stays (these
    dashes have no faint stroke of their own)."""
    lines = _dashes(480)
    params = {"min_length": min_length, "ink_level": ink_level}
    out = run_gpu(device, _gbuffer(lines), "clean_strokes", params, INPUTS)
    ink = lines > ink_level
    labels, diagonals = _reach(ink)
    short = ink & (diagonals[labels] < min_length)  # min_length px at 480 rows
    long = ink & ~short
    assert short.any() and long.any()  # both kinds exist
    np.testing.assert_array_equal(out["edges"][short], 0)
    np.testing.assert_allclose(out["edges"][long], lines[long], atol=1e-6)
    _, kept_diagonals = _reach(out["edges"] > 0)
    assert (kept_diagonals[1:] >= min_length).all()
    from scipy import ndimage

    faint_kept = (out["edges"] > 0) & ~ink
    regions, _ = ndimage.label(lines > 0, structure=np.ones((3, 3)))
    assert set(np.unique(regions[faint_kept])) <= set(np.unique(regions[long]))
    np.testing.assert_allclose(out["edge_type"][..., 1], 0.5 * out["edges"], atol=1e-6)  # the types follow


def test_a_speck_joined_to_a_line_by_a_faint_haze_is_a_speck():
    """A 3-px speck 3 px beside a long line, a haze of coverage 0.05 between them: at the default
    ink_level the speck goes and the line stays; with ink_level 0 they are one stroke."""
    lines = np.zeros((120, 200), np.float32)
    lines[60:62, 20:180] = 1.0  # the line
    lines[65:68, 100:103] = 1.0  # the speck
    lines[62:65, 95:108] = 0.05  # the haze
    g = _gbuffer(lines)
    cleaned = run_cpu(g, "clean_strokes", {"min_length": 40.0}, INPUTS)["edges"]  # 10 px at 120 rows
    assert cleaned[65:68, 100:103].max() == 0 and (cleaned[60:62, 20:180] == 1).all()
    assert cleaned[62, 95:108].max() == 0.05  # the haze's row beside the line: its fringe
    assert cleaned[64, 95:99].max() == 0.05  # the haze away from the speck stays with the line
    assert cleaned[64, 99:104].max() == 0  # beside the speck it goes with it
    joined = run_cpu(g, "clean_strokes", {"min_length": 40.0, "ink_level": 0.0}, INPUTS)["edges"]
    assert (joined[65:68, 100:103] == 1).all()


@pytest.mark.parametrize("coverage", [1.0, 0.2], ids=["ink", "faint"])
def test_a_stroke_exactly_min_length_long_stays(coverage):
    """A stroke's length is its bounding box's diagonal, by the ink's test or (coverage 0.2,
    under ink_level 0.25 beside a full-coverage line) by the faint strokes' own: a 3 × 4 box
    measures 5 px and stays at min_length 5 px (20 at 120 rows); a 3 × 3 box, 4.24 px, goes."""
    lines = np.zeros((120, 200), np.float32)
    lines[20:24, 10:190] = 1.0  # full coverage: the ink level stays 0.25
    lines[60:63, 50:54] = coverage  # 3 rows × 4 columns: √(3² + 4²) = 5
    lines[90:93, 50:53] = coverage  # 3 × 3: √18
    cleaned = run_cpu(_gbuffer(lines), "clean_strokes", {"min_length": 20.0}, INPUTS)["edges"]
    np.testing.assert_array_equal(cleaned[60:63, 50:54], np.float32(coverage))
    assert cleaned[90:93].max() == 0


def test_min_length_scales_with_the_image():
    """The same drawing at twice the size keeps the same strokes at the same min_length (their
    ink: the fringe reaches a whole number of pixels, 1 at both sizes)."""
    import cv2

    lines = _dashes(240)
    large = cv2.resize(lines, (480, 480), interpolation=cv2.INTER_NEAREST)
    small_out = run_cpu(_gbuffer(lines), "clean_strokes", {"min_length": 8.0}, INPUTS)["edges"]
    large_out = run_cpu(_gbuffer(large), "clean_strokes", {"min_length": 8.0}, INPUTS)["edges"]
    np.testing.assert_array_equal(cv2.resize(small_out, (480, 480), interpolation=cv2.INTER_NEAREST) > 0.25,
                                  large_out > 0.25)
    assert (small_out > 0).sum() < (lines > 0).sum()


def test_zero_keeps_everything_and_twins_agree(device):
    lines = _dashes(200)
    g = _gbuffer(lines)
    for min_length in (0.0, 6.0):
        gpu, cpu = run_gpu(device, g, "clean_strokes", {"min_length": min_length}, INPUTS), \
            run_cpu(g, "clean_strokes", {"min_length": min_length}, INPUTS)
        for output in ("edges", "edge_type"):
            assert_twins_agree(gpu[output], cpu[output], "clean_strokes", output)
    np.testing.assert_allclose(run_cpu(g, "clean_strokes", {"min_length": 0.0}, INPUTS)["edges"], lines)


def test_hostile_values_stay_in_range(device):
    lines = _dashes(200)
    lines[10, 10:20] = np.nan
    lines[30, 5:9] = np.inf
    lines[40, 40:50] = -np.inf
    out = run_gpu(device, _gbuffer(lines), "clean_strokes", {"min_length": 2.0}, INPUTS)
    for array in out.values():
        assert np.isfinite(array).all() and array.min() >= 0 and array.max() <= 1




def test_a_real_render_keeps_no_stroke_shorter_than_the_minimum(device):
    """spot with a low crease threshold, one sample a pixel, draws short dashes; with min_length
    6 (at 360 rows, 4.5 px) no component of the line map is shorter than that, and some went.
    (At 2×2 samples the labelling runs on the supersampled map, before the resolve.)"""
    import npr_post
    from npr_post.gpu.stylizer import Stylizer
    from npr_post.nodes import parse_pipeline
    from npr_post.core.resources import bundled_mesh

    mesh = npr_post.load_mesh(bundled_mesh("spot"))
    camera = npr_post.orbit_camera(*mesh.bounding_sphere(), size=(480, 360), azimuth=200, elevation=20)
    stylizer = Stylizer(device)
    maps = {}
    for min_length in (0.0, 6.0):
        pipeline = parse_pipeline(lines_pipeline(min_length, normal_threshold=12.0))
        with stylizer.render(mesh, camera, silhouette_width="2") as gpu:
            maps[min_length] = stylizer.run(pipeline, gpu, names={"edges"})["edges"]
    shortest = 6.0 * 360 / 480
    _, before = _reach(maps[0.0] > 0)
    _, after = _reach(maps[6.0] > 0)
    assert (before[1:] < shortest).sum() >= 3  # the low threshold did draw short dashes
    assert (after[1:] >= shortest).all(), np.sort(after[1:])[:5]
    assert (maps[6.0] > 0).sum() > 0.9 * (maps[0.0] > 0).sum()  # the long lines all stay


def test_smooth_takes_the_teeth_off_a_line_and_keeps_the_line():
    """An 8-px horizontal band with 2 × 2-px teeth on it every 12 px: smooth = 2 px (a 5-px
    digital disc, whose one-pixel tip still fits the teeth's first row) takes off the outer
    row of every tooth, half of each, and keeps the band whole (an opening by a disc narrower
    than the band leaves a straight band as it is); a 3-px line beside it is narrower than the
    disc and goes, as the parameter says."""
    lines = np.zeros((120, 240), np.float32)
    lines[40:48, 10:230] = 1.0
    for x in range(20, 220, 12):
        lines[38:40, x:x + 2] = 1.0  # teeth
    lines[80:83, 10:230] = 1.0
    out = run_cpu(_gbuffer(lines), "clean_strokes", {"min_length": 0.0, "smooth": 2.0 * 480 / 120}, INPUTS)["edges"]
    assert out[38].max() == 0 and out[38:40].sum() == 0.5 * lines[38:40].sum()
    np.testing.assert_array_equal(out[40:48, 12:228], 1.0)
    assert out[80:83].max() == 0
    unsmoothed = run_cpu(_gbuffer(lines), "clean_strokes", {"min_length": 0.0}, INPUTS)["edges"]
    np.testing.assert_array_equal(unsmoothed, lines)


def test_smooth_keeps_a_faint_line_at_its_own_coverage(device):
    """The band and teeth above at coverage 0.6 (a grey line map): the opening of a flat 0.6 band
    wider than the disc is that band, so the kept lines are 0.6 on it, not 0.6 · 0.6, and the
    teeth's outer row goes, on both sides."""
    lines = np.zeros((120, 240), np.float32)
    lines[40:48, 10:230] = 0.6
    for x in range(20, 220, 12):
        lines[38:40, x:x + 2] = 0.6
    params = {"min_length": 0.0, "smooth": 2.0 * 480 / 120}
    g = _gbuffer(lines)
    for side, out in (("gpu", run_gpu(device, g, "clean_strokes", params, INPUTS)),
                      ("cpu", run_cpu(g, "clean_strokes", params, INPUTS))):
        np.testing.assert_allclose(out["edges"][40:48, 12:228], 0.6, atol=1e-6, err_msg=side)
        assert out["edges"][38].max() == 0, side
        # edge_type (beauty: lines, lines / 2, lines, 1) is kept by the same share
        np.testing.assert_allclose(out["edge_type"][40:48, 12:228], np.broadcast_to((0.6, 0.3, 0.6, 1.0), (8, 216, 4)),
                                   atol=1e-6, err_msg=side)


def test_a_small_image_keeps_its_thin_lines():
    """At 100 rows comic's lines are 2 × 100/480 = 0.42 px: each core pixel covers 0.21, under
    ink_level. The level is then half the highest coverage, so the long lines stay (and a speck
    of the same coverage still goes: min_length 8 is 1.7 px here)."""
    lines = np.zeros((100, 160), np.float32)
    lines[40:42, 10:150] = 0.21
    lines[70, 80] = 0.21
    cleaned = run_cpu(_gbuffer(lines), "clean_strokes", {"min_length": 8.0}, INPUTS)["edges"]
    np.testing.assert_array_equal(cleaned[40:42, 10:150], np.float32(0.21))
    assert cleaned[70, 80] == 0


def test_a_faint_stroke_is_judged_by_its_own_length():
    """Beside a full-coverage line (so the ink level stays 0.25), a long line of coverage 0.2,
    no ink anywhere on it, stays; a short one of the same coverage goes."""
    lines = np.zeros((120, 200), np.float32)
    lines[20:24, 10:190] = 1.0
    lines[60, 10:190] = 0.2  # long, faint
    lines[90, 50:53] = 0.2  # short, faint
    cleaned = run_cpu(_gbuffer(lines), "clean_strokes", {"min_length": 40.0}, INPUTS)["edges"]  # 10 px
    np.testing.assert_array_equal(cleaned[60, 10:190], np.float32(0.2))
    assert cleaned[90].max() == 0 and (cleaned[20:24, 10:190] == 1).all()


@pytest.mark.parametrize("speck", [False, True])
def test_pixels_without_lines_keep_nothing_whether_or_not_a_speck_went(speck):
    """keep is 0 where there is no line, on the short cuts (nothing to remove, min_length 0) as
    on the full path: line_type there does not come through."""
    lines = np.zeros((60, 80), np.float32)
    lines[20:22, 5:75] = 1.0
    if speck:
        lines[50, 40] = 1.0
    g = _gbuffer(lines)
    for min_length in (0.0, 8.0):
        out = run_cpu(g, "clean_strokes", {"min_length": min_length}, INPUTS)
        assert out["edge_type"][lines == 0].max() == 0
        assert (out["edge_type"][20:22, 5:75, 1] == 0.5).all()


def _poison_outside(value) -> None:
    """Every texel of `value`'s texture outside its box set to 1 (a line, were it read)."""
    texture = value.texture
    texels = np.frombuffer(texture.read(), np.float32).reshape(texture.height, texture.width, -1).copy()
    x, y, width, height = value.bbox
    inside = texels[y:y + height, x:x + width].copy()
    texels[:] = 1.0
    texels[y:y + height, x:x + width] = inside
    texture.write(texels)


def test_a_host_pass_reads_a_rendered_role_whole(device):
    """A G-buffer role fed straight to clean_strokes' host pass (here the silhouette of a
    render, which is drawn only inside its box, the rest stale): the pass reads it filled
    (GpuGBuffer.complete), so the map is the one from the same G-buffer read back whole and
    uploaded, and the stale texels (here lines: 1 in every channel) never reach the host."""
    import npr_post
    from npr_post.core.resources import bundled_mesh
    from npr_post.gpu.stylizer import Stylizer
    from npr_post.nodes import parse_pipeline

    pipeline = parse_pipeline('[pipeline]\nname = "t"\noutputs = { edges = "clean.edges" }\n'
                              '[nodes.clean]\ntype = "clean_strokes"\ninputs = { lines = "gbuffer.silhouette" }\n'
                              'params = { min_length = 3.0 }\n')
    mesh = npr_post.load_mesh(bundled_mesh("spot"))
    camera = npr_post.orbit_camera(*mesh.bounding_sphere(), size=(240, 180), azimuth=200)
    stylizer = Stylizer(device)
    with stylizer.render(mesh, camera, silhouette_width="2", samples=1) as gpu:
        silhouette = gpu.roles["silhouette"]
        assert silhouette.bbox is not None  # (drawn inside its box only)
        _poison_outside(silhouette)
        rendered = stylizer.run(pipeline, gpu)["edges"]
        gbuffer = stylizer.read(gpu)
    with stylizer.upload(gbuffer) as gpu:
        uploaded = stylizer.run(pipeline, gpu)["edges"]
    assert rendered.max() > 0.5
    np.testing.assert_array_equal(rendered, uploaded)
