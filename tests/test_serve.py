"""`npr-post serve`: the page's schema and settings (no GPU), the guard in front of every
route (Starlette's TestClient and a stand-in session), and the real server in a child
process driven by Playwright on the system's Chromium: a slider changes the image, the
image is the PNG `stylize` writes with the saved pipeline, byte for byte in its pixels.

One server per module (spot at 256x192); the browser tests skip with a reason when
Playwright or /usr/bin/chromium is missing (.ci/run installs both)."""

from __future__ import annotations

import base64
import contextlib
import json
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_one_line_error, run_subprocess
from npr_post.nodes import REGISTRY, load_pipeline, parse_pipeline
from npr_post.tools.serve_schema import SettingError, apply_settings, pipeline_schema, settings_of, slider

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
SIZE = "256x192"
SCREENSHOT_COPY = Path("/tmp/serve_screenshot.png")

starlette = pytest.importorskip("starlette", reason="the serve extra is not installed: pip install '.[serve]'")
# Starlette's TestClient asks for httpx2 in its newest releases; httpx still works.
pytestmark = pytest.mark.filterwarnings("ignore:Using `httpx`")


# ---------------------------------------------------------------- schema and settings (plain Python)


def test_schema_has_a_control_for_every_declared_parameter():
    pipeline = load_pipeline("comic")
    schema = pipeline_schema(pipeline, ["color", "edges", "edge_type", "depth"])
    assert [n["name"] for n in schema["nodes"]] == pipeline.order
    for node in schema["nodes"]:
        declared = REGISTRY[node["type"]].params
        assert [p["name"] for p in node["params"]] == [p.name for p in declared]
        for entry, param in zip(node["params"], declared):
            assert entry["doc"] == param.doc and entry["kind"] == param.kind
            if param.kind in ("float", "int"):
                assert entry["min"] == param.low and entry["max"] == param.high
    toon = next(n for n in schema["nodes"] if n["name"] == "toon")
    levels = next(p for p in toon["params"] if p["name"] == "levels")
    assert levels["value"] == 4 and levels["type_default"] == 5  # the file's value, and the node's own


def test_sliders_are_log_scaled_where_the_range_spans_decades():
    edges = REGISTRY["sobel_edges"]
    assert slider(edges.param("depth_threshold"), 0.1)["log"]  # 0.1 of [0, 100]
    assert not slider(edges.param("normal_threshold"), 40.0)["log"]  # 40 of [0, 180]
    shininess = slider(REGISTRY["gooch"].param("shininess"), 32.0)
    assert shininess["log"] and shininess["floor"] == 1.0
    assert slider(REGISTRY["hatching"].param("noise_scale"), 4.0)["log"]
    assert not slider(REGISTRY["toon"].param("ambient"), 0.2)["log"]


def test_settings_are_checked_like_a_pipeline_file():
    base = load_pipeline("comic")
    tuned = apply_settings(base, {"toon.levels": 3.0, "composite.line_color": [0.2, 0.1, 0.0],
                                  "edges.merge_outline": False})
    assert tuned.nodes["toon"].params["levels"] == 3 and isinstance(tuned.nodes["toon"].params["levels"], int)
    assert base.nodes["toon"].params["levels"] == 4  # the base is not changed
    assert settings_of(tuned, base) == {"toon.levels": 3, "composite.line_color": [0.2, 0.1, 0.0],
                                        "edges.merge_outline": False}
    refused = {
        "[]": "must be an object",
        '{"toon": 3}': "'toon' is a node: name one of its parameters",  # no dot (it said 'no node')
        '{"tone": 3}': "no node 'tone'",
        '{"tone.levels": 3}': "did you mean 'toon'",
        '{"toon.levelz": 3}': "did you mean 'levels'",
        '{"toon.levels": 300}': "out of range",
        '{"toon.levels": 2.5}': "whole number",
        '{"toon.ambient": "high"}': "expected a number",
        '{"toon.ambient": NaN}': "out of range",
        '{"edges.line_width": Infinity}': "out of range",
        '{"composite.line_color": [2, 0, 0]}': "out of range",
        '{"toon.antialias": 1}': "true or false",
        '{"toon.ramp": [[0.5, 0, 0, 0], [0.2, 1, 1, 1]]}': "must rise",
    }
    for text, fragment in refused.items():
        with pytest.raises(SettingError, match=fragment):
            apply_settings(base, json.loads(text))


