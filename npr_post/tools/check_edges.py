"""`npr-post check-edges`: the GPU edge node against its OpenCV twin on the same buffers.

The edge node of a pipeline (default: the node named `edges`) runs on the GPU; its
CPU twin (cv2.Sobel, BORDER_REPLICATE) runs on the very G-buffer the GPU read,
read back once. Agreement is scored with precision, recall and F1 at a pixel
tolerance; the run fails (exit 1) below MIN_F1.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from npr_post.tools.edge_metrics import difference_clusters, edge_scores, line_threshold
from npr_post.core.errors import GLContextError, NprError, UsageError, first_line
from npr_post.gpu.textures import read_value
from npr_post.graph.pipeline import GBUFFER_SOCKETS, SOURCE, NodeSpec, Pipeline, Ref
from npr_post.io.atomic import check_not_input, write_batch
from npr_post.io.images import write_output
from npr_post.tools.inputs import CameraOptions, ExrOptions, input_path, load_input

MIN_F1 = 0.99  # below this the GPU and OpenCV edge maps are said to disagree


def edge_node_pipeline(pipeline: Pipeline, node_name: str) -> Pipeline:
    """A pipeline holding just the edge node, with its inputs and parameters, without the
    silhouette: both sides would merge the same channel, which only inflates agreement."""
    node = pipeline.nodes.get(node_name)
    if node is None:
        raise UsageError(f"pipeline '{pipeline.name}' has no node '{node_name}' "
                         f"(nodes: {', '.join(pipeline.nodes)}); choose one with --node")
    outputs = {s.name: Ref(node_name, s.name) for s in node.type.outputs}
    if "edges" not in outputs:
        raise UsageError(f"node '{node_name}' is a {node.type.name}, which has no 'edges' output")
    foreign = [str(ref) for ref in node.inputs.values() if ref.node != SOURCE]
    if foreign:
        raise UsageError(f"node '{node_name}' reads {', '.join(foreign)}; check-edges needs an edge node that "
                         "reads the G-buffer directly")
    return Pipeline(pipeline.name, pipeline.doc, pipeline.source, {node_name: without_silhouette(node)}, outputs,
                    [node_name])


def without_silhouette(node: NodeSpec) -> NodeSpec:
    """The node with its gbuffer.silhouette input disconnected (it then reads 0)."""
    inputs = {k: r for k, r in node.inputs.items() if not (r.node == SOURCE and r.socket == "silhouette")}
    return NodeSpec(node.name, node.type, inputs, dict(node.params))


def twin_outputs(node: NodeSpec, gpu) -> dict:
    """The node's CPU twin on the G-buffer the GPU reads, read back (roles it lacks are left out)."""
    if any(ref.node != SOURCE for ref in node.inputs.values()):
        raise UsageError(f"node '{node.name}' reads other nodes; its CPU twin needs an edge node that reads "
                         "the G-buffer directly")
    gpu.complete([ref.socket for ref in node.inputs.values()])
    arrays = {socket: read_value(gpu.roles[ref.socket], GBUFFER_SOCKETS[ref.socket])
              for socket, ref in node.inputs.items() if ref.socket in gpu.roles}
    return node.type.cpu(arrays, node.params, gpu.frame)


def check_edges(stylizer, pipeline: Pipeline, gpu, node_name: str = "edges",
                tolerance: int = 1) -> tuple[dict, np.ndarray, np.ndarray]:
    single = edge_node_pipeline(pipeline, node_name)
    node = single.nodes[node_name]
    stylizer.run(single, gpu, names={"edges"})  # warm: compile once, outside the timing
    start = time.perf_counter()
    gpu_edges = stylizer.run(single, gpu, names={"edges"})["edges"]
    gpu_ms = (time.perf_counter() - start) * 1e3

    start = time.perf_counter()
    cpu_edges = twin_outputs(node, gpu)["edges"]
    cpu_ms = (time.perf_counter() - start) * 1e3  # includes reading the G-buffer back

    threshold = line_threshold(node, gpu.size[1])
    scores = edge_scores(gpu_edges, cpu_edges, tolerance, threshold)
    report = {
        "line_threshold": round(threshold, 6),
        **scores.as_dict(),
        "tolerance_px": tolerance,
        "min_f1": MIN_F1,
        "passed": scores.f1 >= MIN_F1,
        "difference": difference_clusters(gpu_edges, cpu_edges),
        "gpu_ms": round(gpu_ms, 2),
        "cpu_ms": round(cpu_ms, 2),
        "size": list(gpu.size),
        "node": node_name,
        "params": {k: list(v) if isinstance(v, tuple) else v for k, v in node.params.items()},
    }
    return report, gpu_edges, cpu_edges


