"""Sequence runs (SPEC §4): one process for many frames, the batch record, resuming after a
kill, per-frame failures, local workers. Expected bytes come from single-frame runs of the
same command, which the sequence machinery does not touch."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import assert_one_line_error, run_subprocess
from npr_post.cli import main

FRAMES = 12
SIZE = "160x120"


@pytest.fixture(scope="module")
def exr_sequence(tmp_path_factory) -> Path:
    """A 12-frame G-buffer turntable of spot, gb.0001.exr … gb.0012.exr."""
    folder = tmp_path_factory.mktemp("gbuffers")
    code = main(["render", "spot", "-o", str(folder / "gb.####.exr"), "--frames", f"1-{FRAMES}",
                 "--azimuth", "0:360", "--elevation", "10:40", "--size", SIZE])
    assert code == 0
    return folder


@pytest.fixture(scope="module")
def single_frame_outputs(exr_sequence, tmp_path_factory) -> Path:
    """comic on each frame by itself: the reference a sequence run must match byte for byte."""
    folder = tmp_path_factory.mktemp("single")
    for frame in range(1, FRAMES + 1):
        assert main(["stylize", str(exr_sequence / f"gb.{frame:04d}.exr"), "-p", "comic",
                     "-o", str(folder / f"c.{frame:04d}.png")]) == 0
    return folder


def _record(folder: Path) -> dict:
    return json.loads((folder / "npr_post_batch.json").read_text())["frames"]


def _leftovers(*folders: Path) -> list[str]:
    return [p.name for folder in folders for p in folder.iterdir() if p.name.startswith(".npr-")]


def _assert_same_frames(folder: Path, reference: Path, frames, label=""):
    """Every frame c.NNNN.png in `folder` has the bytes of the one in `reference`."""
    for frame in frames:
        name = f"c.{frame:04d}.png"
        assert (folder / name).read_bytes() == (reference / name).read_bytes(), (label, name)


def _assert_completes(child, out: Path, reference: Path, frames: int) -> None:
    """The child run ends with exit 0, every frame done, identical and no temporary left."""
    stdout, stderr = child.communicate(timeout=180)
    assert child.returncode == 0, stderr
    assert json.loads(stdout)["done"] == list(range(1, frames + 1))
    _assert_same_frames(out, reference, range(1, frames + 1))
    assert not _leftovers(out)


def test_turntable_frames_are_distinct_views(exr_sequence):
    from npr_post.io.gbuffer_file import read_camera

    poses = [read_camera(exr_sequence / f"gb.{frame:04d}.exr")[0] for frame in (1, 2, FRAMES)]
    assert not (poses[0] == poses[1]).all() and not (poses[1] == poses[2]).all()
    record = _record(exr_sequence)
    assert sorted(entry["frame"] for entry in record.values()) == list(range(1, FRAMES + 1))


def test_sequence_gives_the_bytes_of_single_frame_runs(cli, exr_sequence, single_frame_outputs, tmp_path):
    code, out, err = cli("stylize", exr_sequence / "gb.####.exr", "-p", "comic", "-o", tmp_path / "c.%04d.png")
    assert code == 0, err
    assert f"{FRAMES} frames: {FRAMES} written" in out
    _assert_same_frames(tmp_path, single_frame_outputs, range(1, FRAMES + 1), "")
    record = _record(tmp_path)
    assert len(record) == FRAMES and all(entry["status"] == "done" for entry in record.values())
    entry = record[str(tmp_path / "c.0003.png")]
    assert entry["input"] == str(exr_sequence / "gb.0003.exr")
    assert entry["pipeline_hash"].startswith("sha256:") and entry["input_state"]["sha256"].startswith("sha256:")
    assert not _leftovers(tmp_path)


@pytest.fixture
def rerun(cli, exr_sequence, tmp_path):
    """(run, inputs, out): run(*extra) stylises a 4-frame copy of the sequence (in `inputs`)
    through comic into `out` and returns the --json summary, asserting exit 0 (its stderr
    in run.err)."""
    inputs, out = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    out.mkdir()
    for frame in (1, 2, 3, 4):
        (inputs / f"gb.{frame:04d}.exr").write_bytes((exr_sequence / f"gb.{frame:04d}.exr").read_bytes())

    def run(*extra):
        code, stdout, err = cli("stylize", inputs / "gb.####.exr", "-p", "comic", "-o", out / "c.####.png",
                                "--json", *extra)
        assert code == 0, err
        run.err = err
        return json.loads(stdout)

    assert run()["done"] == [1, 2, 3, 4]
    return run, inputs, out


def test_rerun_skips_what_is_done_and_redoes_what_changed(exr_sequence, rerun):
    run, inputs, out = rerun  # (its first run did every frame)
    finished = {key: entry["finished"] for key, entry in _record(out).items()}
    summary = run()
    assert summary["done"] == [] and summary["skipped"] == [1, 2, 3, 4]
    assert {key: entry["finished"] for key, entry in _record(out).items()} == finished

    # A changed input frame, a changed or deleted output: only those frames again.
    (inputs / "gb.0002.exr").write_bytes((exr_sequence / "gb.0009.exr").read_bytes())
    (out / "c.0004.png").unlink()
    assert run()["done"] == [2, 4]
    # A changed parameter or camera option: every frame; --force: every frame.
    assert run("--set", "edges.line_width=3")["done"] == [1, 2, 3, 4]
    assert run("--set", "edges.line_width=3")["done"] == []
    assert run("--set", "edges.line_width=3", "--force")["done"] == [1, 2, 3, 4]
    # Only the frames asked for.
    assert run("--frames", "2-4x2", "--force")["done"] == [2, 4]


def test_a_changed_file_is_seen_whatever_its_size_and_mtime_keep(exr_sequence, rerun):
    """A file's recorded state is trusted without hashing only while its size and mtime both
    match: an input changed in place at the same size (a re-render of an uncompressed EXR; here
    one character of its version attribute), one copied in with the recorded mtime kept (cp -p,
    rsync -t), an output overwritten rather than deleted: each frame is redone, and only it."""
    import npr_post

    run, inputs, out = rerun
    version = npr_post.__version__.encode()
    data = (inputs / "gb.0002.exr").read_bytes()
    assert data.count(version) == 1
    same_size = data.replace(version, version[:-1] + (b"0" if version[-1:] != b"0" else b"1"))
    (inputs / "gb.0002.exr").write_bytes(same_size)
    assert run()["done"] == [2]

    recorded = os.stat(inputs / "gb.0003.exr").st_mtime_ns
    (inputs / "gb.0003.exr").write_bytes((exr_sequence / "gb.0009.exr").read_bytes())
    os.utime(inputs / "gb.0003.exr", ns=(recorded, recorded))
    assert run()["done"] == [3]

    before = (out / "c.0004.png").read_bytes()
    (out / "c.0004.png").write_bytes(b"junk")
    assert run()["done"] == [4]
    assert (out / "c.0004.png").read_bytes() == before
    assert run()["done"] == []


def test_a_new_version_or_another_camera_or_exr_option_redoes_every_frame(rerun):
    """What a frame depends on besides its input and the pipeline (options_hash, the version)."""
    run, _, out = rerun
    record = json.loads((out / "npr_post_batch.json").read_text())
    for entry in record["frames"].values():
        entry["version"] = "0.0.0"
    (out / "npr_post_batch.json").write_text(json.dumps(record))
    assert run()["done"] == [1, 2, 3, 4]
    assert run("--light", "1,0,0")["done"] == [1, 2, 3, 4]
    assert run("--light", "1,0,0")["done"] == []
    assert run("--light", "1,0,0", "--normal-space", "camera")["done"] == [1, 2, 3, 4]


@pytest.mark.parametrize("damage", ["truncated", "another format", "an entry edited by hand"])
def test_a_damaged_record_is_a_warning_and_its_frames_are_redone(rerun, damage):
    """A record cut short, of another format, or with an entry of the wrong shape is not a
    reason to stop: a warning, the frames it cannot vouch for redone, a valid record after."""
    run, _, out = rerun
    path = out / "npr_post_batch.json"
    record = json.loads(path.read_text())
    if damage == "truncated":
        path.write_text(path.read_text()[:40])
    elif damage == "another format":
        path.write_text(json.dumps(dict(record, format=99)))
    else:
        entry = record["frames"][str(out / "c.0003.png")]
        entry["input_state"] = 5  # (its outputs still match: the state is read, and is no mapping)
        path.write_text(json.dumps(record))
    summary, err = run(), run.err
    assert summary["done"] == ([3] if damage == "an entry edited by hand" else [1, 2, 3, 4])
    assert ("ignoring the batch record" in err) == (damage != "an entry edited by hand")
    assert "Traceback" not in err
    assert sorted(_record(out)) == sorted(str(out / f"c.{frame:04d}.png") for frame in (1, 2, 3, 4))


def test_one_damaged_frame_fails_alone(cli, exr_sequence, tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for frame in range(1, 6):
        data = (exr_sequence / f"gb.{frame:04d}.exr").read_bytes()
        (inputs / f"gb.{frame:04d}.exr").write_bytes(data[:len(data) // 3] if frame == 3 else data)
    out = tmp_path / "out"
    out.mkdir()
    code, stdout, err = cli("stylize", inputs / "gb.####.exr", "-p", "comic", "-o", out / "c.####.png",
                            "--frames", "1-6")
    assert code == 1
    lines = err.strip().splitlines()
    assert any(line.startswith("npr-post: frame 3 failed:") for line in lines), err
    assert any(line.startswith("npr-post: frame 6 failed:") and "does not exist" in line for line in lines), err
    assert lines[-1].startswith("npr-post: error: 2 of 6 frames failed: 3, 6"), err
    assert "Traceback" not in err
    assert sorted(p.name for p in out.glob("c.*.png")) == ["c.0001.png", "c.0002.png", "c.0004.png", "c.0005.png"]
    record = _record(out)
    assert record[str(out / "c.0003.png")]["status"] == "failed"
    assert "damaged" in record[str(out / "c.0003.png")]["error"]
    assert not _leftovers(out)
    # Mended, a rerun redoes only the failed frames.
    (inputs / "gb.0003.exr").write_bytes((exr_sequence / "gb.0003.exr").read_bytes())
    code, stdout, err = cli("stylize", inputs / "gb.####.exr", "-p", "comic", "-o", out / "c.####.png", "--json")
    assert code == 0, err
    assert json.loads(stdout)["done"] == [3]


def test_every_frame_is_reported_while_the_next_one_decodes(tmp_path):
    """A frame's line is written while the reader thread decodes the next frame, whose
    decoder has the process's stderr redirected to catch OpenEXR's warnings: each line must
    still reach stderr. At 640x360 the decode spans a good share of each frame, so with
    nothing keeping the two apart a few lines a run went missing. A child process: its stderr
    is a pipe, as on a farm (in this process, pytest's capture hid the loss)."""
    inputs, out = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    assert main(["render", "spot", "-o", str(inputs / "gb.####.exr"), "--frames", "1-12",
                 "--azimuth", "0:90", "--size", "640x360"]) == 0
    damaged = (3, 6, 9)
    for frame in damaged:
        path = inputs / f"gb.{frame:04d}.exr"
        path.write_bytes(path.read_bytes()[:20000])
    out.mkdir()
    result = run_subprocess("stylize", inputs / "gb.####.exr", "-p", "comic", "-o", out / "c.####.png")
    code, err = result.returncode, result.stderr
    assert code == 1
    for frame in range(1, 13):
        said = [line for line in err.splitlines() if line.startswith(f"npr-post: frame {frame} ")]
        kind = "failed:" if frame in damaged else "done in"
        assert len(said) == 1 and kind in said[0], (frame, err)


@pytest.mark.parametrize("args, fragment", [
    (["-o", "{out}/c.png"], "frame pattern"),                                   # one file for many frames
    (["-o", "{out}/c.####.png", "--frames", "1-3x"], "--frames"),
    (["-o", "{out}/c.####.png", "--set", "edges.nope=1"], "nope"),              # a pipeline error
    (["-o", "{out}/c.####.png", "--azimuth", "0:360"], "mesh INPUT"),          # a range on G-buffers
    (["-o", "{out}/c.####.png", "--workers", "1", "--scheduler", "tcp://127.0.0.1:1"], "give one"),
    (["-o", "{out}/missing/c.####.png"], "does not exist"),
    (["-o", "{in}/gb.####.exr"], "over"),                                       # outputs over the inputs
])
def test_usage_errors_stop_before_any_frame(cli, exr_sequence, tmp_path, args, fragment):
    args = [a.format(out=tmp_path, **{"in": exr_sequence}) for a in args]
    before = sorted(p.name for p in exr_sequence.iterdir())
    code, out, err = cli("stylize", exr_sequence / "gb.####.exr", "-p", "comic", *args)
    assert_one_line_error(code, err, 2, fragment)
    assert list(tmp_path.iterdir()) == []
    assert sorted(p.name for p in exr_sequence.iterdir()) == before


@pytest.mark.parametrize("layout", ["dot-dot", "links"])
def test_frames_whose_outputs_resolve_to_one_file_are_a_usage_error(cli, exr_sequence, tmp_path, layout):
    """Found by trying: `c/####/../x.png` (with the frame folders there) and frame folders that
    are links to one folder each name one file for every frame; both ran, every frame writing
    over the last (exit 0, one record entry). They are refused before any frame, as two equal
    paths are, and nothing is written."""
    shared = tmp_path / "shared"
    shared.mkdir()
    for frame in range(1, FRAMES + 1):
        folder = tmp_path / f"{frame:04d}"
        if layout == "links":
            folder.symlink_to(shared, target_is_directory=True)
        else:
            folder.mkdir()
    output = tmp_path / "####" / ("../x.png" if layout == "dot-dot" else "x.png")
    code, out, err = cli("stylize", exr_sequence / "gb.####.exr", "-p", "toon", "-o", output)
    assert_one_line_error(code, err, 2, "would both write")
    assert not any(p.is_file() for p in tmp_path.rglob("*"))


@pytest.mark.parametrize("args, fragment", [
    (["stylize", "spot", "-p", "comic", "-o", "{out}/c.png", "--azimuth", "0:90"], "needs a sequence"),
    (["stylize", "spot", "-p", "comic", "-o", "{out}/c.####.png"], "--frames"),
    (["stylize", "spot", "-p", "comic", "-o", "{out}/c.png", "--workers", "2"], "--workers only applies to a sequence"),
    (["stylize", "spot", "-p", "comic", "-o", "{out}/c.png", "--force", "--workers", "2"],
     "--force and --workers only apply to a sequence"),
    (["render", "spot", "-o", "{out}/g.####.exr", "--frames", "1-2", "--light", "1,0,0:-1,0,0"], "zero length"),
    (["render", "spot", "-o", "{out}/g.####.exr", "--frames", "1-2", "--azimuth", "0:nan"], "finite"),
    (["stylize", "spot", "-p", "comic", "-o", "{out}/c.####.png", "--frames", "1-3", "--elevation", "1:2:3"],
     "A:B"),
])
def test_mesh_sequence_usage_errors(cli, tmp_path, args, fragment):
    code, out, err = cli(*[a.format(out=tmp_path) for a in args])
    assert_one_line_error(code, err, 2, fragment)
    assert list(tmp_path.iterdir()) == []


def test_local_workers_give_the_same_bytes(cli, exr_sequence, single_frame_outputs, tmp_path):
    code, out, err = cli("stylize", exr_sequence / "gb.####.exr", "-p", "comic", "-o", tmp_path / "c.####.png",
                         "--workers", "2", "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["done"] == list(range(1, FRAMES + 1))
    _assert_same_frames(tmp_path, single_frame_outputs, range(1, FRAMES + 1), "")
    workers = {entry["worker"] for entry in _record(tmp_path).values()}
    assert len(workers) == 2 and f":{os.getpid()}" not in " ".join(workers)


def test_an_autocropped_sequence_gives_the_same_bytes(cli, exr_sequence, single_frame_outputs, tmp_path):
    """`render --autocrop` stores only the box around the model; stylised, its frames are the
    full frames' byte for byte. The option is part of a frame's record: rendering again
    without it redoes every frame."""
    args = ["render", "spot", "-o", tmp_path / "gb.####.exr", "--frames", f"1-{FRAMES}", "--azimuth", "0:360",
            "--elevation", "10:40", "--size", SIZE]
    code, _, err = cli(*args, "--autocrop")
    assert code == 0, err
    assert (tmp_path / "gb.0001.exr").stat().st_size < (exr_sequence / "gb.0001.exr").stat().st_size
    code, out, err = cli("stylize", tmp_path / "gb.####.exr", "-p", "comic", "-o", tmp_path / "c.####.png", "--json")
    assert code == 0, err
    _assert_same_frames(tmp_path, single_frame_outputs, range(1, FRAMES + 1))
    code, out, err = cli(*args, "--json")
    assert code == 0, err
    assert json.loads(out)["done"] == list(range(1, FRAMES + 1))
    for frame in (1, FRAMES):
        name = f"gb.{frame:04d}.exr"
        assert (tmp_path / name).read_bytes() == (exr_sequence / name).read_bytes(), name


@pytest.mark.parametrize("prepared", [True, False])
def test_the_first_frames_textures_are_allocated_while_it_decodes(exr_sequence, tmp_path, monkeypatch, prepared):
    """While the first frame decodes, the worker makes the context and, given the header the
    reader has just checked, allocates the textures a frame takes (FrameWorker._prepare), as a
    single frame's run does: the first upload allocates nothing. Without the header's size, it does."""
    from npr_post.graph.writer import pipeline_toml
    from npr_post.gpu.device import GpuDevice
    from npr_post.gpu.stylizer import Stylizer
    from npr_post.nodes import load_pipeline
    from npr_post.tools.frame_worker import BatchSpec, FrameJob, FrameWorker
    from npr_post.tools.inputs import CameraOptions

    if not prepared:
        import npr_post.tools.frame_worker as frame_worker

        monkeypatch.setattr(frame_worker, "preparable", lambda layout, windowed=False: None)
    pipeline = load_pipeline("comic")
    spec = BatchSpec("stylize", pipeline_toml(pipeline), str(pipeline.source))
    jobs = [FrameJob(frame, str(exr_sequence / f"gb.{frame:04d}.exr"), {"color": str(tmp_path / f"c.{frame:04d}.png")},
                     CameraOptions(), True) for frame in (1, 2)]
    created = []
    upload = Stylizer.upload

    def counting(self, *args, **kwargs):
        before = self.device.pool.created
        gpu = upload(self, *args, **kwargs)
        created.append(self.device.pool.created - before)
        return gpu

    monkeypatch.setattr(Stylizer, "upload", counting)
    device = GpuDevice()  # (a pool of its own: the process's may hold these textures already)

    def stylizer(self):
        if self._stylizer is None:
            self._stylizer = Stylizer(device)
        return self._stylizer

    monkeypatch.setattr(FrameWorker, "stylizer", property(stylizer))
    worker = FrameWorker(spec)
    try:
        assert [result["status"] for result in worker.run(jobs)] == ["done", "done"]
    finally:
        worker.close()
        device.close()
    assert created[1] == 0  # the second frame's textures are the first's
    assert (created[0] == 0) == prepared, created


def test_a_mesh_sequence(cli, tmp_path):
    """anim/mesh.####.obj: a mesh a frame, each rendered from its own bounding sphere."""
    from helpers import sphere_mesh, write_obj

    for frame in (1, 2):
        vertices, faces = sphere_mesh((0.0, 0.0, 0.0), 1.0, subdivisions=2)
        vertices = vertices * [1.0, 1.0 + frame, 1.0]  # taller each frame: not the same picture twice
        write_obj(tmp_path / f"m.{frame:04d}.obj", vertices, faces)
    code, out, err = cli("stylize", tmp_path / "m.####.obj", "-p", "toon", "-o", tmp_path / "t.####.png",
                         "--size", "64x48", "--json")
    assert code == 0, err
    assert json.loads(out)["done"] == [1, 2]
    assert (tmp_path / "t.0001.png").read_bytes() != (tmp_path / "t.0002.png").read_bytes()


def test_mesh_turntable_matches_single_renders(cli, tmp_path):
    code, out, err = cli("stylize", "spot", "-p", "toon", "-o", tmp_path / "t.$F2.png", "--frames", "0-3",
                         "--azimuth", "0:360", "--size", "96x72", "--samples", "1")
    assert code == 0, err
    for k, azimuth in enumerate((0, 90, 180, 270)):  # frame k of 4 at k/4 of the orbit
        code, _, err = cli("stylize", "spot", "-p", "toon", "-o", tmp_path / f"ref{k}.png", "--azimuth", azimuth,
                           "--size", "96x72", "--samples", "1")
        assert code == 0, err
        assert (tmp_path / f"t.{k:02d}.png").read_bytes() == (tmp_path / f"ref{k}.png").read_bytes(), k


def _run_until_killed(args, record: Path, frames_done: int, timeout: float = 60.0):
    """Start `npr-post ARGS` in a child, SIGKILL it once the record lists `frames_done` frames."""
    child = subprocess.Popen([sys.executable, "-m", "npr_post", *map(str, args)], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout
    done = 0
    try:
        while time.monotonic() < deadline and child.poll() is None:
            try:
                done = sum(e["status"] == "done" for e in json.loads(record.read_text())["frames"].values())
            except (OSError, ValueError, KeyError):
                done = 0
            if done >= frames_done:
                break
            time.sleep(0.005)
    finally:
        killed = child.poll() is None
        child.send_signal(signal.SIGKILL)
        child.wait()
    return killed, done


def test_a_killed_batch_resumes(exr_sequence, single_frame_outputs, tmp_path):
    """SIGKILL twice at different points, rerun: every frame complete and identical, the frames
    recorded before a kill not redone, no temporary left."""
    args = ["stylize", exr_sequence / "gb.####.exr", "-p", "comic", "-o", tmp_path / "c.####.png",
            "--no-fuse"]  # unfused: slower frames, a wider window to kill in
    record = tmp_path / "npr_post_batch.json"
    killed, done = _run_until_killed(args, record, 3)
    assert killed, "the batch finished before it could be killed"
    first = _finished(tmp_path)
    assert 3 <= len(first) < FRAMES
    killed, done = _run_until_killed(args, record, len(first) + 3)
    assert killed, "the second batch finished before it could be killed"
    second = _finished(tmp_path)
    assert all(second[k] == v for k, v in first.items())  # not redone
    result = subprocess.run([sys.executable, "-m", "npr_post", *map(str, args), "--json"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert sorted(summary["skipped"]) == sorted(_record_frames(second, tmp_path))
    assert sorted(summary["done"] + summary["skipped"]) == list(range(1, FRAMES + 1))
    _assert_same_frames(tmp_path, single_frame_outputs, range(1, FRAMES + 1), "")
    assert not _leftovers(tmp_path)
    final = _finished(tmp_path)
    assert all(final[k] == v for k, v in second.items())
    assert (tmp_path / "c.0001.png").stat().st_mtime_ns == second[str(tmp_path / "c.0001.png")][1]


def _finished(folder: Path) -> dict:
    """{frame key: (when it finished, its output's mtime)} of the frames recorded done."""
    return {key: (entry["finished"], entry["outputs"]["color"]["mtime_ns"])
            for key, entry in _record(folder).items() if entry["status"] == "done"}


def _record_frames(entries: dict, folder: Path) -> list[int]:
    return [int(Path(key).name.split(".")[1]) for key in entries]


# --- Dask (the [dask] extra; .ci/run installs it) ------------------------------------------

def test_dask_local_cluster_gives_the_same_bytes(cli, exr_sequence, single_frame_outputs, tmp_path):
    distributed = pytest.importorskip("distributed", reason="the [dask] extra is not installed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1") as cluster:
        for batch in range(2):  # the second batch finds the workers' GL contexts already made
            code, out, err = cli("stylize", exr_sequence / "gb.####.exr", "-p", "comic", "-o",
                                 tmp_path / "c.####.png", "--scheduler", cluster.scheduler_address, "--json",
                                 "--force")
            assert code == 0, err
            assert json.loads(out)["done"] == list(range(1, FRAMES + 1))
            _assert_same_frames(tmp_path, single_frame_outputs, range(1, FRAMES + 1), batch)
    workers = {entry["worker"] for entry in _record(tmp_path).values()}
    assert len(workers) == 2 and f":{os.getpid()}" not in " ".join(workers)


def test_dask_unreachable_scheduler_is_a_usage_error(cli, exr_sequence, tmp_path):
    pytest.importorskip("distributed", reason="the [dask] extra is not installed")
    code, out, err = cli("stylize", exr_sequence / "gb.####.exr", "-p", "comic", "-o", tmp_path / "c.####.png",
                         "--scheduler", "tcp://127.0.0.1:9")
    assert_one_line_error(code, err, 2, "cannot reach the Dask scheduler")


@pytest.mark.parametrize("service, fragment", [
    (b"", "no answer within 2 s"),  # accepts and stays silent (a wrong port's other service)
    (b"\xff" * 64, "cannot reach the Dask scheduler"),  # answers bytes whose length asks for exabytes
    (None, "needs Dask's TLS settings"),  # tls:// without Dask's TLS configuration
])
def test_a_scheduler_address_that_is_not_dask_is_a_usage_error_in_time(cli, exr_sequence, tmp_path, monkeypatch,
                                                                       service, fragment):
    """Found by trying: a silent listener hung the run (the Client bounds only the connection),
    garbage made Dask allocate exabytes (reported as out of memory, exit 3) and tls:// crashed
    (exit 1). Each is exit 2 within the connection limit (here 2 s), before any frame."""
    pytest.importorskip("distributed", reason="the [dask] extra is not installed")
    import socket
    import threading

    import npr_post.tools.dask_run as dask_run

    monkeypatch.setattr(dask_run, "CONNECT_SECONDS", 2)
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(4)
    accepted = []

    def serve():
        while True:
            try:
                conn, _ = listener.accept()
            except OSError:
                return
            accepted.append(conn)
            conn.sendall(service)

    threading.Thread(target=serve, daemon=True).start()
    scheme = "tls" if service is None else "tcp"
    started = time.monotonic()
    try:
        code, out, err = cli("stylize", exr_sequence / "gb.####.exr", "-p", "comic", "-o", tmp_path / "c.####.png",
                             "--scheduler", f"{scheme}://127.0.0.1:{listener.getsockname()[1]}")
    finally:
        listener.close()
        for conn in accepted:
            conn.close()
    assert time.monotonic() - started < 8
    assert_one_line_error(code, err, 2, fragment)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def dask_processes(tmp_path):
    """`dask scheduler` and `dask worker --nworkers 2` as separate processes on 127.0.0.1."""
    distributed = pytest.importorskip("distributed", reason="the [dask] extra is not installed")
    scheduler_file = tmp_path / "scheduler.json"
    common = ["--no-dashboard"]
    scheduler = subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--scheduler-file", str(scheduler_file), *common],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert scheduler_file.exists(), "dask scheduler did not start"
        worker = subprocess.Popen([sys.executable, "-m", "dask", "worker", "--scheduler-file", str(scheduler_file),
                                   "--nworkers", "2", "--nthreads", "1", *common],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        client = distributed.Client(scheduler_file=str(scheduler_file), timeout="30s")
        client.wait_for_workers(2, timeout=60)
        yield client
        client.close()
    finally:
        for process in (worker, scheduler):
            if process is not None:
                process.terminate()
                try:
                    process.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    process.kill()


def test_dask_worker_killed_mid_run_has_its_frames_retried(cli, dask_processes, tmp_path):
    """A 24-frame turntable on a scheduler and two workers in their own processes; one worker
    is SIGKILLed while frames are in flight: the run completes, byte-identical to one process."""
    client = dask_processes
    args = ["stylize", "spot", "-p", "comic", "--frames", "1-24", "--azimuth", "0:360", "--size", "240x180",
            "--no-fuse"]
    (tmp_path / "ref").mkdir()
    code, _, err = cli(*args, "-o", tmp_path / "ref" / "c.####.png")  # the reference: this process alone
    assert code == 0, err
    out = tmp_path / "out"
    out.mkdir()
    address = client.scheduler.address
    child = subprocess.Popen([sys.executable, "-m", "npr_post", *args, "-o", str(out / "c.####.png"),
                              "--scheduler", address, "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    pids = list(client.run(os.getpid).values())
    deadline = time.monotonic() + 120
    done = 0
    while time.monotonic() < deadline and child.poll() is None and done < 4:
        try:
            done = sum(e["status"] == "done" for e in _record(out).values())
        except (OSError, ValueError):
            pass
        time.sleep(0.01)
    assert child.poll() is None and 4 <= done < 24, "the run ended before a worker could be killed"
    os.kill(pids[0], signal.SIGKILL)
    _assert_completes(child, out, tmp_path / "ref", 24)


def test_check_edges_on_a_sequence(cli, exr_sequence, tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for frame in (1, 2, 3):
        data = (exr_sequence / f"gb.{frame:04d}.exr").read_bytes()
        (inputs / f"gb.{frame:04d}.exr").write_bytes(data[:2000] if frame == 2 else data)
    code, out, err = cli("check-edges", inputs / "gb.####.exr", "--json", "--save", tmp_path / "maps")
    assert code == 1
    report = json.loads(out)
    assert [r["frame"] for r in report["frames"]] == [1, 3] and report["failed"] == [2]
    assert all(r["f1"] >= 0.99 for r in report["frames"])
    assert "frame 2 failed" in err
    assert err.strip().splitlines()[-1].startswith("npr-post: error: 1 of 3 frames could not be checked: 2")
    assert sorted(p.name for p in (tmp_path / "maps" / "0003").iterdir()) == ["cpu_edges.png", "difference.png",
                                                                            "gpu_edges.png"]
    assert not (tmp_path / "maps" / "0002").exists()


def _pool_processes(pid: int) -> list[int]:
    """The spawned worker processes of `pid` (not its resource tracker)."""
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return []
    found = []
    for child in map(int, children):
        try:
            if b"spawn_main" in Path(f"/proc/{child}/cmdline").read_bytes():
                found.append(child)
        except OSError:
            pass
    return found


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs /proc to find the worker processes")
def test_local_worker_killed_mid_run_has_its_frame_redone(cli, tmp_path):
    args = ["stylize", "spot", "-p", "comic", "--frames", "1-12", "--azimuth", "0:360", "--size", "320x240",
            "--no-fuse"]
    (tmp_path / "ref").mkdir()
    code, _, err = cli(*args, "-o", tmp_path / "ref" / "c.####.png")
    assert code == 0, err
    out = tmp_path / "out"
    out.mkdir()
    child = subprocess.Popen([sys.executable, "-m", "npr_post", *args, "-o", str(out / "c.####.png"), "--workers",
                              "2", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    done, workers = 0, []
    while time.monotonic() < deadline and child.poll() is None and done < 2:
        workers = _pool_processes(child.pid)
        try:
            done = sum(e["status"] == "done" for e in _record(out).values())
        except (OSError, ValueError):
            pass
        time.sleep(0.01)
    assert child.poll() is None and 2 <= done < 12 and workers, "the run ended before a worker could be killed"
    os.kill(workers[0], signal.SIGKILL)
    _assert_completes(child, out, tmp_path / "ref", 12)


def test_an_existing_file_whose_name_has_a_hash_is_one_input(cli, exr_sequence, tmp_path):
    source = tmp_path / "take #2.exr"
    source.write_bytes((exr_sequence / "gb.0001.exr").read_bytes())
    code, out, err = cli("stylize", source, "-p", "comic", "-o", tmp_path / "out.png")
    assert code == 0, err
    assert (tmp_path / "out.png").exists() and not (tmp_path / "npr_post_batch.json").exists()


def test_a_record_that_cannot_be_saved_is_said_once_and_the_frames_go_on(cli, exr_sequence, tmp_path, monkeypatch):
    import errno

    from npr_post.io.batch_record import BatchRecord

    def full_disk(self):
        raise OSError(errno.ENOSPC, "No space left on device", str(self.path))

    monkeypatch.setattr(BatchRecord, "save", full_disk)
    code, out, err = cli("stylize", exr_sequence / "gb.####.exr", "-p", "comic", "-o", tmp_path / "c.####.png",
                         "--frames", "1-3", "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["done"] == [1, 2, 3] and summary["unsaved_records"] == [str(tmp_path / "npr_post_batch.json")]
    assert err.count("cannot save the batch record") == 1
    assert not _leftovers(tmp_path)


@pytest.mark.parametrize("failing", ["first", "last"])
def test_a_record_saved_later_is_not_listed_as_unsaved_and_holds_every_frame(cli, exr_sequence, tmp_path, monkeypatch,
                                                                           failing):
    """One save that fails (the disk full for a moment): the warning once, and the record
    saved at the next frame or, when the last frame's save failed, once more at the end; so
    it lists every frame, and the summary names no unsaved record."""
    import errno

    from npr_post.io.batch_record import BatchRecord

    save, calls = BatchRecord.save, []

    def save_but_once(self):
        calls.append(len(self.frames))
        if (failing == "first" and len(calls) == 1) or (failing == "last" and len(self.frames) == 3 and
                                                        calls.count(3) == 1):
            raise OSError(errno.ENOSPC, "No space left on device", str(self.path))
        save(self)

    monkeypatch.setattr(BatchRecord, "save", save_but_once)
    code, out, err = cli("stylize", exr_sequence / "gb.####.exr", "-p", "comic", "-o", tmp_path / "c.####.png",
                         "--frames", "1-3", "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["done"] == [1, 2, 3] and summary["unsaved_records"] == []
    assert err.count("cannot save the batch record") == 1
    assert sorted(_record(tmp_path)) == [str(tmp_path / f"c.{frame:04d}.png") for frame in (1, 2, 3)]
