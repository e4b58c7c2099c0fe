"""Frame sequences (SPEC §4): plan the frames of a shot, skip those already done, run the rest
in this process, in local worker processes or on a Dask cluster, and keep the batch record.

    jobs = plan_frames("shot/gb.####.exr", {"color": "out/comic.####.png"}, "1-24", camera)
    summary = run_batch(spec, jobs, runner=Runner(workers=2), progress=Progress(len(jobs)))
    summary.failed        # [(frame, message)]; the CLI exits 1 when it is not empty

A frame is up to date when its record entry says done, with the same npr_post version,
pipeline hash (graph/writer.py) and options hash (camera, EXR options, fusion), its input has
the recorded content and every output is there with the recorded content; `force` redoes it
anyway. The record is saved after every frame (or chunk, with workers), so a killed batch
rerun redoes only what was not finished.

A mesh INPUT turns into a turntable: frame k of the n chosen frames takes each camera range
(`--azimuth 0:360`, `--elevation`, `--light`) at k/n, so a 0:360 orbit loops without a
repeated frame.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import logging
import math
import multiprocessing
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from datetime import datetime, timezone
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from npr_post.core.console import ConsoleHandler
from npr_post.core.errors import NprError, UsageError, first_line
from npr_post.core.frames import FramePattern, Ramp, parse_frames
from npr_post.core.version import __version__
from npr_post.io.atomic import check_output, remove_stale_temporaries
from npr_post.io.batch_record import BatchRecord, same_file
from npr_post.tools.frame_worker import BatchSpec, FrameJob, FrameWorker, failed_result, run_chunk
from npr_post.tools.inputs import CameraOptions, input_path

log = logging.getLogger("npr_post")

MAX_CHUNK = 8  # frames per Dask task: enough to overlap decode and encode, small enough to spread
POOL_RETRIES = 2  # times a frame is resubmitted after its worker process died


def plan_frames(input_text: str, outputs: dict[str, str], frames_text: str | None, camera: CameraOptions,
                ramps: dict[str, Ramp] | None = None, exr_only: bool = False) -> list[FrameJob]:
    """The frames of a sequence run, each with its input, outputs and camera, checked before any
    frame runs (exit 2): every output has a frame pattern, no output is an input, the frames
    exist on disk or are chosen with --frames, camera ranges go with a mesh."""
    ramps = {name: ramp for name, ramp in (ramps or {}).items() if ramp.moves}
    in_pattern = FramePattern.find(input_text)
    out_patterns = {name: FramePattern.find(str(path)) for name, path in outputs.items()}
    flat = [str(path) for name, path in outputs.items() if out_patterns[name] is None]
    if flat:
        raise UsageError(f"a sequence writes one file per frame: give {', '.join(repr(p) for p in flat)} a frame "
                         "pattern such as ####")
    if in_pattern is not None:
        if ramps and input_text.lower().endswith(".exr"):
            raise UsageError(f"camera ranges ({', '.join('--' + n for n in ramps)}) need a mesh INPUT; "
                             f"'{input_text}' is a G-buffer sequence")
        frames = parse_frames(frames_text) if frames_text is not None else in_pattern.on_disk()
        if not frames:
            raise UsageError(f"no files match '{input_text}' (frame pattern {in_pattern.token}); check the path, "
                             "or choose frames with --frames")
        inputs = {frame: str(Path(in_pattern.path(frame)).absolute()) for frame in frames}
        is_exr = input_text.lower().endswith(".exr")  # else a mesh a frame (anim/mesh.####.obj)
        if exr_only and not is_exr:
            raise UsageError(f"'{input_text}' is not a G-buffer (.exr) sequence")
    else:
        if frames_text is None:
            raise UsageError(f"'{input_text}' is one file: a sequence needs a frame pattern in INPUT (such as "
                             "gb.####.exr) or, for a mesh turntable, --frames")
        source, is_exr = input_path(input_text)
        if is_exr or exr_only:
            raise UsageError(f"'{input_text}' is one G-buffer file, not a sequence: put a frame pattern (####) "
                             "in INPUT")
        frames = parse_frames(frames_text)
        inputs = {frame: str(source.absolute()) for frame in frames}
    n = len(frames)
    jobs = []
    for k, frame in enumerate(frames):
        paths = {name: str(Path(pattern.path(frame)).absolute()) for name, pattern in out_patterns.items()}
        jobs.append(FrameJob(frame, inputs[frame], paths, _camera_at(camera, ramps, k, n), is_exr))
    _check_outputs(jobs)
    return jobs


def _camera_at(camera: CameraOptions, ramps: dict[str, Ramp], k: int, n: int) -> CameraOptions:
    if not ramps:
        return camera
    values = {name: ramp.at(k, n) for name, ramp in ramps.items()}
    light = values.get("light")
    if light is not None and not np.linalg.norm(light) > 1e-6:
        raise UsageError(f"--light's range passes through zero length at frame {k} of {n}; choose ends that "
                         "do not point opposite ways")
    return replace(camera, **values)


def _check_outputs(jobs: list[FrameJob]) -> None:
    """No two frames write one file, none writes over an input frame: paths compared once
    resolved (`f.####/../c.png`, or frame folders that are links to one folder, name one file
    for every frame)."""
    seen: dict[str, int] = {}
    inputs = {os.path.realpath(job.input) for job in jobs}
    for job in jobs:
        for path in job.outputs.values():
            real = os.path.realpath(path)
            if real in seen:
                same = f"'{path}'" + (f" (that is '{real}')" if real != path else "")
                raise UsageError(f"frames {seen[real]} and {job.frame} would both write {same}; give each frame "
                                 "its own file")
            seen[real] = job.frame
            if real in inputs:
                raise UsageError(f"refusing to write '{path}' over an input frame; choose another output pattern")
    for folder in {str(Path(path).parent) for job in jobs for path in job.outputs.values()}:
        check_output(Path(folder) / "npr_post_batch.json", [])


def options_hash(spec: BatchSpec, job: FrameJob) -> str:
    """What a frame depends on besides its input and the pipeline: the command, its camera,
    the EXR options, fusion, compression and autocrop."""
    camera = asdict(job.camera)
    document = {"command": spec.command, "camera": camera, "exr": asdict(spec.exr), "fuse": spec.fuse,
                "compression": spec.compression if spec.command == "render" else None}
    if spec.command == "render" and spec.autocrop:  # (only when on: the records of full-window renders keep their hash)
        document["autocrop"] = True
    text = json.dumps(document, sort_keys=True, default=_plain)
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


@dataclass
class Summary:
    frames: int
    done: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    failed: list[tuple[int, str]] = field(default_factory=list)
    seconds: float = 0.0
    stages: dict[str, list[float]] = field(default_factory=dict)  # stage → seconds per frame
    records: list[str] = field(default_factory=list)
    unsaved: set[str] = field(default_factory=set)  # records that could not be written

    def as_dict(self) -> dict:
        ran = len(self.done) + len(self.failed)
        return {"frames": self.frames, "done": self.done, "skipped": self.skipped,
                "failed": [{"frame": frame, "error": message} for frame, message in self.failed],
                "seconds": round(self.seconds, 4),
                "frames_per_second": round(ran / self.seconds, 3) if self.seconds > 0 and ran else None,
                "median_stage_seconds": {stage: round(float(np.median(times)), 4)
                                         for stage, times in self.stages.items() if times},
                "records": self.records, "unsaved_records": sorted(self.unsaved)}


@dataclass(frozen=True)
class Runner:
    """Where the frames run: here (workers 0), in `workers` local processes, or on the Dask
    scheduler at `scheduler`."""

    workers: int = 0
    scheduler: str | None = None
    log_level: int = logging.WARNING

    def chunks(self, jobs: list[FrameJob], workers: int) -> list[list[FrameJob]]:
        """Contiguous runs of frames: about four chunks a worker, at most MAX_CHUNK frames each."""
        size = max(1, min(MAX_CHUNK, math.ceil(len(jobs) / (max(workers, 1) * 4))))
        return [jobs[i:i + size] for i in range(0, len(jobs), size)]

    def results(self, spec: BatchSpec, jobs: list[FrameJob]):
        """Yield each frame's result dict as it comes back."""
        if not jobs:
            return
        if self.scheduler is not None:
            from npr_post.tools.dask_run import run_on_dask  # only with the [dask] extra
            yield from run_on_dask(self.scheduler, spec, lambda workers: self.chunks(jobs, workers))
        elif self.workers > 0:
            yield from self._pool(spec, jobs)
        else:
            worker = FrameWorker(spec)
            try:
                yield from worker.run(jobs)
            finally:
                worker.close()

    def _pool(self, spec: BatchSpec, jobs: list[FrameJob]):
        """`workers` spawned processes, each with its own GL context (NPR_POST_EGL_DEVICE picks
        the GPU, as for one process) kept from frame to frame. One frame a task: each is recorded
        as soon as it is written (the processes overlap each other's reads and writes instead of
        their own). A frame whose process died is resubmitted."""
        waiting = [[job] for job in jobs]
        tries = {id(chunk): 0 for chunk in waiting}
        while waiting:
            # Frames in flight when a process died run again one at a time, first: the one that
            # kills its process is then the only one charged for it.
            suspects = [chunk for chunk in waiting if tries[id(chunk)] > 0]
            this_round = suspects or waiting
            later = [chunk for chunk in waiting if tries[id(chunk)] == 0] if suspects else []
            workers = 1 if suspects else min(self.workers, len(waiting))
            context = multiprocessing.get_context("spawn")  # a forked GL or EGL state is not safe
            started = context.SimpleQueue()  # each worker names the frame it takes on
            broken = []
            with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_pool_worker,
                                     initargs=(self.log_level, started)) as pool:
                try:
                    futures = {}
                    for chunk in this_round:
                        try:
                            futures[pool.submit(_pool_chunk, spec, chunk)] = chunk
                        except BrokenProcessPool:  # broken while the frames were being queued
                            broken.append(chunk)
                    for future in as_completed(futures):
                        try:
                            yield from future.result()
                        except BrokenProcessPool:
                            broken.append(futures[future])
                except BaseException:  # interrupted: stop the workers now rather than after their chunks
                    processes = list((pool._processes or {}).values())  # no public way before Python 3.14
                    pool.shutdown(wait=False, cancel_futures=True)
                    for process in processes:
                        process.terminate()  # SIGTERM: each finishes or removes the file it is writing
                    for process in processes:
                        process.join(timeout=30)
                    raise
            # A dead process fails every frame still pending in the pool: only those it had
            # begun count as a try (one frame that kills its process must not fail the shot).
            begun = set()
            while not started.empty():
                begun.add(started.get())
            if broken and not begun & {job.key for chunk in broken for job in chunk}:
                begun = {job.key for chunk in broken for job in chunk}  # died before any frame: all count
            waiting = later
            for chunk in broken:
                tries[id(chunk)] += any(job.key in begun for job in chunk)
                if tries[id(chunk)] > POOL_RETRIES:
                    for job in chunk:
                        yield failed_result(job, f"its worker process died {tries[id(chunk)]} times")
                else:
                    waiting.append(chunk)