def test_saved_settings_round_trip_through_the_writer():
    from npr_post.graph.writer import pipeline_toml

    base = load_pipeline("comic")
    tuned = apply_settings(base, {"edges.depth_threshold": 0.05, "toon.ramp": [[0.0, 0.1, 0.1, 0.3], [1.0, 1, 1, 1]]})
    again = parse_pipeline(pipeline_toml(tuned, "from serve"))
    assert settings_of(again, base) == settings_of(tuned, base)


def test_data_views_are_drawn_for_the_eye():
    from npr_post.tools.serve import EDGE_TYPE_COLOURS, display_pixels

    kinds = np.zeros((1, 5, 4), np.float32)
    for channel in range(4):
        kinds[0, channel, channel] = 1.0  # one pixel per detector, the last none
    shown = display_pixels(kinds, "edge_type")
    assert [tuple(shown[0, k, :3]) for k in range(4)] == [c for _, c in EDGE_TYPE_COLOURS]
    assert tuple(shown[0, 4]) == (255, 255, 255, 255)
    depth = np.array([[1.0, 2.0, 3.0, 1e10]], np.float32)
    assert display_pixels(depth, "depth")[0, :, 0].tolist() == [255, 128, 0, 0]  # near is white
    normal = np.array([[[0.0, 0.0, 1.0], [-1.0, 1.0, 0.0]]], np.float32)
    assert display_pixels(normal, "normal")[0, :, :3].tolist() == [[128, 128, 255], [0, 255, 128]]
    assert display_pixels(np.array([[0.25, 2.0]], np.float32), "edges")[0, :, 0].tolist() == [64, 255]


# ---------------------------------------------------------------- the guard and the API (no GPU)


def test_the_gl_thread_runs_calls_in_order_and_can_be_left():
    """serve's GL thread: results and errors come back through the futures; a call cancelled
    while it waits never runs; nothing is queued after shutdown; shutdown(wait=False) returns
    while a call still runs (Ctrl-C during a start-up), and the thread is a daemon."""
    import threading

    from npr_post.tools.serve import _GLThread

    gl = _GLThread()
    ran, started, release = [], threading.Event(), threading.Event()
    assert gl.submit(lambda a, b: a + b, 2, 3).result(timeout=10) == 5
    with pytest.raises(ZeroDivisionError):
        gl.submit(lambda: 1 / 0).result(timeout=10)
    blocking = gl.submit(lambda: (started.set(), release.wait(10)))
    dropped = gl.submit(ran.append, "dropped")
    kept = gl.submit(ran.append, "kept")
    assert started.wait(10)
    assert dropped.cancel() and not blocking.cancel()  # (queued: cancellable; running: not)
    start = time.perf_counter()
    gl.shutdown(wait=False)
    assert time.perf_counter() - start < 1 and gl._thread.daemon and gl._thread.is_alive()
    with pytest.raises(RuntimeError, match="stopped"):
        gl.submit(ran.append, "late")
    release.set()
    kept.result(timeout=10)
    gl.shutdown()  # (a second shutdown waits for the thread, which has ended)
    assert ran == ["kept"] and not gl._thread.is_alive()


class StandIn:
    """Session's interface for create_app, without GL: renders a 1x1 PNG and records requests."""

    def __init__(self):
        from npr_post.tools.serve import _GLThread

        self.gl = _GLThread()  # the server's own: what the tests of a dropped render rely on
        self.base = load_pipeline("comic")
        self.views = ["color", "edges", "edge_type", "depth"]
        self.frames = []
        self.size = (4, 3)
        self.frame = None
        self.requests = []

    def render(self, pipeline, view, frame, stage):
        from npr_post.tools.serve import Rendered
        from npr_post.tools.serve_schema import view_pipeline

        view_pipeline(pipeline, view, ["depth"])
        self.requests.append((pipeline, view, stage))
        return Rendered(b"\x89PNG stand-in", 1, 1, 0.5)


