"""One worker's side of a sequence run: frames through one GL context, with the next frame's
decode and the last frame's encode overlapping the GPU work.

    worker = worker_for(spec)                  # one per process and batch: context, programs, pool
    for result in worker.run(jobs):            # in frame order, one plain dict per frame
        ...

Three stages, each in its own thread: read (hash the input, decode the EXR) → GPU (upload or
draw, run the pipeline, read back) → write (encode, rename into place, hash the outputs). GL
calls stay on the thread that made the context; OpenEXR, OpenCV's encoders and hashlib
release the GIL, so the read and write of neighbouring frames run beside the GPU stage
(benchmarks/bench_sequence.py measures it). At most one frame is read ahead and one write is
pending, so memory stays at two frames' buffers.

A frame that fails (a damaged or missing file, a write the disk refuses) becomes a failed
result and the others go on; a lost GL context or a GPU failure ends the run (exit 4).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import socket
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import moderngl

from npr_post.core.allocator import keep_freed_memory
from npr_post.core.camera import DEFAULT_LIGHT
from npr_post.core.errors import GLContextError, NprError, first_line, not_a_file
from npr_post.graph.pipeline import parse_pipeline
from npr_post.gpu.context import check_thread
from npr_post.gpu.stylizer import Stylizer, render_gbuffer
from npr_post.io.batch_record import file_state
from npr_post.io.gbuffer_file import write_gbuffer
from npr_post.io.mesh import load_mesh
from npr_post.nodes import REGISTRY
from npr_post.tools.inputs import CameraOptions, ExrOptions, preparable, read_exr, render_mesh, when_header
from npr_post.tools.stylize import encoded_outputs, write_images


@dataclass(frozen=True)
class BatchSpec:
    """What every frame of a batch shares: plain data, sent to each worker once per chunk."""

    command: str  # "stylize" or "render"
    pipeline_text: str | None = None  # the canonical TOML (graph/writer.py); None for render
    pipeline_source: str = ""  # the file it came from: never written over
    exr: ExrOptions = field(default_factory=ExrOptions)
    fuse: bool = True
    compression: str = "zip"  # render's EXR compression
    autocrop: bool = False  # render's data window: the foreground's box (write_gbuffer)

    @property
    def key(self) -> str:
        return hashlib.sha256(pickle.dumps(self)).hexdigest()


@dataclass(frozen=True)
class FrameJob:
    """One frame: its number, input file (absolute), outputs {name: absolute path} and camera."""

    frame: int
    input: str
    outputs: dict[str, str]
    camera: CameraOptions
    is_exr: bool

    @property
    def key(self) -> str:
        """The frame's name in the batch record: its first output."""
        return next(iter(self.outputs.values()))


class _FrameFailed(Exception):
    """One frame's failure, with the stage it happened in."""