_started = None  # a pool process: the queue it names each frame on before working on it


def _init_pool_worker(level: int, started=None) -> None:
    """A worker process: the parent's log level, and SIGTERM unwinding like Ctrl-C so that an
    output being written is finished or removed, never left half-written. On Linux the worker
    also gets that SIGTERM when its parent dies (even by SIGKILL), so no orphan goes on writing."""
    global _started
    _started = started
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM))
        if os.getppid() == 1:  # the parent died before the call
            os._exit(128 + signal.SIGTERM)
    handler = ConsoleHandler()  # stderr, waiting while this process's decode captures it
    handler.setFormatter(logging.Formatter("npr-post: %(message)s"))
    log.handlers[:] = [handler]
    log.propagate = False
    log.setLevel(level)


_in_task = False  # a pool process: whether a frame is being worked on


def _interrupt(signum, frame):
    if not _in_task:
        os._exit(128 + signum)  # idle: nothing to finish or remove
    for other in (signal.SIGINT, signal.SIGTERM):  # one unwinding: a second signal (Ctrl-C reaches
        signal.signal(other, signal.SIG_IGN)       # the whole group, then the parent's SIGTERM) waits
    raise KeyboardInterrupt


def _pool_chunk(spec: BatchSpec, jobs: list[FrameJob]) -> list[dict]:
    """run_chunk in a pool process; interrupted (SIGTERM from the parent, or Ctrl-C), the
    process ends once the output being written is whole or removed, taking no further task."""
    global _in_task
    _in_task = True
    try:
        if _started is not None:
            for job in jobs:
                _started.put(job.key)
        return run_chunk(spec, jobs)
    except KeyboardInterrupt:
        os._exit(130)
    finally:
        _in_task = False