def save_maps(folder: Path, gpu_edges: np.ndarray, cpu_edges: np.ndarray, inputs=()) -> list[Path]:
    """gpu_edges.png, cpu_edges.png and difference.png (|gpu − cpu|, ×4 so small ones show),
    written together or not at all."""
    folder.mkdir(parents=True, exist_ok=True)
    difference = np.clip(np.abs(gpu_edges - cpu_edges) * 4, 0, 1).astype(np.float32)
    written = []
    with write_batch():
        for name, array in (("gpu_edges", gpu_edges), ("cpu_edges", cpu_edges), ("difference", difference)):
            written.append(write_output(folder / f"{name}.png", array, "float", inputs=inputs))
    return written


SAVED = ("gpu_edges.png", "cpu_edges.png", "difference.png")


def check_input(input_text: str, pipeline: Pipeline, camera: CameraOptions = CameraOptions(),
                exr: ExrOptions = ExrOptions(), node_name: str = "edges", tolerance: int = 1,
                save: Path | None = None, fuse: bool = True) -> dict:
    """check_edges on INPUT (a mesh or a G-buffer EXR); `save` writes the three maps there."""
    if save is not None:  # before any work: a folder (or one to make), no file over an input
        if save.exists() and not save.is_dir():
            raise UsageError(f"--save '{save}' exists and is not a folder")
        source, _ = input_path(input_text)
        for name in SAVED:
            check_not_input(save / name, [source])
    # One sample per pixel: the CPU twin reads the very textures the GPU edges came from.
    loaded = load_input(input_text, pipeline, replace(camera, samples=1), exr, fuse=fuse)
    with loaded.gpu:
        report, gpu_edges, cpu_edges = check_edges(loaded.stylizer, pipeline, loaded.gpu, node_name, tolerance)
    report["input"], report["pipeline"] = str(loaded.source), pipeline.name
    if save is not None:
        report["saved"] = [str(p) for p in save_maps(save, gpu_edges, cpu_edges, inputs=[loaded.source])]
    return report


def report_lines(report: dict) -> list[str]:
    """The report as the lines `npr-post check-edges` prints."""
    d = report["difference"]
    largest = d["largest"][0] if d["largest"] else None
    return [
        f"check-edges {report['input']} ({report['size'][0]}x{report['size'][1]}, node '{report['node']}' of "
        f"{report['pipeline']}): precision {report['precision']:.4f}  recall {report['recall']:.4f}  "
        f"f1 {report['f1']:.4f} (tolerance {report['tolerance_px']} px, pass at >= {MIN_F1})",
        f"  differing pixels {d['share']:.3%} in {d['clusters']} clusters"
        + (f"; largest {largest['pixels']} px at x={largest['x']} y={largest['y']}" if largest else ""),
        f"  GPU {report['gpu_ms']:.1f} ms (edge node + read-back), OpenCV twin {report['cpu_ms']:.1f} ms",
    ]


def check_frames(jobs, pipeline: Pipeline, exr: ExrOptions = ExrOptions(), node_name: str = "edges",
                 tolerance: int = 1, save: Path | None = None, fuse: bool = True):
    """check_input on every frame of a sequence (tools/sequence.plan_frames) in this process,
    yielding (frame, report, None) or (frame, None, message) for a frame that could not be
    read; with `save`, each frame's maps go to save/NNNN/."""
    for job in jobs:
        folder = None if save is None else save / f"{job.frame:04d}"
        try:
            yield job.frame, check_input(job.input, pipeline, job.camera, exr, node_name, tolerance, folder, fuse), None
        except GLContextError:
            raise  # no frame after this one can run
        except (NprError, OSError, MemoryError) as exc:  # this frame's file or size: the others go on
            yield job.frame, None, "out of memory" if isinstance(exc, MemoryError) else first_line(exc)