@pytest.fixture
def client():
    from starlette.testclient import TestClient

    from npr_post.tools.serve import create_app

    stand_in = StandIn()
    app = create_app(stand_in, "secret", {"testserver"})
    with TestClient(app) as test_client:
        test_client.stand_in = stand_in
        yield test_client
    stand_in.gl.shutdown()


def test_every_route_needs_the_token(client):
    for path in ("/", "/app.js", "/style.css", "/api/schema"):
        assert client.get(path).status_code == 403, path
        assert client.get(path, params={"token": "wrong"}).status_code == 403, path
        assert client.get(path, params={"token": "secret"}).status_code == 200, path
    assert client.post("/api/render", json={}).status_code == 403
    assert client.post("/api/render", json={}, headers={"X-NPR-Token": "secret"}).status_code == 200
    page = client.get("/", params={"token": "secret"})
    assert 'src="app.js?token=secret"' in page.text and "__TOKEN__" not in page.text
    assert "frame-ancestors 'none'" in page.headers["content-security-policy"]


def test_cross_origin_and_foreign_hosts_are_refused(client):
    from starlette.websockets import WebSocketDisconnect

    ok = {"token": "secret"}
    evil = client.post("/api/render", params=ok, json={}, headers={"Origin": "http://evil.example"})
    assert evil.status_code == 403 and "cross-origin" in evil.text
    same = client.post("/api/render", params=ok, json={}, headers={"Origin": "http://testserver"})
    assert same.status_code == 200
    assert client.get("/api/schema", params=ok, headers={"Host": "rebound.example"}).status_code == 403
    assert client.get("/api/schema", params=ok, headers={"Sec-Fetch-Site": "cross-site"}).status_code == 403
    for headers, query in (({"Origin": "http://evil.example"}, "?token=secret"), ({}, ""), ({}, "?token=nope")):
        with pytest.raises(WebSocketDisconnect) as refused:
            with client.websocket_connect("/ws" + query, headers=headers):
                pass
        assert refused.value.code == 1008
    with client.websocket_connect("/ws?token=secret", headers={"Origin": "http://testserver"}) as ws:
        ws.send_text(json.dumps({"id": 1, "settings": {"toon.levels": 3}}))
        message = ws.receive_bytes()
        length = int.from_bytes(message[:4], "big")
        assert json.loads(message[4:4 + length]) == {"id": 1, "stage": "preview", "render_ms": 0.5, "width": 1,
                                                     "height": 1}
        assert message[4 + length:] == b"\x89PNG stand-in"
        ws.send_text("{broken")
        assert "not valid JSON" in json.loads(ws.receive_text())["error"]  # and the socket stays open
        ws.send_text(json.dumps({"id": 3, "settings": {"toon.levels": 99}}))
        assert json.loads(ws.receive_text()) == {"id": 3, "error": "'toon.levels': 99 is out of range [1, 64]"}


def test_with_host_any_name_may_reach_it_but_only_from_its_own_origin():
    from starlette.testclient import TestClient

    from npr_post.tools.serve import create_app

    stand_in = StandIn()
    with TestClient(create_app(stand_in, "secret", None), base_url="http://render-box:8765") as other:
        ok = {"token": "secret"}
        assert other.get("/api/schema", params=ok).status_code == 200
        assert other.post("/api/render", params=ok, json={}, headers={"Origin": "http://render-box:8765"}).status_code == 200
        assert other.post("/api/render", params=ok, json={}, headers={"Origin": "http://evil.example"}).status_code == 403
        assert other.get("/api/schema").status_code == 403
    stand_in.gl.shutdown()