def up_to_date(entry: dict | None, job: FrameJob, pipeline_hash: str | None, options: str) -> bool:
    try:
        return _matches(entry, job, pipeline_hash, options)
    except (AttributeError, KeyError, TypeError, ValueError):  # a hand-edited record: redo the frame
        return False


def _matches(entry, job: FrameJob, pipeline_hash: str | None, options: str) -> bool:
    if not entry or entry.get("status") != "done" or entry.get("version") != __version__:
        return False
    if entry.get("pipeline_hash") != pipeline_hash or entry.get("options_hash") != options:
        return False
    outputs = entry.get("outputs") or {}
    if set(outputs) != set(job.outputs):
        return False
    if not all(isinstance(outputs[name], dict) and outputs[name].get("path") == path and same_file(path, outputs[name])
               for name, path in job.outputs.items()):
        return False
    return same_file(job.input, entry.get("input_state"))


def run_batch(spec: BatchSpec, jobs: list[FrameJob], pipeline_hash: str | None, runner: Runner = Runner(),
              force: bool = False, progress=None) -> Summary:
    """Run the frames that are not up to date and record each as it finishes."""
    started = time.perf_counter()
    records: dict[Path, BatchRecord] = {}
    for job in jobs:
        folder = Path(job.key).parent
        if folder not in records:
            records[folder] = BatchRecord.load(folder)
    summary = Summary(len(jobs), records=[str(record.path) for record in records.values()])
    options = {job.key: options_hash(spec, job) for job in jobs}
    todo = []
    for job in jobs:
        entry = records[Path(job.key).parent].frames.get(job.key)
        if not force and up_to_date(entry, job, pipeline_hash, options[job.key]):
            summary.skipped.append(job.frame)
        else:
            todo.append(job)
    if progress is not None:
        progress.start(len(jobs), len(summary.skipped))
    by_key = {job.key: job for job in todo}
    try:
        for result in runner.results(spec, todo):
            job = by_key[result["key"]]
            record = records[Path(job.key).parent]
            record.frames[job.key] = _entry(result, pipeline_hash, options[job.key])
            _save(record, summary)
            if result["status"] == "done":
                summary.done.append(job.frame)
            else:
                summary.failed.append((job.frame, result.get("error", "failed")))
            for stage, seconds in result.get("stages", {}).items():
                summary.stages.setdefault(stage, []).append(seconds)
            if progress is not None:
                progress.update(result)
    finally:
        for record in records.values():
            if str(record.path) in summary.unsaved:
                _save(record, summary)  # one more try at the end (the disk may have room now)
        for folder in {Path(path).parent for job in jobs for path in job.outputs.values()} | set(records):
            remove_stale_temporaries(folder, again=True)  # what a killed worker left behind
        if progress is not None:
            progress.finish()
    summary.done.sort()
    summary.failed.sort()
    summary.seconds = time.perf_counter() - started
    return summary