class FrameWorker:
    """A worker process's state for one batch: the pipeline, the stylizer (made on the first
    frame) and the meshes a turntable draws again and again."""

    def __init__(self, spec: BatchSpec):
        keep_freed_memory()  # (a pool process or a Dask worker: frame after frame, the same big arrays)
        self.spec = spec
        self.pipeline = (parse_pipeline(spec.pipeline_text, REGISTRY, spec.pipeline_source)
                         if spec.pipeline_text is not None else None)
        self._stylizer: Stylizer | None = None
        self._meshes: dict[tuple, tuple] = {}  # (path, crease angle) → (Mesh, GpuMesh), the last one
        self._states: dict[str, dict] = {}  # a mesh's file state, hashed once
        self.name = f"{socket.gethostname()}:{os.getpid()}"

    @property
    def stylizer(self) -> Stylizer:
        if self._stylizer is None:
            self._stylizer = Stylizer(fuse=self.spec.fuse)
        return self._stylizer

    def close(self) -> None:
        for _, gpu_mesh in self._meshes.values():
            gpu_mesh.release()
        self._meshes.clear()

    def run(self, jobs: list[FrameJob]):
        """Yield one result dict per job, in order (see module doc for the stages)."""
        if not jobs:
            return
        with ThreadPoolExecutor(1, thread_name_prefix="npr-read") as reader, \
                ThreadPoolExecutor(1, thread_name_prefix="npr-write") as writer:
            header = Future()  # the first frame's (size, roles), once its header is read
            next_read = reader.submit(self._read, jobs[0], header)
            pending = None  # (result, write future) of the frame before
            try:
                self._prepare(jobs[0], header, next_read)
                for index, job in enumerate(jobs):
                    read = next_read
                    next_read = reader.submit(self._read, jobs[index + 1]) if index + 1 < len(jobs) else None
                    result = {"frame": job.frame, "key": job.key, "input": job.input, "worker": self.name,
                              "status": "done", "stages": {}}
                    write = None
                    try:
                        payload, result["input_state"], result["stages"]["read"] = read.result()
                        started = time.perf_counter()
                        images = self._gpu(job, payload)
                        result["stages"]["gpu"] = time.perf_counter() - started
                        del payload
                        write = writer.submit(self._write, job, images)
                        del images
                    except _FrameFailed as exc:
                        result.update(status="failed", error=str(exc))
                    if pending is not None:
                        yield _finish(*pending)
                    pending = (result, write)
                if pending is not None:
                    done, pending = pending, None
                    yield _finish(*done)
            finally:
                if next_read is not None:
                    next_read.cancel()

    def _prepare(self, job: FrameJob, header: Future, read) -> None:
        """While the first frame is read: make the GL context and, once the reader has its
        header (`header`: (size, roles), or None when not worth it), allocate the textures a
        frame takes, as a single frame's run does (tools/inputs.load_input). The pool keeps
        them for the frames after."""
        stylizer = self.stylizer
        if self.spec.command != "stylize" or not job.is_exr:
            return
        targets = {name: Path(path) for name, path in job.outputs.items()}
        when_header(header, read, lambda size, roles: stylizer.reserve(
            self.pipeline, size, set(targets), encoded_outputs(self.pipeline, targets), upload_roles=roles))

    def _read(self, job: FrameJob, header: Future | None = None):
        """(payload, input state, seconds): a decoded G-buffer, or the mesh and its upload.
        `header` gets the G-buffer's (size, roles) as soon as its header is read (preparable)."""
        started = time.perf_counter()
        if not os.path.isfile(job.input):
            raise _FrameFailed(f"input '{job.input}' {not_a_file(job.input)}")
        try:
            if job.is_exr:
                state = file_state(job.input)
                on_layout = None if header is None else (
                    lambda layout: header.set_result(preparable(layout, windowed=True)))
                payload = read_exr(Path(job.input), self.spec.exr, relight=job.camera.light is not None,
                                   roles=self.pipeline.sources(), on_layout=on_layout)
            else:
                if job.input not in self._states:
                    self._states[job.input] = file_state(job.input)
                state = self._states[job.input]
                payload = None  # the mesh is loaded and uploaded on the GPU thread, once
        except Exception as exc:  # a bad frame, or a bug it meets: that frame fails, the others go on
            raise _FrameFailed(_message(exc)) from exc
        return payload, state, time.perf_counter() - started

    def _mesh(self, job: FrameJob):
        key = (job.input, job.camera.crease_angle)
        if key not in self._meshes:
            self.close()  # one mesh at a time: a turntable keeps it, a mesh sequence moves on
            mesh = load_mesh(Path(job.input), job.camera.crease_angle)
            self._meshes[key] = (mesh, self.stylizer.upload_mesh(mesh))
        return self._meshes[key]

    def _gpu(self, job: FrameJob, payload):
        """The frame's images ({name: array}) for stylize, its CPU G-buffer for render."""
        try:
            stylizer = self.stylizer
            check_thread()
            if self.spec.command == "render":
                mesh, gpu_mesh = self._mesh(job)
                return render_gbuffer(gpu_mesh, job.camera.camera(mesh), job.camera.light or DEFAULT_LIGHT,
                                      stylizer.device, job.camera.silhouette_width)
            pipeline = self.pipeline
            targets = {name: Path(path) for name, path in job.outputs.items()}
            encoded = encoded_outputs(pipeline, targets)
            if job.is_exr:
                gpu = stylizer.upload(payload, job.camera.light)
            else:
                mesh, gpu_mesh = self._mesh(job)
                gpu = render_mesh(stylizer, mesh, pipeline, job.camera, gpu_mesh=gpu_mesh)
            with gpu:
                return stylizer.run(pipeline, gpu, names=set(targets), encoded=encoded)
        except (GLContextError, moderngl.Error):
            raise  # the context is gone or the GPU failed: no frame after this one can run
        except Exception as exc:
            raise _FrameFailed(_message(exc)) from exc

    def _write(self, job: FrameJob, images) -> tuple[dict, float]:
        """({name: output state}, seconds)."""
        started = time.perf_counter()
        inputs = [job.input] + ([self.spec.pipeline_source] if self.spec.pipeline_source else [])
        targets = {name: Path(path) for name, path in job.outputs.items()}
        try:
            if self.spec.command == "render":
                write_gbuffer(images, targets["gbuffer"], self.spec.compression, inputs=inputs,
                              autocrop=self.spec.autocrop)
            else:
                write_images(self.pipeline, targets, images, encoded_outputs(self.pipeline, targets), inputs)
            states = {name: dict(path=str(path), **file_state(path)) for name, path in targets.items()}
        except Exception as exc:
            raise _FrameFailed(_message(exc)) from exc
        return states, time.perf_counter() - started


def _finish(result: dict, write) -> dict:
    if write is not None:
        try:
            result["outputs"], result["stages"]["write"] = write.result()
        except _FrameFailed as exc:
            result.update(status="failed", error=str(exc))
    result["seconds"] = sum(result["stages"].values())
    result["finished"] = time.time()
    return result


def failed_result(job: FrameJob, message: str) -> dict:
    """The result of a frame that never reached a worker's stages (its worker died)."""
    return {"frame": job.frame, "key": job.key, "input": job.input, "status": "failed", "error": message,
            "stages": {}, "seconds": 0.0, "finished": time.time(), "worker": None}


def _message(exc: BaseException) -> str:
    if isinstance(exc, MemoryError):
        return "out of memory"
    if isinstance(exc, OSError) and not isinstance(exc, NprError):
        where = f" '{exc.filename}'" if exc.filename else ""
        return f"cannot read or write{where}: {exc.strerror or exc}"
    if not isinstance(exc, (NprError, ValueError)):
        return f"internal error: {type(exc).__name__}: {first_line(exc)}"
    return first_line(exc)


_WORKERS: dict[str, FrameWorker] = {}  # this process's workers, by BatchSpec.key


def worker_for(spec: BatchSpec) -> FrameWorker:
    """This process's worker for the batch, made once: its GL context and programs are kept
    from chunk to chunk (a pool process or a Dask worker runs many)."""
    key = spec.key
    if key not in _WORKERS:
        for old in _WORKERS.values():  # a new batch in a long-lived worker: drop the last one's meshes
            old.close()
        _WORKERS.clear()
        _WORKERS[key] = FrameWorker(spec)
    return _WORKERS[key]


def run_chunk(spec: BatchSpec, jobs: list[FrameJob]) -> list[dict]:
    """A chunk of frames in this process: the entry point of pool and Dask workers."""
    return list(worker_for(spec).run(jobs))


def close_workers() -> None:
    for worker in _WORKERS.values():
        worker.close()
    _WORKERS.clear()

