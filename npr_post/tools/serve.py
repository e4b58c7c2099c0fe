"""`npr-post serve INPUT -p PIPELINE`: a local page to tune a look by eye.

    $ npr-post serve spot -p comic --size 960x540
    serving http://127.0.0.1:8765/?token=3q… (Ctrl-C to stop)

One process, one GL context on one thread (`Session.gl`: EGL keeps a context current in
the thread that made it, as tools/dask_run.py does for Dask workers). INPUT goes through
the same loading as `stylize` (tools/inputs.py) once: the G-buffer stays on the GPU, the
programs compile once per device, and the executor keeps the passes that read no
parameter (the Sobel gradients) for as long as the G-buffer lives. A slider's setting
travels over a WebSocket; the latest one wins (older ones still waiting are dropped), a
preview (the pipeline on a one-sample G-buffer, at half size) goes back first and the full
image (the file `stylize` would write, byte for byte the same PNG encoding) when the
slider rests for REST_SECONDS.

Safety: the server binds 127.0.0.1 unless `--host` says otherwise; every request carries
the random token of the printed URL (query `token=` or header `X-NPR-Token`), or gets 403;
a request whose Origin is not this page's, or whose Host is not the address served (DNS
rebinding), gets 403; the routes are fixed (the page's three assets and a small JSON API,
no path reaches the file system: the only files read are INPUT and the pipeline named on
the command line); a malformed request gets a 4xx with a one-line message and the server
goes on.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import ipaddress
import json
import logging
import queue
import secrets
import socket
import struct
import sys
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass, replace
from pathlib import Path
from urllib.parse import parse_qs

import numpy as np

from npr_post.core.errors import InputError, UsageError
from npr_post.core.frames import is_sequence
from npr_post.core.resources import resource_dir
from npr_post.graph.pipeline import Pipeline
from npr_post.graph.writer import pipeline_toml
from npr_post.io.images import encode_srgb8, srgb8_bytes, srgb_encode, to_8bit
from npr_post.io.mesh import load_mesh
from npr_post.tools import sequence
from npr_post.tools.inputs import (DEFAULT_SAMPLES, CameraOptions, ExrOptions, input_path, mesh_silhouette,
                                   read_exr, render_mesh)
from npr_post.tools.serve_schema import SettingError, apply_settings, pipeline_schema, settings_of, view_pipeline

log = logging.getLogger("npr_post")

ASSETS = {"/": ("index.html", "text/html; charset=utf-8"),
          "/app.js": ("app.js", "text/javascript; charset=utf-8"),
          "/style.css": ("style.css", "text/css; charset=utf-8")}
MAX_BODY = 1 << 20  # a request is a few hundred bytes of settings; more is malformed
DISCONNECT_POLL_SECONDS = 0.1  # how often a queued HTTP render looks whether its client is still there
WS_MAX_SIZE = 16 * MAX_BODY  # a WebSocket message over MAX_BODY gets an error; over this, the socket closes (1009)
REST_SECONDS = 0.25  # the full image is drawn once the slider has rested this long (a full
# render cannot be stopped once begun, so the next preview waits for it: a hand that pauses
# less than this between moves never waits behind one)
PREVIEW_SCALE = 2  # the preview is 1/PREVIEW_SCALE of the image's width and height
TOKEN_HEADER = "x-npr-token"
# Each edge_type channel's colour in its false-colour view, as 8-bit sRGB over white (the page's
# legend shows the same list): strong hues that stay apart where lines of two kinds meet.
EDGE_TYPE_COLOURS = (("silhouette", (220, 30, 30)), ("depth", (30, 90, 230)),
                     ("crease", (20, 160, 60)), ("id", (240, 150, 0)))


_UNLOADED = object()  # Session._frame while no frame's G-buffer is on the GPU


@dataclass(frozen=True)
class Rendered:
    png: bytes
    width: int
    height: int
    ms: float  # on the GL thread: the passes, the read-back and the PNG encoding


class _GLThread:
    """One thread that runs the calls submitted to it in order, as a one-thread
    ThreadPoolExecutor does, except that it is a daemon: the process need not wait for it. A
    Ctrl-C during a 4096² start-up (a supersampled 8192² render) used to end the process 7–10 s
    later, once the draw it could not stop had finished."""

    def __init__(self):
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()  # no call queued behind the stop
        self._stopped = False
        self._thread = threading.Thread(target=self._work, name="npr-serve-gl", daemon=True)
        self._thread.start()

    def submit(self, function, *args) -> Future:
        future = Future()
        with self._lock:
            if self._stopped:
                raise RuntimeError("the GL thread has stopped")
            self._calls.put((future, function, args))
        return future

    def _work(self) -> None:
        while (call := self._calls.get()) is not None:
            future, function, args = call
            if future.set_running_or_notify_cancel():  # (False: cancelled while it waited)
                try:
                    future.set_result(function(*args))
                except BaseException as exc:
                    future.set_exception(exc)
            del call, future, function, args  # (nothing of a finished call is kept alive here)

    def shutdown(self, wait: bool = True) -> None:
        """No more calls; with `wait`, once those queued have run."""
        with self._lock:
            if not self._stopped:
                self._stopped = True
                self._calls.put(None)
        if wait:
            self._thread.join()


class Session:
    """The GL side of the server: the context's thread, the G-buffer(s) on the GPU and the
    base pipeline. Every method that touches GL runs on `self.gl` (call them through `call`)."""

    def __init__(self, input_text: str, pipeline: Pipeline, camera: CameraOptions = CameraOptions(),
                 exr: ExrOptions = ExrOptions(), fuse: bool = True, frames_text: str | None = None, ramps=None):
        self.base = pipeline
        self.exr = exr
        self.fuse = fuse
        if is_sequence(input_text, {}, frames_text):
            self.jobs = {job.frame: job for job in sequence.plan_frames(input_text, {}, frames_text, camera, ramps)}
        else:
            source, is_exr = input_path(input_text)
            self.jobs = {None: sequence.FrameJob(None, str(source), {}, camera, is_exr)}
        first = next(iter(self.jobs.values()))
        if first.is_exr and camera.samples not in (None, 1):  # (a sequence too, as stylize refuses it)
            named = input_text if first.frame is not None else first.input
            raise UsageError(f"--samples {camera.samples} needs a mesh input: '{named}' holds one sample per pixel")
        self.gl = _GLThread()
        self._frame = _UNLOADED
        self._full = self._preview = self._mesh = self._gpu_mesh = self._silhouette = None
        self._cache = contextlib.ExitStack()
        try:
            self.call(self._open)
        except BaseException as exc:
            # An error ended the call; a Ctrl-C or SIGTERM did not: the draw goes on, unwaited.
            self.gl.shutdown(wait=isinstance(exc, Exception))
            raise
        self.size = self._full.size[0] // self._full.samples, self._full.size[1] // self._full.samples
        self.views = [*self.base.outputs, *(r for r in self._full.roles if r not in self.base.outputs)]

    def call(self, function, *args):
        """Run `function(*args)` on the GL thread and return its result (raising its error)."""
        return self.gl.submit(function, *args).result()

    @property
    def frames(self) -> list:
        return [f for f in self.jobs if f is not None]

    def _open(self) -> None:
        from npr_post.gpu.context import describe
        from npr_post.gpu.stylizer import Stylizer

        self.stylizer = Stylizer(fuse=self.fuse)  # the process's one context, made on this thread
        log.debug("%s", describe(self.stylizer.ctx))
        self._load(next(iter(self.jobs)), self.base)

    def _load(self, frame, pipeline: Pipeline) -> None:
        """Make `frame`'s G-buffer the one on the GPU (drawn for `pipeline`'s silhouette width)."""
        job = self.jobs[frame]
        self._release()
        self._frame = _UNLOADED  # until it has loaded: a frame that failed is tried again next time
        source = Path(job.input)
        if job.is_exr:
            gbuffer = read_exr(source, self.exr, relight=job.camera.light is not None)
            self._full = self._preview = self.stylizer.upload(gbuffer, job.camera.light)
            self._silhouette = None
        else:
            self._mesh = load_mesh(source, job.camera.crease_angle)
            self._gpu_mesh = self.stylizer.upload_mesh(self._mesh)
            self._draw(job.camera, pipeline)
        self._frame = frame
        self._cache.enter_context(self.stylizer.executor.reusing_unchanged_passes())

    def _draw(self, camera: CameraOptions, pipeline: Pipeline) -> None:
        self._silhouette = mesh_silhouette(pipeline, camera)
        self._full = render_mesh(self.stylizer, self._mesh, pipeline, camera, gpu_mesh=self._gpu_mesh)
        samples = DEFAULT_SAMPLES if camera.samples is None else camera.samples
        self._preview = self._full if samples == 1 else render_mesh(
            self.stylizer, self._mesh, pipeline, replace(camera, samples=1), gpu_mesh=self._gpu_mesh)

    def _release(self, keep_mesh: bool = False) -> None:
        self._cache.close()  # the kept passes read this G-buffer's textures: they go first
        for gpu in {id(g): g for g in (self._full, self._preview) if g is not None}.values():
            gpu.release()
        self._full = self._preview = None
        if not keep_mesh and self._gpu_mesh is not None:
            self._gpu_mesh.release()
            self._gpu_mesh = self._mesh = None

    def _ready(self, frame, pipeline: Pipeline) -> None:
        """Load another frame, or draw the mesh again when the way its silhouette is drawn changed."""
        if frame not in self.jobs:
            raise SettingError(f"no frame {frame!r} (frames: {', '.join(map(str, self.frames)) or 'none'})")
        if frame != self._frame:
            self._load(frame, pipeline)
        elif self._mesh is not None and mesh_silhouette(pipeline, self.jobs[frame].camera) != self._silhouette:
            self._release(keep_mesh=True)
            self._frame = _UNLOADED
            self._draw(self.jobs[frame].camera, pipeline)
            self._frame = frame
            self._cache.enter_context(self.stylizer.executor.reusing_unchanged_passes())

    @property
    def frame(self):
        """The frame on the GPU now (None for one file, or while none has loaded)."""
        return None if self._frame is _UNLOADED else self._frame

    def render(self, pipeline: Pipeline, view: str, frame, stage: str) -> Rendered:
        """One view of `pipeline` as a PNG: stage 'full' the image stylize writes, 'preview'
        the pipeline on the one-sample G-buffer at 1/PREVIEW_SCALE size."""
        start = time.perf_counter()
        self._ready(frame, pipeline)
        gpu = self._full if stage == "full" else self._preview
        cut = view_pipeline(pipeline, view, gpu.roles)
        color = cut.output_is_color(view)
        image = self.stylizer.run(cut, gpu, names={view}, encoded={view} if color else set())[view]
        rgba8 = image if color else display_pixels(image, view)
        if stage != "full":
            import cv2

            height, width = rgba8.shape[:2]
            small = (max(1, width // PREVIEW_SCALE), max(1, height // PREVIEW_SCALE))
            rgba8 = cv2.resize(rgba8, small, interpolation=cv2.INTER_AREA)
        png = srgb8_bytes(rgba8)
        return Rendered(png, rgba8.shape[1], rgba8.shape[0], (time.perf_counter() - start) * 1e3)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.call(self._release)
        self.gl.shutdown(wait=True)


def display_pixels(image: np.ndarray, view: str) -> np.ndarray:
    """A data output or G-buffer role as 8-bit RGBA for the page. Data outputs are what
    `stylize --output` writes (clamp(x, 0, 1)·255), except: edge_type in false colour (one
    colour per detector, EDGE_TYPE_COLOURS), depth from near (white) to far (black) over
    the surface, normals and N·L from [−1, 1], positions over their extent, ids spread over
    the grey levels, linear colour roles (albedo, beauty) with the sRGB curve."""
    image = np.nan_to_num(np.asarray(image, dtype=np.float32))
    height, width = image.shape[:2]
    alpha = np.ones((height, width, 1), np.float32)
    if view == "edge_type":
        rgb = np.ones((height, width, 3), np.float32)
        for channel, (_, colour) in enumerate(EDGE_TYPE_COLOURS):  # each kind over the ones before
            cover = np.clip(image[..., channel:channel + 1], 0, 1)
            rgb = rgb * (1 - cover) + np.asarray(colour, np.float32) / 255 * cover
        return np.concatenate([to_8bit(rgb), to_8bit(alpha)], axis=-1)
    if view == "beauty":
        return encode_srgb8(image)
    if view == "albedo":
        return np.concatenate([to_8bit(srgb_encode(image)), to_8bit(alpha)], axis=-1)
    if view == "depth":
        surface = image < 1e9
        near, far = (float(image[surface].min()), float(image[surface].max())) if surface.any() else (0.0, 1.0)
        image = np.where(surface, 1.0 - (image - near) / max(far - near, 1e-12), 0.0)
    elif view in ("normal", "ndotl"):
        image = image * 0.5 + 0.5
    elif view == "pref":
        image = image / max(float(np.abs(image).max()), 1e-12) * 0.5 + 0.5
    elif view == "id":
        image = image / max(float(image.max()), 1.0)
    if image.ndim == 2:
        image = image[..., None]
    if image.shape[-1] == 2:
        image = np.concatenate([image, np.zeros_like(image[..., :1])], axis=-1)
    rgb = np.repeat(image[..., :1], 3, axis=-1) if image.shape[-1] == 1 else image[..., :3]
    return np.concatenate([to_8bit(rgb), to_8bit(alpha)], axis=-1)


# ---------------------------------------------------------------------------- the web side


class Guard:
    """ASGI middleware in front of every route: the Host must be an address served, an Origin
    (which browsers send with every WebSocket and POST) must be that Host's, a browser's
    cross-site fetch is refused, and the token must be there. Anything else: 403, one line."""

    def __init__(self, app, token: str, hosts: set[str] | None):
        self.app = app
        self.token = token
        self.hosts = hosts  # None: any Host (a --host that is not loopback: the names it is reached by are unknown)

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        problem = self.problem(headers, scope.get("query_string", b"").decode("latin-1"))
        if problem is None:
            return await self.app(scope, receive, send)
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008, "reason": problem})  # before accept: HTTP 403
            return
        from starlette.responses import PlainTextResponse

        await PlainTextResponse(problem + "\n", status_code=403)(scope, receive, send)

    def problem(self, headers: dict, query: str) -> str | None:
        host = headers.get("host", "")
        if self.hosts is not None and host not in self.hosts:
            return f"forbidden: Host '{host}' is not the address this server was started on"
        origin = headers.get("origin")
        if origin is not None and origin != f"http://{host}":
            return f"forbidden: cross-origin request from '{origin}'"
        if headers.get("sec-fetch-site") == "cross-site":
            return "forbidden: cross-site request"
        given = parse_qs(query).get("token", [headers.get(TOKEN_HEADER, "")])[0]
        if not secrets.compare_digest(given.encode(), self.token.encode()):
            return "forbidden: missing or wrong token (use the URL the server printed)"
        return None


def create_app(session, token: str, hosts: set[str] | None, on_ready=None):
    """The Starlette app: the page's assets, /api/schema, /api/render, /api/pipeline.toml and
    the /ws live updates, behind `Guard`. `session` runs the GL work (Session, or a stand-in
    with the same methods in tests); `on_ready` is called once the server is up."""
    from starlette.applications import Starlette
    from starlette.responses import JSONResponse, PlainTextResponse, Response
    from starlette.routing import Route, WebSocketRoute
    from starlette.websockets import WebSocketDisconnect

    assets = {path: ((resource_dir("web") / name).read_text(encoding="utf-8"), media)
              for path, (name, media) in ASSETS.items()}
    headers = {"Cache-Control": "no-store", "Referrer-Policy": "no-referrer", "X-Content-Type-Options": "nosniff",
               "X-Frame-Options": "DENY",
               "Content-Security-Policy": "default-src 'self'; img-src 'self' blob: data:; style-src 'self'; "
                                          "script-src 'self'; connect-src 'self'; frame-ancestors 'none'"}

    def refuse(message: str, status: int = 400):
        return PlainTextResponse(_one_line(message) + "\n", status_code=status, headers=headers)

    async def asset(request):
        text, media = assets[request.url.path]
        return Response(text.replace("__TOKEN__", token), media_type=media, headers=headers)

    async def on_gl(function, *args):
        return await asyncio.wrap_future(session.gl.submit(function, *args))

    async def on_gl_for(request, function, *args):
        """on_gl for an HTTP request, dropped from the GL thread's queue if its client leaves
        before it starts (a client's timeout, an aborted fetch): the GL thread is the server's
        only one, and 20 abandoned 2048² renders had held a /api/schema for 67 s. A render
        already running finishes, unread. None when the client has gone."""
        future = session.gl.submit(function, *args)
        waiting = asyncio.wrap_future(future)
        while not (await asyncio.wait([waiting], timeout=DISCONNECT_POLL_SECONDS))[0]:
            if await request.is_disconnected():
                future.cancel()
                return None
        return waiting.result()

    async def schema(request):
        def build():
            return {**pipeline_schema(session.base, session.views), "size": list(session.size),
                    "frames": session.frames, "edge_type_colours": [[n, list(c)] for n, c in EDGE_TYPE_COLOURS]}
        return JSONResponse(await on_gl(build), headers=headers)

    async def body_of(request) -> dict:
        length = request.headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > MAX_BODY):
            raise SettingError(f"the request body is over {MAX_BODY} bytes")
        data = bytearray()
        async for chunk in request.stream():  # (a chunked body has no length: counted as it comes)
            data += chunk
            if len(data) > MAX_BODY:
                raise SettingError(f"the request body is over {MAX_BODY} bytes")
        return parse_request(bytes(data))

    async def render(request):
        try:
            wanted = await body_of(request)
            result = await on_gl_for(request, render_request, session, wanted)
            if result is None:
                return refuse("the client left before its render started", 499)
        except (SettingError, UsageError, InputError) as exc:
            return refuse(str(exc))
        except Exception as exc:  # a GPU failure: this request fails, the server goes on
            log.warning("render failed: %s", exc)
            return refuse(f"render failed: {exc}", 500)
        return Response(result.png, media_type="image/png",
                        headers={**headers, "X-Render-Ms": f"{result.ms:.2f}"})

    async def save(request):
        try:
            wanted = await body_of(request)
            pipeline = apply_settings(session.base, wanted.get("settings", {}))
        except (SettingError, UsageError) as exc:
            return refuse(str(exc))
        changed = settings_of(pipeline, session.base)
        comment = f"Written by npr-post serve from {Path(session.base.source).name}" + (
            "; changed: " + ", ".join(f"{k}={json.dumps(v)}" for k, v in changed.items()) if changed else "")
        text = pipeline_toml(pipeline, comment)
        name = f"{pipeline.name}_tuned.toml"
        return Response(text, media_type="application/toml", headers={
            **headers, "Content-Disposition": f'attachment; filename="{name}"'})

    async def live(websocket):
        """One page's live updates: the latest request wins; preview first, the full image
        when no newer request came for REST_SECONDS."""
        await websocket.accept()
        state = {"latest": None}
        wake = asyncio.Event()

        async def receive():
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    raise WebSocketDisconnect(message.get("code", 1000))
                raw = message.get("text") or message.get("bytes") or b""
                size = len(raw.encode("utf-8", "surrogatepass")) if isinstance(raw, str) else len(raw)
                if size > MAX_BODY:  # (refused here, the socket open; past WS_MAX_SIZE the server closes it)
                    await websocket.send_text(json.dumps({"id": None, "error": f"the message is over {MAX_BODY} bytes"}))
                    continue
                state["latest"] = raw
                wake.set()

        async def answer():
            while True:
                await wake.wait()
                wake.clear()
                raw, state["latest"] = state["latest"], None
                request_id = None
                try:
                    wanted = parse_request(raw)
                    request_id = wanted.get("id")
                    preview = await on_gl(render_request, session, {**wanted, "stage": "preview"})
                    await send_image(websocket, request_id, "preview", preview)
                    with contextlib.suppress(asyncio.TimeoutError):
                        await asyncio.wait_for(wake.wait(), REST_SECONDS)
                    if wake.is_set():
                        continue  # a newer setting came: its preview first
                    full = await on_gl(render_request, session, {**wanted, "stage": "full"})
                    if wake.is_set():
                        continue
                    await send_image(websocket, request_id, "full", full)
                except (SettingError, UsageError, InputError) as exc:
                    await websocket.send_text(json.dumps({"id": request_id, "error": _one_line(str(exc))}))
                except WebSocketDisconnect:
                    raise
                except Exception as exc:
                    log.warning("render failed: %s", exc)
                    await websocket.send_text(json.dumps({"id": request_id, "error": f"render failed: {exc}"}))

        tasks = [asyncio.ensure_future(receive()), asyncio.ensure_future(answer())]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in tasks:
                task.cancel()
            for task in tasks:
                with contextlib.suppress(BaseException):
                    await task

    @contextlib.asynccontextmanager
    async def lifespan(app):
        if on_ready is not None:
            on_ready()
        yield

    routes = [Route(path, asset) for path in ASSETS] + [
        Route("/api/schema", schema), Route("/api/render", render, methods=["POST"]),
        Route("/api/pipeline.toml", save, methods=["POST"]), WebSocketRoute("/ws", live)]
    app = Starlette(routes=routes, lifespan=lifespan)

    async def not_found(request, exc):
        return refuse(f"{request.method} {request.url.path}: {getattr(exc, 'detail', 'not found')}",
                      getattr(exc, "status_code", 404))

    app.add_exception_handler(404, not_found)
    app.add_exception_handler(405, not_found)
    return Guard(app, token, hosts)


def parse_request(data) -> dict:
    """A request's JSON object: {settings, view, frame, id, stage}; SettingError if malformed."""
    try:
        wanted = json.loads(data) if data else {}
    except (ValueError, UnicodeDecodeError) as exc:
        raise SettingError(f"the request is not valid JSON: {exc}") from None
    except RecursionError:  # (json's decoder recurses once per level of nesting)
        raise SettingError("the request's JSON is nested too deeply") from None
    if not isinstance(wanted, dict):
        raise SettingError("the request must be a JSON object {settings, view, frame}")
    unknown = set(wanted) - {"settings", "view", "frame", "id", "stage"}
    if unknown:
        raise SettingError(f"unknown request keys: {', '.join(sorted(map(str, unknown)))} "
                           "(expected settings, view, frame, id, stage)")
    if wanted.get("stage", "full") not in ("full", "preview"):
        raise SettingError(f"stage must be 'full' or 'preview', got {wanted.get('stage')!r}")
    if not isinstance(wanted.get("view", "color"), str):
        raise SettingError("view must be a string")
    frame = wanted.get("frame")
    if frame is not None and (isinstance(frame, bool) or not isinstance(frame, int)):
        raise SettingError(f"frame must be a whole number, got {frame!r}")
    return wanted


def render_request(session: Session, wanted: dict) -> Rendered:
    """On the GL thread: a parsed request's image."""
    pipeline = apply_settings(session.base, wanted.get("settings", {}))
    frame = wanted.get("frame")
    if frame is None and session.frames:  # the frame shown, or the first when none could load
        frame = session.frames[0] if session.frame is None else session.frame
    return session.render(pipeline, wanted.get("view", "color"), frame, wanted.get("stage", "full"))


async def send_image(websocket, request_id, stage: str, result: Rendered) -> None:
    """One binary message: a 4-byte big-endian length, that many bytes of JSON header, the PNG."""
    header = json.dumps({"id": request_id, "stage": stage, "render_ms": round(result.ms, 2),
                         "width": result.width, "height": result.height}).encode()
    await websocket.send_bytes(struct.pack(">I", len(header)) + header + result.png)


MAX_MESSAGE = 500  # characters of a refusal: a request's 100 KB path or key is not echoed whole


def _one_line(message: str) -> str:
    """`message` as one line of at most MAX_MESSAGE characters that UTF-8 can carry (a lone
    surrogate from a request's JSON is written as its escape)."""
    text = " ".join(str(message).split())
    if len(text) > MAX_MESSAGE:
        text = text[:MAX_MESSAGE - 1] + "…"
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def open_socket(host: str, port: int) -> socket.socket:
    """A listening socket on host:port (0: a free port), or a one-line UsageError."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(64)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRNOTAVAIL:  # the address, not the port: no interface of this machine has it
            raise UsageError(f"--host {host} is not an address of this machine ({exc.strerror}); choose one of "
                             "its own, 127.0.0.1 for this machine only") from None
        what = "is in use" if exc.errno in (98, 48) else f"cannot be opened ({exc.strerror or exc})"
        raise UsageError(f"port {port} on {host} {what}: choose another --port, or --port 0 for a free one") from None
    return sock


def require_server_libraries() -> None:
    try:
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
        import websockets  # noqa: F401
    except ImportError as exc:
        raise UsageError(f"npr-post serve needs {exc.name}: pip install 'npr_post[serve]'") from None


def serve(session: Session, sock: socket.socket, stream=sys.stdout) -> int:
    """Serve `session` on `sock` (open_socket's) until Ctrl-C or SIGTERM, which end it cleanly;
    prints the URL with the token. Returns 0."""
    require_server_libraries()
    import uvicorn

    host, port = sock.getsockname()[:2]
    token = secrets.token_urlsafe(24)
    shown = f"[{host}]" if ":" in host else host
    # On a loopback address the page is reached by these names only; anything else in Host is a
    # rebinding attack. On another address (--host) the names it is reached by are not known.
    loopback = ipaddress.ip_address(host).is_loopback
    hosts = {f"{name}:{port}" for name in ("127.0.0.1", "localhost", "[::1]", shown)} if loopback else None
    url = f"http://{shown}:{port}/?token={token}"

    def ready():
        print(f"serving {url} (Ctrl-C to stop)", file=stream, flush=True)

    app = create_app(session, token, hosts, ready)
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="on", ws="websockets",
                            timeout_graceful_shutdown=2, ws_max_size=WS_MAX_SIZE)
    logging.getLogger("uvicorn.error").addFilter(_cut_short)  # (after Config, which sets uvicorn's logging up)
    server = _server_class()(config)
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()
    return 0


def _cut_short(record: logging.LogRecord) -> bool:
    """uvicorn's account of the requests a Ctrl-C or SIGTERM cut short (a traceback each, and
    their count): left out, since the stop is the user's and clean, and a traceback is for
    --debug only (SPEC §4). Everything else uvicorn says is kept."""
    if record.exc_info and isinstance(record.exc_info[1], asyncio.CancelledError):
        return False
    return "timeout graceful shutdown exceeded" not in record.getMessage()


def _server_class():
    import uvicorn

    class Server(uvicorn.Server):
        """uvicorn's server, except that a Ctrl-C or SIGTERM that stopped it gracefully is
        the end of the command (exit 0), not raised again once it has stopped."""

        @contextlib.contextmanager
        def capture_signals(self):
            with super().capture_signals():
                yield
                self._captured_signals.clear()

    return Server