def _save(record: BatchRecord, summary: "Summary") -> None:
    """Save the record; a record that cannot be written (a full disk) is said once and tried
    again later, and the frames go on: their outputs are whole, a rerun would redo them."""
    try:
        record.save()
        summary.unsaved.discard(str(record.path))
    except (NprError, OSError) as exc:
        if str(record.path) not in summary.unsaved:
            log.warning("warning: cannot save the batch record: %s (the frames go on; a rerun redoes those it "
                        "does not list)", first_line(exc))
        summary.unsaved.add(str(record.path))


def _entry(result: dict, pipeline_hash: str | None, options: str) -> dict:
    entry = {"frame": result["frame"], "input": result["input"], "input_state": result.get("input_state"),
             "pipeline_hash": pipeline_hash, "options_hash": options, "version": __version__,
             "status": result["status"], "outputs": result.get("outputs", {}),
             "seconds": round(result.get("seconds", 0.0), 4),
             "stages": {k: round(v, 4) for k, v in result.get("stages", {}).items()},
             "finished": datetime.fromtimestamp(result.get("finished", time.time()), timezone.utc).isoformat(
                 timespec="milliseconds"),
             "worker": result.get("worker")}
    if result["status"] != "done":
        entry["error"] = result.get("error")
    return entry


def _plain(value):
    """JSON for what the options hold besides plain values: paths and numpy arrays."""
    return str(value) if isinstance(value, Path) else np.asarray(value).tolist()
