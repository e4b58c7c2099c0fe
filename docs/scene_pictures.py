"""The README's pictures.

The scene: spot on a box beside a torus (three objects, three ids; tests/helpers.py
readme_scene), through `comic`, `technical` and `inked`, perspective and orthographic, and through
the drawing pipelines `pencil`, `ink` and `watercolor`. Spot alone through the drawing pipelines at
512², and crops of it at 1080p and 4K (the same look at every size). Line art direction: the scene
seen low and near through `inked` (a thick silhouette, thin creases), its lines as they are and
thinned with depth (sobel_edges' near_depth, far_depth, far_width). Run from the repository root:

    python docs/scene_pictures.py           # writes docs/*.png
    python docs/scene_pictures.py --shared  # also the Stanford bunny and fandisk through `inked`,
                                            # from ../shared/data, into docs/local/ (not committed:
                                            # only spot may be copied into the project)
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
# Low and near, so the scene spans a range of depths (2.2 to 4.6 units): the width by depth
# thins the lines from near_depth to far_depth.
DEPTH_VIEW = ["--size", "960x540", "--azimuth", "230", "--elevation", "10", "--distance", "1.7", "--crease-angle", "40"]
BY_DEPTH = ["--set", "edges.near_depth=2.2", "--set", "edges.far_depth=4.6", "--set", "edges.far_width=0.3"]
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes"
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
        stylize(scene, "inked", HERE / "scene_inked_near.png", *DEPTH_VIEW)
        stylize(scene, "inked", HERE / "scene_inked_near_by_depth.png", *DEPTH_VIEW, *BY_DEPTH)
        if "--shared" in sys.argv[1:]:
            local = HERE / "local"
            local.mkdir(exist_ok=True)
            for name, flags in (("stanford-bunny", []), ("fandisk", ["--crease-angle", "40"])):
                stylize(SHARED / f"{name}.obj", "inked", local / f"{name}_inked.png", "--size", "960x720", *flags)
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