def test_malformed_requests_get_a_4xx_line_and_the_server_goes_on(client):
    ok = {"token": "secret"}
    cases = {
        b"{not json": "not valid JSON",
        b"[1, 2]": "JSON object",
        b'{"settings": {"toon.levelz": 3}}': "did you mean 'levels'",
        b'{"settings": {"toon.levels": 0}}': "out of range",
        b'{"view": "nothing"}': "no view 'nothing'",
        b'{"frame": "one"}': "whole number",
        b'{"path": "/etc/passwd"}': "unknown request keys: path",
        b"\xff\xfe": "not valid JSON",
    }
    for body, fragment in cases.items():
        answer = client.post("/api/render", params=ok, content=body)
        assert answer.status_code == 400 and fragment in answer.text, (body, answer.text)
        assert answer.text.count("\n") == 1
        assert client.get("/api/schema", params=ok).status_code == 200  # still up
    too_big = client.post("/api/render", params=ok, content=b"{" + b" " * (2 << 20) + b"}")
    assert too_big.status_code == 400

    def chunked():  # no Content-Length: the limit is counted as the body comes, not after all of it
        for _ in range(3):
            yield b" " * (1 << 20)

    assert client.post("/api/render", params=ok, content=chunked()).status_code == 400
    long_path = client.get("/x" * 10_000, params=ok)
    assert long_path.status_code == 404 and len(long_path.text) <= 502  # the path is not echoed whole
    for route in ("/api/render", "/api/pipeline.toml"):  # (found by an adversarial run: a 500, and a traceback)
        nested = client.post(route, params=ok, content=b'{"settings": ' + b"[" * 100_000 + b"]" * 100_000 + b"}")
        assert nested.status_code == 400 and "nested too deeply" in nested.text, route
    assert client.get("/no/such/file", params=ok).status_code == 404
    assert client.get("/api/render", params=ok).status_code == 405
    saved = client.post("/api/pipeline.toml", params=ok, json={"settings": {"toon.levels": 3}})
    assert saved.status_code == 200 and "attachment" in saved.headers["content-disposition"]
    assert parse_pipeline(saved.text).nodes["toon"].params["levels"] == 3
    assert client.post("/api/pipeline.toml", params=ok, json={"settings": {"toon.x": 1}}).status_code == 400


