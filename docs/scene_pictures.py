"""The README's pictures.

The scene: spot on a box beside a torus (three objects, three ids; tests/helpers.py
readme_scene), through `comic`, `technical` and `inked`, perspective and orthographic, and through
the drawing pipelines `pencil`, `ink` and `watercolor`. Spot alone through the drawing pipelines at
512², and crops of it at 1080p and 4K (the same look at every size). Run from the repository root:

    python docs/scene_pictures.py        # writes docs/*.png
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import cv2

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from helpers import readme_scene  # noqa: E402

SCENE_VIEW = ["--size", "640x420", "--azimuth", "200", "--elevation", "20", "--crease-angle", "40"]
DRAWINGS = ("pencil", "ink", "watercolor")
# Spot's crops at 1080p and 4K: the same part of the picture, (top, left, height, width) as
# shares of the image.
CROP = (0.3, 0.42, 0.32, 0.18)


def stylize(source, pipeline: str, out: Path, *view: str) -> None:
    subprocess.run([sys.executable, "-m", "npr_post", "stylize", str(source), "-p", pipeline, "-o", str(out),
                    *view], check=True)


def crop(path: Path, out: Path) -> None:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    height, width = image.shape[:2]
    top, left, share_h, share_w = CROP
    rows = slice(int(top * height), int((top + share_h) * height))
    cols = slice(int(left * width), int((left + share_w) * width))
    cv2.imwrite(str(out), cv2.resize(image[rows, cols], (360, 360), interpolation=cv2.INTER_AREA))


def main() -> None:
    with tempfile.TemporaryDirectory() as folder:
        scene = readme_scene(Path(folder))
        for pipeline in ("comic", "technical", "inked"):
            for projection in ("perspective", "orthographic"):
                stylize(scene, pipeline, HERE / f"scene_{pipeline}_{projection}.png", *SCENE_VIEW,
                        "--projection", projection)
        for pipeline in DRAWINGS:
            stylize(scene, pipeline, HERE / f"scene_{pipeline}_perspective.png", *SCENE_VIEW)
            stylize("spot", pipeline, HERE / f"spot_{pipeline}_512.png", "--size", "512x512", "--azimuth", "215")
            for label, size in (("1080p", "1920x1080"), ("4k", "3840x2160")):
                full = Path(folder) / f"{pipeline}_{label}.png"
                stylize("spot", pipeline, full, "--size", size, "--azimuth", "215")
                crop(full, HERE / f"spot_{pipeline}_{label}_crop.png")


if __name__ == "__main__":
    main()
