"""The README's scene pictures: spot on a box beside a torus (three objects, three ids), through
`comic`, `technical` and `inked`, perspective and orthographic. Run from the repository root:

    python docs/scene_pictures.py        # writes docs/scene_<pipeline>_<projection>.png
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from npr_post.core.resources import bundled_mesh

HERE = Path(__file__).resolve().parent


def scene_file(folder: Path) -> Path:
    spot = trimesh.load(bundled_mesh("spot"), force="mesh", process=False)
    box = trimesh.creation.box(extents=(1.4, 0.6, 1.4))
    box.unmerge_vertices()  # a vertex per face corner: flat faces, hard edges (normal lines)
    torus = trimesh.creation.torus(major_radius=0.55, minor_radius=0.2, major_sections=96, minor_sections=48)
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="box", transform=trimesh.transformations.translation_matrix([0, -0.3, 0]))
    lift = trimesh.transformations.translation_matrix([0, 0.73, 0])  # spot's feet at y = -0.73
    scene.add_geometry(spot, node_name="spot", transform=lift)
    stand = trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])
    stand[:3, 3] = [1.6, 0.15, 0.2]
    scene.add_geometry(torus, node_name="torus", transform=stand)
    path = folder / "scene.glb"
    scene.export(str(path))
    return path


def main() -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = scene_file(Path(folder))
        for pipeline in ("comic", "technical", "inked"):
            for projection in ("perspective", "orthographic"):
                out = HERE / f"scene_{pipeline}_{projection}.png"
                subprocess.run([sys.executable, "-m", "npr_post", "stylize", str(path), "-p", pipeline, "-o", str(out),
                                "--size", "640x420", "--azimuth", "200", "--elevation", "20",
                                "--projection", projection, "--crease-angle", "40"], check=True)


if __name__ == "__main__":
    main()
