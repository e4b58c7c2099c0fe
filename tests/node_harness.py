"""Run one node on the GPU and through its CPU twin on the same G-buffer.

Each node test wires the node to G-buffer roles with a one-node pipeline, so the
GPU side goes through the real parser, planner and executor.
"""

from __future__ import annotations

import numpy as np

from npr_post.core.gbuffer import BACKGROUND_DEPTH, Frame, GBuffer, view_vectors
from npr_post.nodes import REGISTRY
from npr_post.graph.pipeline import SOURCE
from npr_post.nodes import parse_pipeline

# Node → (largest error per component, share of pixels allowed above it).
# Thresholded outputs (toon's bands, hatching's strokes) get a small mismatch budget
# for pixels that sit on a boundary, where float rounding picks either side.
TOLERANCE = {
    "toon": (1e-5, 0.002),
    "gooch": (2e-4, 0.0),
    "hatching": (2e-3, 0.01),
    "composite": (1e-6, 0.0),
    "sobel_edges": (1e-3, 0.002),
}


def smooth_field(rng, height, width, channels, scale=1.0, waves=3):
    """A seeded smooth random field (H, W, C): sums of low-frequency sines."""
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
    out = np.zeros((height, width, channels))
    for c in range(channels):
        for _ in range(waves):
            fx, fy, phase = rng.uniform(0.5, 3.0) / width, rng.uniform(0.5, 3.0) / height, rng.uniform(0, 6.3)
            out[..., c] += np.sin(2 * np.pi * (fx * cols + fy * rows) + phase)
    return (out * scale / waves).astype(np.float32)


def random_gbuffer(width=67, height=43, seed=0, background_share=0.2) -> GBuffer:
    """A seeded random G-buffer with a camera, a background region and smooth UVs."""
    rng = np.random.default_rng(seed)
    coverage = (rng.random((height, width)) > background_share).astype(np.float32)
    normal = rng.normal(size=(height, width, 3)).astype(np.float32)
    normal[..., 2] = np.abs(normal[..., 2])
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    light = np.array([0.3, 0.8, 0.52])
    light /= np.linalg.norm(light)
    ndotl = (normal @ light.astype(np.float32)).astype(np.float32)
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float32)
    uv = np.stack([cols / width, rows / height], axis=-1) + 0.05 * smooth_field(rng, height, width, 2)
    pref = smooth_field(rng, height, width, 3, scale=2.0)
    depth = (3 + smooth_field(rng, height, width, 1)[..., 0]).astype(np.float32)
    off = coverage == 0
    depth[off] = BACKGROUND_DEPTH
    for array in (normal, uv, pref):
        array[off] = 0
    ndotl[off] = 0
    from npr_post.core.camera import orbit_camera

    camera = orbit_camera([0, 0, 0], 1.0, size=(width, height))
    return GBuffer(coverage=coverage, depth=depth, normal=normal, ndotl=ndotl, uv=uv.astype(np.float32),
                   pref=pref, id=coverage.copy(), world_to_camera=camera.world_to_camera,
                   world_to_ndc=camera.world_to_ndc, light=light)


def wiring(node_type) -> dict[str, str]:
    """Connect each input to a G-buffer role of the same format."""
    by_format = {"float": "ndotl", "vec2": "uv", "vec3": "normal"}
    preferred = {"ndotl": "ndotl", "normal": "normal", "view": "view", "uv": "uv", "pref": "pref",
                 "coverage": "coverage", "base": "pref", "lines": "ndotl"}
    return {s.name: f"{SOURCE}.{preferred.get(s.name, by_format[s.format])}" for s in node_type.inputs}


def one_node_pipeline(type_name: str, params: dict | None = None, inputs: dict | None = None):
    node_type = REGISTRY[type_name]
    inputs = inputs or wiring(node_type)
    lines = ["[pipeline]", 'name = "single"',
             "outputs = { " + ", ".join(f'{s.name} = "n.{s.name}"' for s in node_type.outputs) + " }",
             "[nodes.n]", f'type = "{type_name}"',
             "inputs = { " + ", ".join(f'{k} = "{v}"' for k, v in inputs.items()) + " }"]
    pipeline = parse_pipeline("\n".join(lines))
    if params:
        pipeline.nodes["n"].params.update(params)
    return pipeline, inputs


def run_gpu(device, gbuffer: GBuffer, type_name: str, params=None, inputs=None) -> dict[str, np.ndarray]:
    from npr_post.gpu.stylizer import Stylizer

    pipeline, _ = one_node_pipeline(type_name, params, inputs)
    stylizer = Stylizer(device)
    gpu = stylizer.upload(gbuffer)
    try:
        return stylizer.run(pipeline, gpu)
    finally:
        gpu.release()
        stylizer.close()


def run_cpu(gbuffer: GBuffer, type_name: str, params=None, inputs=None) -> dict[str, np.ndarray]:
    pipeline, inputs = one_node_pipeline(type_name, params, inputs)
    node = pipeline.nodes["n"]
    frame = Frame.of(gbuffer)
    roles = {**gbuffer.roles(), "view": view_vectors(frame)}
    arrays = {socket: roles[ref.split(".")[1]] for socket, ref in inputs.items()}
    if gbuffer.silhouette is None:
        arrays.pop("silhouette", None)
    return node.type.cpu(arrays, node.params, frame)


def assert_twins_agree(gpu: np.ndarray, cpu: np.ndarray, type_name: str) -> None:
    tolerance, budget = TOLERANCE[type_name]
    assert gpu.shape == cpu.shape, (gpu.shape, cpu.shape)
    assert np.isfinite(gpu).all() and np.isfinite(cpu).all()
    error = np.abs(gpu.astype(np.float64) - cpu)
    per_pixel = error.reshape(error.shape[0], error.shape[1], -1).max(axis=-1)
    share = float((per_pixel > tolerance).mean())
    assert share <= budget, (f"{type_name}: {share:.2%} of pixels differ by more than {tolerance} "
                             f"(budget {budget:.2%}); largest {per_pixel.max():.3g}")
