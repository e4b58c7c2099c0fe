"""Temporal stability on a turntable (issue 14): hatching strokes stick to the surface.

A 24-frame orbit of spot is rendered to G-buffers and stylised through `sketch` as one
sequence. Each stroke pixel of frame k (away from the coverage edge and the lines) is carried
to frame k + 1 through its rest position `Pref` and frame k + 1's worldToNDC matrix from the
file; where the same surface point is visible there, the next frame must have a stroke at that
point (bilinear at the reprojected sub-pixel position). A stroke pixel is one darker than its
surroundings (0.1 below a Gaussian mean of σ = 3 px), so the tone — lit from the camera, it
stays put on screen — does not count as a stroke. Measured: worst pair 0.888, median 0.95
(0.935 and 0.979 while strokes had, by a bug, almost no breaks: tapered ends and breaks change a
little where two levels blend as the view turns);
the same hatching computed from screen position instead of UVs (a deliberate break) lands
0.52–0.59, and the control — the same pixel in the next frame, no reprojection — 0.43–0.54.
"""

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from npr_post.cli import main  # noqa: E402
from npr_post.io.gbuffer_file import read_camera, read_gbuffer  # noqa: E402

FRAMES = 24
STROKE = 0.1  # how much darker than its surroundings (sRGB code / 255) a stroke pixel is
SURROUNDINGS = 3.0  # σ in pixels of the Gaussian mean a pixel is compared with


@pytest.fixture(scope="module")
def turntable(tmp_path_factory):
    folder = tmp_path_factory.mktemp("turntable")
    assert main(["render", "spot", "-o", str(folder / "gb.####.exr"), "--frames", f"0-{FRAMES - 1}",
                 "--azimuth", "0:360", "--size", "480x360"]) == 0
    assert main(["stylize", str(folder / "gb.####.exr"), "-p", "sketch", "-o", str(folder / "s.####.png"),
                 "--output", f"edges={folder / 'e.####.png'}"]) == 0
    return folder


def _frame(folder, k):
    gbuffer = read_gbuffer(folder / f"gb.{k:04d}.exr")
    _, world_to_ndc, _ = read_camera(folder / f"gb.{k:04d}.exr")
    colour = cv2.imread(str(folder / f"s.{k:04d}.png"), cv2.IMREAD_UNCHANGED).astype(np.float32) / 255
    edges = cv2.imread(str(folder / f"e.{k:04d}.png"), cv2.IMREAD_UNCHANGED).astype(np.float32) / 255
    grey = colour[..., :3].mean(axis=-1)
    relief = grey - cv2.GaussianBlur(grey, (0, 0), SURROUNDINGS)  # < 0: darker than around it
    kernel = np.ones((7, 7), np.uint8)
    interior = cv2.erode((gbuffer.coverage > 0.5).astype(np.uint8), kernel) > 0  # 3 px from the rim
    lines = cv2.dilate((edges > 0.05).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    return gbuffer, world_to_ndc, relief, interior & ~lines


def _project(points, world_to_ndc, width, height):
    """World points → pixel coordinates (x right, y down, pixel centres at .5 − 0.5 = integers)."""
    clip = np.c_[points, np.ones(len(points))] @ world_to_ndc.T
    ndc = clip[:, :3] / clip[:, 3:4]
    return (ndc[:, 0] + 1) / 2 * width - 0.5, (1 - ndc[:, 1]) / 2 * height - 0.5


def test_hatching_strokes_follow_the_surface(turntable):
    shares, controls = [], []
    before = _frame(turntable, 0)
    for k in range(1, FRAMES):
        after = _frame(turntable, k)
        (g0, _, relief0, clean0), (g1, ndc1, relief1, clean1) = before, after
        height, width = relief0.shape
        ys, xs = np.nonzero((relief0 < -STROKE) & clean0)
        points = g0.pref[ys, xs]
        px, py = _project(points, ndc1, width, height)
        ix, iy = np.round(px).astype(int), np.round(py).astype(int)
        inside = (ix >= 0) & (ix < width) & (iy >= 0) & (iy < height)
        ix, iy, px, py, points = ix[inside], iy[inside], px[inside], py[inside], points[inside]
        # Visible in frame k + 1: the pixel there shows the same surface point (1 % of the size).
        size = np.linalg.norm(g1.pref[g1.coverage > 0.5].std(axis=0))
        seen = (np.linalg.norm(g1.pref[iy, ix] - points, axis=1) < 0.01 * size) & clean1[iy, ix]
        assert seen.sum() > 500, f"frame {k}: too few comparable stroke pixels ({seen.sum()})"
        landed = cv2.remap(relief1, px[seen].astype(np.float32)[:, None], py[seen].astype(np.float32)[:, None],
                           cv2.INTER_LINEAR)[:, 0] < 0
        shares.append(landed.mean())
        same_pixel = (relief0 < -STROKE) & clean0 & clean1
        controls.append((relief1[same_pixel] < 0).mean())
        before = after
    assert min(shares) >= 0.85, f"worst frame pair {min(shares):.3f} (all: {np.round(shares, 3)})"
    assert max(controls) < 0.75, "strokes stayed put on screen: the camera moved too little for the check to tell"


def test_a_still_camera_does_not_flicker(tmp_path):
    """Nothing moves: every frame of the sequence is the same bytes (no per-frame seed or noise)."""
    assert main(["stylize", "spot", "-p", "sketch", "-o", str(tmp_path / "s.####.png"), "--frames", "1-3",
                 "--size", "160x120"]) == 0
    frames = [(tmp_path / f"s.{k:04d}.png").read_bytes() for k in (1, 2, 3)]
    assert frames[0] == frames[1] == frames[2]
