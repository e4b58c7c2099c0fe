"""Run one node on the GPU and through its CPU twin on the same G-buffer.

Each node test wires the node to G-buffer roles with a one-node pipeline, so the
GPU side goes through the real parser, planner and executor.
"""

from __future__ import annotations

import numpy as np

from npr_post.core.gbuffer import BACKGROUND_DEPTH, Frame, GBuffer, view_vectors
from npr_post.nodes import REGISTRY
from npr_post.nodes import parse_pipeline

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
    """A seeded random G-buffer with a camera: smooth surfaces (normals, depth, UVs and rest
    positions are sums of low-frequency sines) over a smooth-edged background region, so
    decision boundaries (band and stroke edges, the silhouette) are lines, not noise."""
    rng = np.random.default_rng(seed)
    blob = smooth_field(rng, height, width, 1)[..., 0]
    cut = np.quantile(blob, background_share) if background_share > 0 else -np.inf
    coverage = (blob > cut).astype(np.float32)
    normal = smooth_field(rng, height, width, 3, scale=1.5)
    normal[..., 2] = np.abs(normal[..., 2]) + 0.3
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

    # A foreign render: smooth colour, premultiplied by an alpha that is fractional at the rim.
    alpha = np.clip(coverage + 0.3 * smooth_field(rng, height, width, 1)[..., 0], 0, 1)
    beauty = np.concatenate([(0.5 + 0.5 * smooth_field(rng, height, width, 3)) * alpha[..., None],
                             alpha[..., None]], axis=-1).astype(np.float32)
    albedo = ((0.5 + 0.4 * smooth_field(rng, height, width, 3)) * coverage[..., None]).astype(np.float32)
    camera = orbit_camera([0, 0, 0], 1.0, size=(width, height))
    return GBuffer(coverage=coverage, depth=depth, normal=normal.astype(np.float32), ndotl=ndotl,
                   uv=uv.astype(np.float32), pref=pref, id=coverage.copy(), world_to_camera=camera.world_to_camera,
                   world_to_ndc=camera.world_to_ndc, light=light, beauty=beauty, albedo=albedo)


def wiring(node_type) -> dict[str, str]:
    """The node's declared example wiring (NodeType.example): every input to a G-buffer role."""
    return dict(node_type.example)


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
    # A role the G-buffer lacks is left out, as the GPU reads it as 0 (an optional input).
    arrays = {socket: roles[ref.split(".")[1]] for socket, ref in inputs.items() if ref.split(".")[1] in roles}
    return node.type.cpu(arrays, node.params, frame)


def both_sides(device, gbuffer: GBuffer, type_name: str, params=None, inputs=None):
    """(("gpu", outputs), ("cpu", outputs)) of one node: for checks both sides must pass."""
    return (("gpu", run_gpu(device, gbuffer, type_name, params, inputs)),
            ("cpu", run_cpu(gbuffer, type_name, params, inputs)))


def beauty_gbuffer(rgba, width: int, height: int) -> GBuffer:
    """random_gbuffer's surface, fully covered, with `rgba` (one colour or an (H, W, 4) image) as
    its beauty: the input of the nodes that filter a colour."""
    g = random_gbuffer(width, height, seed=0, background_share=0.0)
    g.beauty = np.ascontiguousarray(np.broadcast_to(rgba, (height, width, 4)), dtype=np.float32)
    return g


def boundary_pixels(cpu: np.ndarray, jump: float) -> np.ndarray:
    """Pixels beside a decision boundary: where the twin's output changes by more than `jump`
    (any component) between the pixel and one of its 8 neighbours (clamped borders)."""
    values = cpu.reshape(cpu.shape[0], cpu.shape[1], -1).astype(np.float64)
    padded = np.pad(values, ((1, 1), (1, 1), (0, 0)), mode="edge")
    height, width = cpu.shape[:2]
    near = np.zeros((height, width), bool)
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            shifted = padded[dy:dy + height, dx:dx + width]
            near |= (np.abs(shifted - values) > jump).any(axis=-1)
    return near


def assert_twins_agree(gpu: np.ndarray, cpu: np.ndarray, type_name: str, output: str | None = None) -> None:
    """GPU against twin with the declaration's Tolerance for `output` (default: the first)."""
    node_type = REGISTRY[type_name]
    output = output or node_type.outputs[0].name
    tol = node_type.tolerance[output]
    assert gpu.shape == cpu.shape, (gpu.shape, cpu.shape)
    assert np.isfinite(gpu).all() and np.isfinite(cpu).all()
    cpu64 = cpu.astype(np.float64)
    over = np.abs(gpu.astype(np.float64) - cpu64) > tol.atol + tol.rtol * np.abs(cpu64)
    over = over.reshape(over.shape[0], over.shape[1], -1).any(axis=-1)
    # A boundary pixel flips by a whole step; 0.05 is far above any rounding error.
    near = boundary_pixels(cpu, 0.05)
    outside = over & ~near
    assert not outside.any(), (f"{type_name}.{output}: {int(outside.sum())} pixels away from any boundary differ "
                               f"by more than {tol.atol} + {tol.rtol}·|cpu|; first at (row, col) "
                               f"{tuple(int(v) for v in np.argwhere(outside)[0])}")
    share = float(over.mean())
    assert share <= tol.boundary_share, (f"{type_name}.{output}: {share:.2%} of pixels differ beside boundaries "
                                         f"(budget {tol.boundary_share:.2%})")


def spot_gbuffer(device, size=(96, 80)) -> GBuffer:
    """spot rendered (silhouette included) and read back, with every role a bundled pipeline
    may read: a foreign-style `beauty` (its toon shading, premultiplied) is added, and an
    `albedo` when the render has none."""
    from npr_post import Stylizer, load_mesh, orbit_camera

    mesh = load_mesh("spot")
    stylizer = Stylizer(device)
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=size, azimuth=215),
                         silhouette_width="2") as gpu:
        gbuffer = stylizer.read(gpu)
    shade = np.clip(gbuffer.ndotl, 0.2, 1.0)[..., None] * np.array([0.8, 0.6, 0.4], np.float32)
    gbuffer.beauty = np.concatenate([shade, np.ones_like(shade[..., :1])], -1) * gbuffer.coverage[..., None]
    if gbuffer.albedo is None:
        gbuffer.albedo = np.broadcast_to(np.float32(0.8), gbuffer.normal.shape) * gbuffer.coverage[..., None]
    gbuffer.beauty = gbuffer.beauty.astype(np.float32)
    gbuffer.albedo = np.ascontiguousarray(gbuffer.albedo, dtype=np.float32)
    return gbuffer
