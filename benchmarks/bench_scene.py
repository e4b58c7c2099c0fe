"""A large scene: a glTF of 100 instances of a 100k-triangle torus (10 M triangles) through
`comic` at 1080p, one sample per pixel, with where the time goes.

    python benchmarks/bench_scene.py [--instances 100] [--size 1920x1080]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import parse_size  # noqa: E402

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from npr_post import Stylizer, load_mesh, load_pipeline, orbit_camera  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=100)
    parser.add_argument("--size", default="1920x1080")
    args = parser.parse_args()
    torus = trimesh.creation.torus(major_radius=1, minor_radius=0.3, major_sections=250, minor_sections=200)
    scene = trimesh.Scene()
    side = int(np.ceil(np.sqrt(args.instances)))
    for index in range(args.instances):
        transform = np.eye(4)
        transform[:3, 3] = [(index % side) * 3.0, (index // side) * 3.0, 0.0]
        scene.add_geometry(torus, node_name=f"torus{index}", geom_name="torus", transform=transform)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "scene.glb"
        scene.export(str(path))
        print(f"{args.instances} instances of a {len(torus.faces):,}-triangle torus, {path.stat().st_size:,} bytes; "
              f"load average {os.getloadavg()[0]:.2f}")
        times = {}
        start = time.perf_counter()
        mesh = load_mesh(path)
        times["load (parse, per-instance copies, normals)"] = time.perf_counter() - start
        stylizer = Stylizer()
        pipeline = load_pipeline("comic")
        camera = orbit_camera(*mesh.bounding_sphere(), size=parse_size(args.size), elevation=35.0)
        start = time.perf_counter()
        gpu_mesh = stylizer.upload_mesh(mesh)
        times["upload (vertex buffers, edge adjacency)"] = time.perf_counter() - start
        for label in ("first frame (compiles)", "frame"):
            start = time.perf_counter()
            with stylizer.render(gpu_mesh, camera, silhouette_width="2") as gpu:
                stylizer.run(pipeline, gpu, names={"color"}, encoded={"color"})
            times[label] = time.perf_counter() - start
        gpu_mesh.release()
    print(f"{mesh.triangle_count:,} triangles in {len(mesh.object_names)} objects at {args.size}:")
    for label, seconds in times.items():
        print(f"  {label:<44} {seconds:7.2f} s")
    print(f"  peak resident memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.1f} GiB")


if __name__ == "__main__":
    main()
