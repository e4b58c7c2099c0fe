"""Golden images of every bundled pipeline on the bundled mesh at 256², and of the drawing
pipelines on the README's three-object scene.

A pipeline passes when at most SHARE of its pixels differ from the reference by more
than MAX_ERROR (in [0, 1], any channel of the 8-bit RGBA, compared premultiplied: the
colour of a transparent pixel is no part of the picture), Blender's compositor rule.
NPR_POST_REGENERATE_GOLDEN=1 rewrites the references; on failure the actual, expected
and difference images go to tests/golden/failures/.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import readme_scene

from npr_post.graph.pipeline import bundled_pipelines

GOLDEN = Path(__file__).parent / "golden"
MAX_ERROR = 0.016
SHARE = 0.01
VIEW = ["--size", "256x256", "--azimuth", "215"]
SCENE_VIEW = ["--size", "320x210", "--azimuth", "200", "--elevation", "20", "--crease-angle", "40"]


# A pipeline that needs another renderer's passes is drawn on a shared file that has them.
FOREIGN = {"lines_over_beauty": "exr/gbuffer/openexr-images/singlepart.0001.exr"}


@pytest.mark.parametrize("pipeline", sorted(bundled_pipelines()))
def test_bundled_pipeline_matches_its_golden_image(cli, tmp_path, pipeline, request):
    actual_path = tmp_path / f"{pipeline}.png"
    if pipeline in FOREIGN:
        source = request.getfixturevalue("shared_data") / FOREIGN[pipeline]
        code, _, err = cli("stylize", source, "-p", pipeline, "-o", actual_path)
    else:
        code, _, err = cli("stylize", "spot", "-p", pipeline, "-o", actual_path, *VIEW)
    assert code == 0, err
    _compare(actual_path, pipeline)


@pytest.mark.parametrize("pipeline", ["pencil", "ink", "watercolor"])
def test_drawing_pipeline_on_a_scene_matches_its_golden_image(cli, tmp_path, pipeline):
    actual_path = tmp_path / f"scene_{pipeline}.png"
    code, _, err = cli("stylize", readme_scene(tmp_path), "-p", pipeline, "-o", actual_path, *SCENE_VIEW)
    assert code == 0, err
    _compare(actual_path, f"scene_{pipeline}")


def _compare(actual_path: Path, name: str) -> None:
    expected_path = GOLDEN / f"{name}.png"
    if os.environ.get("NPR_POST_REGENERATE_GOLDEN"):
        expected_path.write_bytes(actual_path.read_bytes())
    if not expected_path.exists():
        pytest.fail(f"no golden image {expected_path}; run with NPR_POST_REGENERATE_GOLDEN=1")
    actual = cv2.imread(str(actual_path), cv2.IMREAD_UNCHANGED).astype(np.float64) / 255
    expected = cv2.imread(str(expected_path), cv2.IMREAD_UNCHANGED).astype(np.float64) / 255
    assert actual.shape == expected.shape
    error = np.abs(_premultiplied(actual) - _premultiplied(expected)).max(axis=-1)
    share = float((error > MAX_ERROR).mean())
    if share > SHARE:
        failures = GOLDEN / "failures"
        failures.mkdir(exist_ok=True)
        cv2.imwrite(str(failures / f"{name}_actual.png"), (actual * 255).round().astype(np.uint8))
        cv2.imwrite(str(failures / f"{name}_expected.png"), (expected * 255).round().astype(np.uint8))
        cv2.imwrite(str(failures / f"{name}_diff.png"), np.clip(error * 255 * 8, 0, 255).astype(np.uint8))
        pytest.fail(f"{name}: {share:.2%} of pixels differ by more than {MAX_ERROR} (allowed {SHARE:.0%}); "
                    f"largest {error.max():.3f}; images in {failures}")


def _premultiplied(rgba: np.ndarray) -> np.ndarray:
    return np.concatenate([rgba[..., :3] * rgba[..., 3:], rgba[..., 3:]], axis=-1)
