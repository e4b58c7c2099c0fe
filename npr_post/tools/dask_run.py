"""Frames on an existing Dask distributed cluster (`--scheduler tcp://host:8786`; the [dask] extra).

Each chunk of frames is one task. A worker plugin gives every worker process one thread that
owns its GL context, so the context and the compiled programs last from chunk to chunk and
GL is never called from two threads, whatever the worker's `--nthreads`. Workers read the
inputs and write the outputs themselves (paths are absolute: shared storage), and send back
only each frame's result. A worker that dies has its chunks rerun elsewhere by the scheduler
(up to its `distributed.scheduler.allowed-failures`); a chunk that keeps failing has its
frames recorded as failed.
"""

from __future__ import annotations

import logging
import uuid
from concurrent.futures import ThreadPoolExecutor

from npr_post.core.errors import UsageError
from npr_post.tools.frame_worker import BatchSpec, FrameJob, close_workers, failed_result, run_chunk

log = logging.getLogger("npr_post")

PLUGIN_NAME = "npr-post-gl"
CONNECT_SECONDS = 10  # to reach the scheduler and hear it say so
CONNECT_TIMEOUT = f"{CONNECT_SECONDS}s"
START_ONE = "; start one with 'dask scheduler' and workers with 'dask worker ADDRESS'"

try:
    from distributed import Client, WorkerPlugin, as_completed, get_worker
except ImportError:  # the [dask] extra is not installed: run_on_dask says so
    WorkerPlugin = object
    Client = None


_gl_thread: ThreadPoolExecutor | None = None  # this worker process's GL thread, for its whole life


def gl_thread() -> ThreadPoolExecutor:
    """The one thread of this process that makes and uses the GL context. It outlives any
    plugin instance: every batch registers the plugin again, and the context stays current
    only in the thread that made it."""
    global _gl_thread
    if _gl_thread is None:
        _gl_thread = ThreadPoolExecutor(1, thread_name_prefix="npr-gl")
    return _gl_thread


class GLWorkerPlugin(WorkerPlugin):
    """Runs chunks on the worker process's GL thread; when the worker closes (or the plugin is
    replaced by the next batch's), the last batch's meshes are released there."""

    name = PLUGIN_NAME

    def teardown(self, worker) -> None:
        gl_thread().submit(close_workers)  # after the chunk in hand; the event loop does not wait

    def run(self, spec: BatchSpec, jobs: list[FrameJob]) -> list[dict]:
        return gl_thread().submit(run_chunk, spec, jobs).result()


def dask_chunk(spec: BatchSpec, jobs: list[FrameJob]) -> list[dict]:
    """The task: a chunk of frames on this worker's GL thread."""
    return get_worker().plugins[PLUGIN_NAME].run(spec, jobs)


def run_on_dask(address: str, spec: BatchSpec, split):
    """Yield each frame's result as its chunk comes back from the cluster at `address`;
    `split(workers)` cuts the frames into chunks for that many workers."""
    if Client is None:
        raise UsageError("--scheduler needs Dask: pip install 'npr_post[dask]' (dask and distributed)")
    check_scheduler(address)
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"cannot reach the Dask scheduler at '{address}': {exc}" + START_ONE) from None
    try:
        workers = len(client.scheduler_info().get("workers", {}))
        if not workers:
            log.warning("warning: the Dask cluster at '%s' has no workers yet; the frames wait for one", address)
        client.register_plugin(GLWorkerPlugin(), name=PLUGIN_NAME)
        chunks = split(workers)
        batch = uuid.uuid4().hex[:8]
        futures = {client.submit(dask_chunk, spec, chunk, key=f"npr-post-{batch}-{index}", pure=False,
                                 retries=1): chunk for index, chunk in enumerate(chunks)}
        for future in as_completed(futures):
            chunk = futures[future]
            try:
                results = future.result()
            except Exception as exc:  # KilledWorker after the allowed failures, or a task that raised
                message = f"the Dask task failed: {type(exc).__name__}: {exc}"
                results = [failed_result(job, message) for job in chunk]
            yield from results
            future.release()
    finally:
        client.close()


def check_scheduler(address: str) -> None:
    """Ask whatever listens at `address` who it is, within CONNECT_SECONDS in all (the Client
    bounds only the connection, not the handshake after it): a closed port, a service that is
    not Dask (silent, or answering bytes whose length prefix asks for exabytes) or a tls://
    address without Dask's TLS settings is a usage error here, never a hang or a crash later."""
    import asyncio

    from distributed.comm import connect
    from distributed.security import Security

    async def identity():
        comm = await connect(address, timeout=CONNECT_TIMEOUT, **Security().get_connection_args("client"))
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        answer = asyncio.run(asyncio.wait_for(identity(), CONNECT_SECONDS))
    except (TimeoutError, asyncio.TimeoutError):
        raise UsageError(f"cannot reach the Dask scheduler at '{address}': no answer within {CONNECT_SECONDS} s"
                         + START_ONE) from None
    except Exception as exc:  # refused, unresolvable, garbage on the wire (MemoryError), TLS unset (TypeError)
        detail = "tls:// needs Dask's TLS settings (distributed.comm.tls in the Dask config)" \
            if address.startswith("tls://") and isinstance(exc, TypeError) else f"{type(exc).__name__}: {exc}"
        raise UsageError(f"cannot reach the Dask scheduler at '{address}': {detail}" + START_ONE) from None
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise UsageError(f"'{address}' answers, but not as a Dask scheduler" + START_ONE)