def test_a_render_whose_client_left_is_dropped_from_the_gl_queue():
    """Found by an adversarial run: 20 clients that gave up on 2048² renders left them all
    queued on the one GL thread, and a /api/schema after them took 67 s. Here each render takes
    0.4 s and six clients leave after 0.15 s: the first render, already running, finishes; the
    others never start (measured at 2048²: a schema after 12 abandoned renders 27.6 → 0.5 s)."""
    import socket
    import threading

    import httpx
    import uvicorn

    from npr_post.tools.serve import create_app

    class Slow(StandIn):
        started = 0

        def render(self, *args):
            self.started += 1
            time.sleep(0.4)
            return super().render(*args)

    stand_in = Slow()
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    app = create_app(stand_in, "secret", {f"127.0.0.1:{port}"})
    server = uvicorn.Server(uvicorn.Config(app, log_level="critical", lifespan="off"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [listener]}, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 20
        while not server.started and time.monotonic() < deadline:
            time.sleep(0.02)

        def give_up(levels):
            with contextlib.suppress(httpx.TimeoutException):
                httpx.post(f"http://127.0.0.1:{port}/api/render", params={"token": "secret"},
                           json={"settings": {"toon.levels": levels}}, timeout=0.15)

        with ThreadPoolExecutor(6) as clients:
            list(clients.map(give_up, range(2, 8)))
        time.sleep(1.3)  # (long enough for three more renders to start, had they been left queued)
        assert 1 <= stand_in.started <= 2, stand_in.started
        schema = httpx.get(f"http://127.0.0.1:{port}/api/schema", params={"token": "secret"}, timeout=20)
        assert schema.status_code == 200
    finally:
        server.should_exit = True
        thread.join(timeout=20)
        stand_in.gl.shutdown()


def test_missing_server_libraries_are_one_line(monkeypatch, capfd):
    from npr_post.cli import main

    monkeypatch.setitem(sys.modules, "uvicorn", None)
    code = main(["serve", "spot", "-p", "comic"])
    assert_one_line_error(code, capfd.readouterr().err, 2, "pip install 'npr_post[serve]'")


def test_bad_input_and_a_port_in_use_are_one_line(tmp_path):
    missing = run_subprocess("serve", tmp_path / "none.obj", "-p", "comic", "--port", "0", timeout=60)
    assert_one_line_error(missing.returncode, missing.stderr, 3)
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        busy = run_subprocess("serve", "spot", "-p", "comic", "--port", port, timeout=60)
    assert_one_line_error(busy.returncode, busy.stderr, 2, f"port {port} on 127.0.0.1 is in use")
    # An address no interface has (TEST-NET-3, RFC 5737) is the address's fault, not the port's.
    foreign = run_subprocess("serve", "spot", "-p", "comic", "--host", "203.0.113.77", "--port", "0", timeout=60)
    assert_one_line_error(foreign.returncode, foreign.stderr, 2, "--host 203.0.113.77 is not an address of this machine")
    # --samples on saved buffers, one file or a sequence, as stylize refuses it (before any port).
    assert run_subprocess("render", "spot", "-o", tmp_path / "gb.####.exr", "--frames", "1-2", "--size", "32x24").returncode == 0
    for exr in ("gb.0001.exr", "gb.####.exr"):
        sampled = run_subprocess("serve", tmp_path / exr, "-p", "comic", "--samples", "2", "--port", "0", timeout=60)
        assert_one_line_error(sampled.returncode, sampled.stderr, 2, "--samples 2 needs a mesh input")


# ---------------------------------------------------------------- the real server, in a child process


class Server:
    """`npr-post serve ARGS` in a child process; `url` is the printed URL with the token."""

    def __init__(self, *args, cwd=None):
        self.process = subprocess.Popen([sys.executable, "-m", "npr_post", "serve", *map(str, args), "--port", "0"],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd)
        line = self.process.stdout.readline()
        if not line.startswith("serving "):
            self.process.kill()
            raise AssertionError(f"serve did not start: {line}{self.process.stderr.read()}")
        self.url = line.split()[1]
        self.base = self.url.split("/?")[0]
        self.token = self.url.split("token=")[1]

    def stop(self, sig=signal.SIGINT) -> tuple[int, str]:
        self.process.send_signal(sig)
        try:
            code = self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            raise
        return code, self.process.stderr.read()


@pytest.fixture(scope="module")
def server():
    started = Server("spot", "-p", "comic", "--size", SIZE)
    yield started
    if started.process.poll() is None:
        started.stop()


def test_the_real_server_refuses_and_survives(server):
    import httpx

    with httpx.Client(base_url=server.base, timeout=30) as http:
        assert http.get("/api/schema").status_code == 403
        assert http.post("/api/render", json={}).status_code == 403
        ok = {"token": server.token}
        assert http.post("/api/render", params=ok, json={}, headers={"Origin": "http://evil.example"}).status_code == 403
        bad = http.post("/api/render", params=ok, content=b"{oops")
        assert bad.status_code == 400 and "not valid JSON" in bad.text
        image = http.post("/api/render", params=ok, json={"settings": {"toon.levels": 2}, "view": "edge_type"})
        assert image.status_code == 200 and image.content.startswith(b"\x89PNG")
        assert float(image.headers["x-render-ms"]) > 0
    import socket

    host, port = server.base.split("//")[1].split(":")
    for garbage in (b"GARBAGE\r\n\r\n", b"GET /" + b"x" * 100_000 + b" HTTP/1.1\r\n\r\n", b"\x16\x03\x01\x02\x00"):
        with socket.create_connection((host, int(port)), timeout=20) as raw:  # not even HTTP
            raw.sendall(garbage)
            answer = raw.recv(200)
        assert answer == b"" or answer.startswith(b"HTTP/1.1 4"), answer
    # A chunked body (no Content-Length) over the limit is refused once the limit is read, not
    # after all of it: found by an adversarial run, 1.5 GB in 1 MiB chunks grew the server to 3 GB.
    with socket.create_connection((host, int(port)), timeout=20) as raw:
        raw.sendall(f"POST /api/render?token={server.token} HTTP/1.1\r\nHost: {host}:{port}\r\n"
                    "Transfer-Encoding: chunked\r\nContent-Type: application/json\r\n\r\n".encode())
        raw.setblocking(False)
        sent, answer = 0, b""
        chunk = b"%x\r\n" % (1 << 20) + b" " * (1 << 20) + b"\r\n"
        while sent < 64 and not answer:
            try:
                raw.sendall(chunk)
                sent += 1
            except (BlockingIOError, BrokenPipeError, ConnectionResetError):
                pass
            with contextlib.suppress(BlockingIOError):
                answer = raw.recv(200)
            time.sleep(0.01)
        assert answer.startswith(b"HTTP/1.1 400") and sent < 16, (sent, answer)
    with httpx.Client(base_url=server.base, timeout=30) as http:
        assert http.get("/api/schema", params={"token": server.token}).status_code == 200  # still up
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    ws_url = server.base.replace("http://", "ws://") + f"/ws?token={server.token}"
    with pytest.raises(InvalidStatus) as refused:
        connect(ws_url, origin="http://evil.example", open_timeout=20)
    assert refused.value.response.status_code == 403
    with pytest.raises(InvalidStatus) as refused:
        connect(ws_url.split("?")[0], open_timeout=20)
    assert refused.value.response.status_code == 403
    with connect(ws_url, open_timeout=20, max_size=None) as live:  # over the limit: an error, the socket open
        live.send(json.dumps({"id": 1, "settings": {}, "pad": " " * (2 << 20)}))
        assert "over 1048576 bytes" in json.loads(live.recv(timeout=30))["error"]
        live.send(json.dumps({"id": 2, "settings": {"toon.levels": 2}, "stage": "preview"}))
        assert live.recv(timeout=60) is not None  # (it answers: the socket is still open)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_with_a_request_in_flight_stops_cleanly_without_a_traceback(sig):
    """Found by an adversarial run: a request whose body was still arriving when SIGTERM or
    Ctrl-C came left uvicorn's CancelledError traceback and 'timeout graceful shutdown
    exceeded' on stderr. The stop is clean: exit 0, nothing on stderr."""
    import socket

    started = Server("spot", "-p", "toon", "--size", SIZE)
    host, port = started.base.split("//")[1].split(":")
    with socket.create_connection((host, int(port)), timeout=20) as raw:
        raw.sendall(f"POST /api/render?token={started.token} HTTP/1.1\r\nHost: {host}:{port}\r\n"
                    "Content-Length: 1000\r\nContent-Type: application/json\r\n\r\n{".encode())
        time.sleep(0.5)  # (the request is in the app, waiting for the rest of its body)
        code, err = started.stop(sig)
    assert code == 0 and err.strip() == "", err


def test_ctrl_c_during_a_long_start_up_ends_the_process_at_once():
    """A 4096² start-up draws an 8192² supersampled G-buffer (about 10 s on llvmpipe), a draw
    that cannot be stopped. The GL thread is left to it: exit 130 within seconds, stderr ending
    with the one error line (--debug, which shows when the draw begins, prints a traceback before it)."""
    import select

    child = subprocess.Popen([sys.executable, "-m", "npr_post", "serve", "spot", "-p", "comic", "--size", "4096x4096",
                              "--port", "0", "--debug", "--max-memory", "12G"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert select.select([child.stderr], [], [], 60)[0], "no output from serve in 60 s"
        assert "OpenGL" in child.stderr.readline()  # the context is made, the draw begins
        time.sleep(0.5)
        child.send_signal(signal.SIGINT)
        start = time.perf_counter()
        out, err = child.communicate(timeout=60)
        waited = time.perf_counter() - start
    finally:
        child.kill()
    if out.startswith("serving "):
        pytest.skip("the start-up finished before the signal came (a fast GPU)")
    assert child.returncode == 130 and err.strip().splitlines()[-1] == "npr-post: error: interrupted", err
    assert waited < 3, f"{waited:.1f} s after Ctrl-C"


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.exists():
        pytest.skip(f"no browser: {CHROMIUM} is missing (Debian: apt-get install chromium; .ci/run does)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install '.[test]')")
    with sync_api.sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield launched
        launched.close()


def shown_png(page) -> bytes:
    """The bytes of the PNG the page shows."""
    text = page.evaluate("""async () => {
        const blob = window.__npr.shownPng;
        return await new Promise((done) => { const r = new FileReader(); r.onload = () => done(r.result);
                                             r.readAsDataURL(blob); });
    }""")
    return base64.b64decode(text.split(",", 1)[1])


def wait_for_full(page, timeout=30000) -> None:
    page.wait_for_function("() => window.__npr.fullShown > 0 && window.__npr.fullShown === window.__npr.lastRequest",
                           timeout=timeout)


def decoded(png: bytes) -> np.ndarray:
    import cv2

    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)


def test_a_slider_changes_the_image_and_it_matches_stylize(server, browser, tmp_path):
    page = browser.new_page(viewport={"width": 1000, "height": 640}, accept_downloads=True)
    errors = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    # The console too: a request the page makes without its token (a favicon, say) logs a 403.
    page.on("console", lambda message: errors.append(message.text) if message.type == "error" else None)
    page.goto(server.url)
    wait_for_full(page)
    first = shown_png(page)
    slider = page.locator('[data-key="edges.line_width"] input[type=range]')
    slider.focus()
    for _ in range(40):  # a drag: many input events, of which only the latest must render
        page.keyboard.press("ArrowRight")
    page.locator('[data-key="toon.levels"] input[type=number]').fill("2")
    page.locator('[data-key="toon.levels"] input[type=number]').dispatch_event("change")
    wait_for_full(page)
    moved = shown_png(page)
    assert decoded(moved).shape == (192, 256, 4)
    assert not np.array_equal(decoded(moved), decoded(first)), "the image did not change"
    state = page.evaluate("() => ({settings: location.hash, npr: window.__npr})")
    assert "toon.levels" in state["settings"] and "edges.line_width" in state["settings"]
    assert state["npr"]["latencies"] and not state["npr"]["errors"]
    with page.expect_download() as download:
        page.click("#save")
    saved = tmp_path / "saved.toml"
    download.value.save_as(saved)
    assert load_pipeline(str(saved)).nodes["toon"].params["levels"] == 2
    out = tmp_path / "stylized.png"
    result = run_subprocess("stylize", "spot", "-p", saved, "--size", SIZE, "-o", out, timeout=120)
    assert result.returncode == 0, result.stderr
    assert np.array_equal(decoded(out.read_bytes()), decoded(moved)), "the page's image is not stylize's"

    page.click("#split")  # before/after with the pipeline as loaded, and the edge-type view
    page.select_option("#view", "edge_type")
    page.wait_for_function("() => window.__npr.beforeShown === 'edge_type@null'", timeout=30000)
    wait_for_full(page)
    assert not page.locator("#legend").is_hidden()
    shot = tmp_path / "serve.png"
    page.screenshot(path=str(shot))
    shutil.copyfile(shot, SCREENSHOT_COPY)
    assert not errors, errors
    # A setting in the URL is the look: a fresh page opened on it shows the same image.
    shared = page.url
    other = browser.new_page()
    other.goto(shared)
    wait_for_full(other)
    assert other.locator("#view").input_value() == "edge_type"
    assert other.locator('[data-key="toon.levels"] input[type=number]').input_value() == "2"
    other.close()
    page.close()


def test_a_tune_folder_gives_a_table_to_jump_through(server, browser, tmp_path):
    folder = tmp_path / "tuned"
    tuned = run_subprocess("tune", "spot", "-p", "comic", "--size", SIZE, "-o", folder,
                           "--sweep", "edges.depth_threshold=0.02,0.5", "--sweep", "edges.line_width=1,3", timeout=120)
    assert tuned.returncode == 0, tuned.stderr
    rows = json.loads((folder / "results.json").read_text())["settings"]
    page = browser.new_page()
    page.goto(server.url)
    wait_for_full(page)
    page.set_input_files("#tune-folder", str(folder))  # the folder, as a person picks it
    rows_shown = "n => document.querySelectorAll('#tune-table tr').length === n"
    page.wait_for_function(rows_shown, arg=1 + len(rows), timeout=10000)  # the page reads the file async
    table = page.locator("#tune-table tr")
    before = shown_png(page)
    table.nth(1 + 3).click()  # the fourth setting: depth_threshold 0.5, line_width 3
    wait_for_full(page)
    assert page.locator('[data-key="edges.depth_threshold"] input[type=number]').input_value() == "0.5"
    assert page.locator('[data-key="edges.line_width"] input[type=number]').input_value() == "3"
    assert "depth_threshold" in page.url and not np.array_equal(decoded(shown_png(page)), decoded(before))
    page.evaluate("() => { document.getElementById('tune-table').textContent = ''; }")
    page.set_input_files("#tune-file", str(folder / "results.json"))  # or its results.json alone
    page.wait_for_function(rows_shown, arg=1 + len(rows), timeout=10000)
    assert not page.evaluate("() => window.__npr.errors")
    page.close()


def test_a_sequence_has_a_frame_slider_and_ctrl_c_ends_cleanly(tmp_path, browser):
    rendered = run_subprocess("render", "spot", "-o", tmp_path / "gb.####.exr", "--frames", "1-2",
                              "--azimuth", "0:180", "--size", "96x64", timeout=120)
    assert rendered.returncode == 0, rendered.stderr
    (tmp_path / "gb.0003.exr").write_bytes(b"v/1\x01 not really an EXR")  # a damaged frame on disk
    started = Server(tmp_path / "gb.####.exr", "-p", "toon")
    try:
        import httpx

        with httpx.Client(base_url=started.base, params={"token": started.token}, timeout=30) as http:
            assert http.get("/api/schema").json()["frames"] == [1, 2, 3]
            damaged = http.post("/api/render", json={"frame": 3})
            assert damaged.status_code == 400 and damaged.text.count("\n") == 1, damaged.text
            assert http.post("/api/render", json={"frame": 1}).status_code == 200  # the next request is served
            assert http.post("/api/render", json={"frame": 3}).status_code == 400  # tried again, refused again
            assert http.post("/api/render", json={}).status_code == 200
        page = browser.new_page()
        page.goto(started.url)
        wait_for_full(page)
        first = shown_png(page)
        assert not page.locator("#frame-row").is_hidden()
        page.locator("#frame").fill("1")
        wait_for_full(page)
        assert "frame=2" in page.url and not page.evaluate("() => window.__npr.errors")
        assert not np.array_equal(decoded(shown_png(page)), decoded(first))
        page.close()
    finally:
        code, err = started.stop(signal.SIGINT)
    assert code == 0, err
    assert "Traceback" not in err


def test_pickers_checkboxes_the_ramp_editor_views_and_zoom(server, browser):
    page = browser.new_page(viewport={"width": 1000, "height": 640})
    errors = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    # The console too: a request the page makes without its token (a favicon, say) logs a 403.
    page.on("console", lambda message: errors.append(message.text) if message.type == "error" else None)
    page.goto(server.url)
    wait_for_full(page)
    first = shown_png(page)
    page.locator('[data-key="composite.line_color"] input[type=color]').fill("#ff0000")
    page.locator('[data-key="edges.merge_outline"] input[type=checkbox]').uncheck()
    page.locator('[data-key="toon.ramp"] button', has_text="+ stop").click()
    page.locator('[data-key="toon.ramp"] button', has_text="+ stop").click()
    wait_for_full(page)
    settings = json.loads(page.evaluate("() => new URLSearchParams(location.hash.slice(1)).get('settings')"))
    assert settings["composite.line_color"] == [1.0, 0.0, 0.0]  # sRGB #ff0000 is linear 1, 0, 0
    assert settings["edges.merge_outline"] is False
    assert len(settings["toon.ramp"]) == 2
    assert not np.array_equal(decoded(shown_png(page)), decoded(first))
    page.locator('[data-key="toon.ramp"] button.reset').click()  # reset: the ramp is off again
    wait_for_full(page)
    assert "toon.ramp" not in page.url.replace("%22", '"').split("settings=")[-1]
    for view in ("depth", "normal", "edges"):
        page.select_option("#view", view)
        wait_for_full(page)
        assert decoded(shown_png(page)).shape == (192, 256, 4), view
    page.click("#one")
    at_one = page.locator("#stage").get_attribute("style")
    assert "scale(1)" in at_one
    page.mouse.move(700, 300)
    page.mouse.down()
    page.mouse.move(650, 250)
    page.mouse.up()
    panned = page.locator("#stage").get_attribute("style")
    assert panned != at_one and "scale(1)" in panned
    assert not errors and not page.evaluate("() => window.__npr.errors"), errors
    page.close()
