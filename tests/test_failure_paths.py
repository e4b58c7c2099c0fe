"""Failure paths (SPEC §4): all-or-nothing writes, temporaries removed after signals and kills,
flags refused before any work, pipeline files that cannot make the parser work without end."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_line_error
from helpers import instanced_gltf

FAST = ["--size", "48x40", "--samples", "1"]


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".npr-"))


# ------------------------------------------------------------------ all-or-nothing writes

def test_several_outputs_are_replaced_together_or_not_at_all(cli, tmp_path, monkeypatch):
    import npr_post.io.images as images

    (tmp_path / "a.png").write_bytes(b"old a")
    (tmp_path / "e.exr").write_bytes(b"old e")

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(images, "_write_exr", disk_full)
    code, _, err = cli("stylize", "spot", "-p", "comic", "-o", tmp_path / "a.png",
                       "--output", f"edges={tmp_path / 'e.exr'}", *FAST)
    assert_one_line_error(code, err, 2, "no space left")
    assert (tmp_path / "a.png").read_bytes() == b"old a"  # written first, yet not replaced
    assert (tmp_path / "e.exr").read_bytes() == b"old e"
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("failure", [OSError(28, "No space left on device"), KeyboardInterrupt()],
                         ids=["disk-full", "interrupted"])
def test_a_rename_failing_midway_puts_every_target_back(tmp_path, monkeypatch, failure):
    """The renames themselves: the last one (into c) fails, so a is restored from its backup,
    b, new, is removed again, c keeps its old bytes, and no temporary is left."""
    import npr_post.io.atomic as atomic
    from npr_post.core.errors import UsageError

    (tmp_path / "a").write_bytes(b"old a")
    (tmp_path / "c").write_bytes(b"old c")
    real, calls = os.replace, []

    def flaky(source, target):
        calls.append(target)
        if Path(target).name == "c" and str(source).endswith(atomic.SUFFIX):
            raise failure
        return real(source, target)

    monkeypatch.setattr(atomic.os, "replace", flaky)
    with pytest.raises((UsageError, KeyboardInterrupt)):
        with atomic.write_batch():
            for name in ("a", "b", "c"):
                with atomic.atomic_output(tmp_path / name) as temp:
                    temp.write_bytes(b"new " + name.encode())
    assert (tmp_path / "a").read_bytes() == b"old a" and (tmp_path / "c").read_bytes() == b"old c"
    assert not (tmp_path / "b").exists() and _leftovers(tmp_path) == []
    assert [Path(target).name for target in calls].count("b") == 1  # (b was in place before c failed)


def test_check_edges_save_over_a_file_fails_before_any_work(cli, tmp_path):
    (tmp_path / "maps").write_bytes(b"a file")
    start = time.perf_counter()
    code, _, err = cli("check-edges", "spot", "--save", tmp_path / "maps", *FAST[:2])
    assert_one_line_error(code, err, 2, "not a folder")
    assert time.perf_counter() - start < 3


@pytest.mark.parametrize("where", ["missing/e.png", "a.png/e.png"])
def test_an_unwritable_second_output_fails_before_any_work(cli, tmp_path, where):
    (tmp_path / "a.png").write_bytes(b"old a")
    code, _, err = cli("stylize", "spot", "-p", "comic", "-o", tmp_path / "x.png",
                       "--output", f"edges={tmp_path / where}", *FAST)
    assert_one_line_error(code, err, 2, "cannot write")
    assert not (tmp_path / "x.png").exists() and _leftovers(tmp_path) == []


def test_a_name_as_long_as_the_file_system_takes_is_written(cli, tmp_path):
    """255 bytes (NAME_MAX on Linux's file systems) is written, by stylize and by render; 256 is
    a usage error before any work."""
    for command, suffix in ((("stylize", "spot", "-p", "toon"), ".png"), (("render", "spot"), ".exr")):
        name = "n" * 251 + suffix
        code, _, err = cli(*command, "-o", tmp_path / name, *FAST[:2])
        assert code == 0, err
        assert (tmp_path / name).is_file()
        code, _, err = cli(*command, "-o", tmp_path / ("n" + name), *FAST[:2])
        assert_one_line_error(code, err, 2, "longer than the 255 bytes")


def test_tune_refuses_a_pipeline_inside_its_own_results_before_the_sweep(cli, tmp_path):
    results = tmp_path / "out"
    results.mkdir()
    (results / "best.toml").write_text(open(_bundled("comic")).read())
    for name in ("results.csv", "contact_sheet.png"):
        (results / name).write_bytes(b"old")
    start = time.perf_counter()
    code, _, err = cli("tune", "spot", "-p", results / "best.toml", "--sweep", "edges.depth_threshold=0.1,0.2",
                       "-o", results, *FAST[:2])
    assert_one_line_error(code, err, 2, "over the input")
    assert (results / "results.csv").read_bytes() == b"old"
    assert time.perf_counter() - start < 5


def _bundled(name):
    from npr_post.graph.pipeline import bundled_pipelines

    return bundled_pipelines()[name]


def test_tune_writes_a_new_folder_whole(cli, tmp_path):
    code, _, err = cli("tune", "spot", "--sweep", "edges.depth_threshold=0.1,0.2", "-o", tmp_path / "new" / "dir",
                       *FAST[:2])
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "new" / "dir").iterdir()) == sorted(
        ["results.csv", "results.json", "contact_sheet.png", "score_plot.png", "best.toml"])
    assert _leftovers(tmp_path / "new") == []


def test_tune_leaves_nothing_when_its_new_folder_cannot_be_put_in_place(cli, tmp_path, monkeypatch):
    """The results are built in a temporary folder renamed into place: when the rename fails
    (here ENOSPC, as from a full disk), exit 2 with an error line, and the half-built folder is gone."""
    import errno

    real_rename = os.rename

    def refuse(source, target, *args, **kwargs):
        if Path(target) == tmp_path / "out":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(target))
        return real_rename(source, target, *args, **kwargs)

    monkeypatch.setattr(os, "rename", refuse)
    code, _, err = cli("tune", "spot", "--sweep", "edges.depth_threshold=0.1,0.2", "-o", tmp_path / "out", *FAST[:2])
    assert code == 2 and "Traceback" not in err, err  # (after tune's progress lines)
    assert err.splitlines()[-1] == f"npr-post: error: cannot write '{tmp_path / 'out'}': No space left on device"
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# ------------------------------------------------------------------ signals and kills

def _start(tmp_path, output, *extra):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "npr_post", "render", "spot", "-o", str(output),
                             "--size", "2000x2000", "--compression", "zips", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env, text=True)


def _wait_for_temporary(folder, process, seconds=60):
    deadline = time.time() + seconds
    while time.time() < deadline:
        if _leftovers(folder):
            return True
        if process.poll() is not None:
            return False
        time.sleep(0.005)
    return False


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_while_a_temporary_exists_removes_it(tmp_path, signum):
    output = tmp_path / "g.exr"
    output.write_bytes(b"old")
    process = _start(tmp_path, output)
    try:
        if not _wait_for_temporary(tmp_path, process):
            pytest.skip("the write finished before a temporary was seen")
        process.send_signal(signum)
        _, err = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode in (128 + signum, 130), err
    assert len([line for line in err.splitlines() if line.strip()]) == 1, err
    assert _leftovers(tmp_path) == []
    assert output.read_bytes() == b"old"


def test_a_killed_runs_temporary_is_removed_by_the_next_run(cli, tmp_path):
    output = tmp_path / "g.exr"
    process = _start(tmp_path, output)
    try:
        if not _wait_for_temporary(tmp_path, process):
            pytest.skip("the write finished before a temporary was seen")
        process.kill()
        process.wait(timeout=30)
    finally:
        process.kill()
    assert _leftovers(tmp_path), "SIGKILL runs no clean-up: its temporary stays until the next run"
    from npr_post.io.atomic import _HOST

    dead = tmp_path / f".npr-{_HOST}.999999999-1-0.partial"  # a name whose owner cannot exist
    dead.write_bytes(b"x")
    elsewhere = tmp_path / ".npr-otherhost.1-1-0.partial"  # another host's: never ours to judge
    elsewhere.write_bytes(b"x")
    code, _, err = cli("render", "spot", "-o", output, "--size", "32x32")
    assert code == 0, err
    assert _leftovers(tmp_path) == [elsewhere.name]


def test_only_temporaries_of_dead_owners_are_swept_and_once_unless_again(tmp_path):
    """A temporary is named by its owner (host, pid, the pid's start time): a living owner's is
    kept, whether it is this process or another; a dead one's goes. A folder is swept once per
    process, again only when asked (a batch's last sweep)."""
    from npr_post.io.atomic import _HOST, _start_time, remove_stale_temporaries, temporary_name

    mine = temporary_name(tmp_path)
    mine.write_bytes(b"x")
    sleeper = subprocess.Popen(["sleep", "60"])
    try:
        theirs = tmp_path / f".npr-{_HOST}.{sleeper.pid}-{_start_time(sleeper.pid)}-0.partial"
        theirs.write_bytes(b"x")
        reused = tmp_path / f".npr-{_HOST}.{sleeper.pid}-1-0.partial"  # the same pid, another start: dead
        reused.write_bytes(b"x")
        remove_stale_temporaries(tmp_path)
        assert _leftovers(tmp_path) == sorted([mine.name, theirs.name])
    finally:
        sleeper.kill()
        sleeper.wait()
    remove_stale_temporaries(tmp_path)  # swept already in this process: nothing happens
    assert theirs.exists()
    remove_stale_temporaries(tmp_path, again=True)
    assert _leftovers(tmp_path) == [mine.name]


# ------------------------------------------------------------------ flags refused before any work

@pytest.mark.parametrize("flags,fragment", [
    (["--distance", "inf"], "distance"), (["--distance", "1e30"], "distance"), (["--distance=-1"], "distance"),
    (["--azimuth", "nan"], "azimuth"), (["--azimuth", "inf"], "azimuth"), (["--elevation", "1e300"], "elevation"),
    (["--fov", "1e-300"], "fov"), (["--light", "nan,0,1"], "light"), (["--light", "0,0,0"], "light"),
    (["--silhouette-width", "1000"], "silhouette-width"), (["--silhouette-width", "nanpx"], "silhouette-width"),
    (["--samples", "100"], "samples"),
])
def test_extreme_flags_exit_2_before_any_gl(cli, tmp_path, flags, fragment, monkeypatch):
    import npr_post.gpu.context as context

    monkeypatch.setattr(context, "_create_context", lambda: pytest.fail("a GL context was made"))
    monkeypatch.setattr(context, "_context", None)
    code, _, err = cli("stylize", tmp_path / "missing.obj", "-p", "comic", "-o", tmp_path / "x.png", *flags)
    assert_one_line_error(code, err, 2, fragment)


@pytest.mark.parametrize("args", [
    ["stylize", "spot", "-p", "comic", "-o", ""], ["stylize", "", "-p", "comic", "-o", "{out}/x.png"],
    ["render", "spot", "-o", " "], ["inspect", ""], ["check-edges", "spot", "--save", ""],
    ["tune", "spot", "-o", "", "--sweep", "edges.depth_threshold=0.1:0.2:2"],
    ["render", "spot", "-o", "{out}/g.exr", "--camera-from", ""],
])
def test_an_empty_path_is_a_usage_error_that_says_so(cli, tmp_path, args):
    """Path('') is '.': an empty -o was reported as 'cannot tell the image format of .' and an
    empty FILE as a missing '.' (found by the adversarial run)."""
    code, _, err = cli(*[a.format(out=tmp_path) for a in args])
    assert_one_line_error(code, err, 2, "an empty path")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("flags,fragment", [
    (["--tolerance", "100000"], "tolerance"), (["--sweep", "edges.depth_threshold=0:1:1000000"], "too many"),
    (["--sweep", "toon.levels=2,3"], "does not feed"),
    (["--sweep", "edges.depth_threshold=0:1:100", "--sweep", "edges.normal_threshold=1:90:100"], "max-settings"),
])
def test_runaway_sweeps_exit_2(cli, tmp_path, flags, fragment):
    if not any(f == "--sweep" for f in flags):
        flags = [*flags, "--sweep", "edges.depth_threshold=0.1"]
    code, _, err = cli("tune", "spot", *flags, "-o", tmp_path / "t", *FAST[:2])
    assert code == 2, err
    assert fragment in err.lower() or fragment in err
    assert not (tmp_path / "t").exists()


def test_a_bad_egl_device_index_is_a_usage_error(tmp_path):
    from conftest import run_subprocess

    result = run_subprocess("render", "spot", "-o", tmp_path / "g.exr", "--size", "16x16",
                            env={"NPR_POST_EGL_DEVICE": "abc"})
    assert_one_line_error(result.returncode, result.stderr, 2, "NPR_POST_EGL_DEVICE")


# ------------------------------------------------------------------ pipeline files that would run away

def test_deep_nesting_is_refused_before_the_parser(cli, tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("x = " + "[" * 3000 + "]" * 3000 + "\n")
    code, _, err = cli("stylize", "spot", "-p", path, "-o", tmp_path / "x.png")
    assert_one_line_error(code, err, 2, "nests")


def test_quadratic_dotted_tables_are_refused_quickly(cli, tmp_path):
    path = tmp_path / "dotted.toml"
    path.write_text("".join(f"[{'.'.join(['a'] * (i % 40 + 1))}x{i}]\n" for i in range(20000)))
    start = time.perf_counter()
    code, _, err = cli("stylize", "spot", "-p", path, "-o", tmp_path / "x.png")
    assert code == 2 and time.perf_counter() - start < 5, err


def test_thousands_of_problems_print_a_screenful(cli, tmp_path):
    path = tmp_path / "many.toml"
    path.write_text('[pipeline]\noutputs = { color = "t.color" }\n[nodes.t]\ntype = "toon"\n'
                    'inputs = { ndotl = "gbuffer.ndotl" }\nparams = { '
                    + ", ".join(f"k{i} = {i}" for i in range(800)) + " }\n")
    code, _, err = cli("stylize", "spot", "-p", path, "-o", tmp_path / "x.png")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 20, err[:500]
    assert "more problems" in lines[-1]


def test_a_newline_in_a_path_stays_on_one_line(cli, tmp_path):
    code, _, err = cli("stylize", tmp_path / "bad\nname.exr", "-p", "comic", "-o", tmp_path / "x.png")
    assert_one_line_error(code, err, 3, "bad\\nname")


def test_a_non_utf8_file_name_works(cli, tmp_path):
    name = os.fsdecode(b"caf\xe9.exr")  # Latin-1 bytes: undecodable as UTF-8, surrogate-escaped
    code, _, err = cli("render", "spot", "-o", tmp_path / name, "--size", "16x16")
    assert code == 0, err
    code, _, err = cli("stylize", tmp_path / name, "-p", "toon", "-o", tmp_path / "x.png")
    assert code == 0, err
    assert np.frombuffer((tmp_path / "x.png").read_bytes()[:8], np.uint8).tolist()[:4] == [137, 80, 78, 71]


# ------------------------------------------------------------------ bad file content is exit 3

def _exr_with(path, **attributes):
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, **attributes}
    channels = {"Z": np.full((4, 6), 5.0, np.float32), "N.X": np.zeros((4, 6), np.float32),
                "N.Y": np.zeros((4, 6), np.float32), "N.Z": np.ones((4, 6), np.float32)}
    OpenEXR.File(header, channels).write(str(path))
    return path


@pytest.mark.parametrize("attributes", [
    {"npr_post/light": "up and to the right"}, {"npr_post/light": np.array([1.0, 2.0], np.float32)},
    {"npr_post/light": np.zeros(3, np.float32)}, {"npr_post/light": np.array([1.0, np.inf, 0.0], np.float32)},
    {"worldToCamera": "identity"},
], ids=["light-string", "light-2-vector", "light-zero", "light-infinite", "matrix-string"])
def test_bad_header_attributes_exit_3_and_inspect_still_prints(cli, tmp_path, attributes):
    path = _exr_with(tmp_path / "f.exr", **attributes)
    code, _, err = cli("stylize", path, "-p", "toon", "-o", tmp_path / "x.png")
    assert_one_line_error(code, err, 3, list(attributes)[0])
    code, out, err = cli("inspect", path)
    assert code == 3 and "N.X" in out, (out, err)


@pytest.mark.parametrize("coordinate", ["3e38", "1e39"])
def test_vertices_beyond_float32_exit_3(cli, tmp_path, coordinate):
    path = tmp_path / "huge.obj"
    path.write_text(f"v 0 0 0\nv 1 0 0\nv 0 {coordinate} 0\nf 1 2 3\n")
    code, _, err = cli("stylize", path, "-p", "toon", "-o", tmp_path / "x.png", *FAST)
    assert_one_line_error(code, err, 3, "float32")


def test_a_ply_claiming_more_faces_than_it_holds_exits_3(cli, tmp_path):
    path = tmp_path / "liar.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                    "element face 20000000\nproperty list uchar int vertex_indices\nend_header\n"
                    "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    code, _, err = cli("render", path, "-o", tmp_path / "g.exr", "--size", "16x16")
    assert_one_line_error(code, err, 3, "claims")


def test_an_exr_named_otherwise_is_read_as_an_exr(cli, tmp_path):
    path = _exr_with(tmp_path / "gbuffer.bin")
    code, _, err = cli("stylize", path, "-p", "toon", "-o", tmp_path / "x.png")
    assert code == 0, err


def test_our_file_with_a_wider_display_window_has_no_nan(tmp_path):
    """A G-buffer of ours whose display window is larger than its data window (a crop):
    the pixels outside the data are background (depth 1e10, coverage 0), never NaN."""
    import OpenEXR

    from npr_post import load_mesh, orbit_camera, read_gbuffer, render_gbuffer, write_gbuffer

    mesh = load_mesh("spot")
    g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(24, 20)))
    write_gbuffer(g, tmp_path / "full.exr")
    source = OpenEXR.File(str(tmp_path / "full.exr"), separate_channels=True)
    header = dict(source.header())
    header["displayWindow"] = (np.array([0, 0], np.int32), np.array([31, 27], np.int32))
    channels = {name: channel.pixels for name, channel in source.channels().items()}
    OpenEXR.File(header, channels).write(str(tmp_path / "wide.exr"))
    back = read_gbuffer(tmp_path / "wide.exr")
    for role, array in back.roles().items():
        assert np.isfinite(array).all(), role
    assert back.depth.shape == (28, 32) and (back.depth[20:] == 1e10).all() and (back.coverage[20:] == 0).all()
    assert (back.depth[:, 24:] == 1e10).all() and (back.normal[:, 24:] == 0).all()

    # NaN inside the data window is background too (Inf in a role outside the packed planes
    # becomes the largest float, as np.nan_to_num makes it), and the rest is as stored.
    channels = {name: channel.pixels.copy() for name, channel in source.channels().items()}
    channels["Z"][3, 4] = np.nan
    channels["silhouette"][5, 6], channels["silhouette"][7, 8] = np.nan, np.inf
    OpenEXR.File(header, channels).write(str(tmp_path / "holes.exr"))
    holes = read_gbuffer(tmp_path / "holes.exr")
    assert holes.depth[3, 4] == 1e10 and holes.silhouette[5, 6] == 0
    assert holes.silhouette[7, 8] == np.finfo(np.float32).max
    kept = np.ones((28, 32), bool)
    kept[3, 4] = False
    np.testing.assert_array_equal(holes.depth[kept], back.depth[kept])


def test_our_file_with_overscan_reads_as_its_display_window(cli, tmp_path):
    """Data past the display window (overscan) is cut off: the roles are the display window's
    part of the data, and the foreground box the upload trusts stays inside the image."""
    import OpenEXR

    from npr_post import load_mesh, orbit_camera, read_gbuffer, render_gbuffer, write_gbuffer

    mesh = load_mesh("spot")
    g = render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(24, 20)))
    write_gbuffer(g, tmp_path / "full.exr")
    source = OpenEXR.File(str(tmp_path / "full.exr"), separate_channels=True)
    header = dict(source.header())
    header["displayWindow"] = (np.array([4, 3], np.int32), np.array([17, 14], np.int32))  # 14 × 12 inside
    OpenEXR.File(header, {name: c.pixels for name, c in source.channels().items()}).write(str(tmp_path / "over.exr"))
    back = read_gbuffer(tmp_path / "over.exr")
    for role, array in back.roles().items():
        np.testing.assert_array_equal(array, getattr(g, role)[3:15, 4:18], err_msg=role)
    assert back.known_foreground() == (0, 0, 13, 11)  # the data covers the whole display window
    code, _, err = cli("stylize", tmp_path / "over.exr", "-p", "comic", "-o", tmp_path / "over.png")
    assert code == 0, err


# ------------------------------------------------------------------ the memory budget

def _tiny_exr_claiming_a_huge_display_window(tmp_path):
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "dataWindow": (np.array([0, 0], np.int32), np.array([1, 1], np.int32)),
              "displayWindow": (np.array([0, 0], np.int32), np.array([15999, 15999], np.int32))}
    channels = {name: np.ones((2, 2), np.float32) for name in ("Z", "N.X", "N.Y", "N.Z")}
    path = tmp_path / "wide.exr"
    OpenEXR.File(header, channels).write(str(path))
    assert path.stat().st_size < 2000
    return path


def test_a_tiny_exr_claiming_a_huge_display_window_is_refused_before_decoding(tmp_path):
    """Refused by the memory estimate, before any 16000² plane is placed. The commands run in a
    child limited to 3 GiB of address space (child_batch), so an estimate that forgot the
    display window ends there as "out of memory", not by filling this machine; and a
    --max-memory above what the system gives passes the estimate, and the allocation's
    MemoryError is one line and exit 3 too, leaving no file."""
    from child_batch import run_batch

    path = _tiny_exr_claiming_a_huge_display_window(tmp_path)
    results = run_batch({
        "inspect": ["inspect", path, "--max-memory", "4G"],
        "stylize": ["stylize", path, "-p", "toon", "-o", tmp_path / "x.png", "--max-memory", "4G"],
        "past the estimate": ["stylize", path, "-p", "toon", "-o", tmp_path / "x.png", "--max-memory", "100G"],
    }, seconds=20, env={"LP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
    for job in ("inspect", "stylize"):
        assert_one_line_error(results[job].code, results[job].err, 3, "read fewer channels")
    assert_one_line_error(results["past the estimate"].code, results["past the estimate"].err, 3, "out of memory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wide.exr"]


def test_max_megapixels_limits_the_display_window_and_the_samples_stored(cli, tmp_path):
    """--max-megapixels MP: a display window over MP megapixels, or parts storing over 4·MP
    million samples, exit 3 before decoding; values that are no limit exit 2."""
    import OpenEXR

    wide = _tiny_exr_claiming_a_huge_display_window(tmp_path)  # 16000² = 256 MP, under the default 268
    code, _, err = cli("inspect", wide, "--max-megapixels", "255.9")
    assert_one_line_error(code, err, 3, "display window 16000x16000 is over the 255.9-megapixel limit")
    many = tmp_path / "many.exr"  # 200 × 100 pixels, 60 channels: 1.2 million samples
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {f"c{k:02d}": np.zeros((100, 200), np.float32) for k in range(59)}
                 | {"Z": np.ones((100, 200), np.float32)}).write(str(many))
    for command in (["inspect", many], ["stylize", many, "-p", "toon", "-o", tmp_path / "x.png"]):
        code, _, err = cli(*command, "--max-megapixels", "0.29")  # 4 · 0.29 = 1.16 million
        assert_one_line_error(code, err, 3, "its parts hold 1 million samples, over 4 x the 0.29-megapixel limit")
        code, _, err = cli(*command, "--max-megapixels", "0.3")
        assert code == 0, err
    for value in ("0", "-1", "nan", "inf", "lots"):
        code, _, err = cli("inspect", many, "--max-megapixels", value)
        assert_one_line_error(code, err, 2, "--max-megapixels")


def test_an_image_over_the_budget_is_a_usage_error(cli, tmp_path):
    code, _, err = cli("stylize", "spot", "-p", "comic", "-o", tmp_path / "x.png", "--size", "2000x2000",
                       "--max-memory", "200M")
    assert_one_line_error(code, err, 2, "--size")


def test_thousands_of_instances_are_counted_before_they_are_copied(cli, tmp_path):
    import trimesh

    spot = trimesh.load(_bundled_mesh(), force="mesh", process=False)
    path = tmp_path / "many.glb"
    instanced_gltf(path, spot, 2000, 50, "spot")
    start = time.perf_counter()
    code, _, err = cli("render", path, "-o", tmp_path / "g.exr", "--size", "64x64", "--max-memory", "4G")
    assert_one_line_error(code, err, 3, "instances counted")
    assert time.perf_counter() - start < 20


def _bundled_mesh():
    from npr_post.core.resources import bundled_mesh

    return bundled_mesh("spot")


@pytest.mark.parametrize("value", ["0", "-1G", "lots", "1e30T"])
def test_bad_max_memory_values_exit_2(cli, value):
    code, _, err = cli("nodes", f"--max-memory={value}")
    assert_one_line_error(code, err, 2, "max-memory")


# ------------------------------------------------------------------ GPU failures and a full stdout

def test_a_gpu_failure_is_exit_4(cli, tmp_path, monkeypatch):
    """moderngl raises its own Error (module _moderngl) for an incomplete framebuffer or
    GL_OUT_OF_MEMORY: one line, exit 4."""
    import moderngl

    from npr_post.gpu.executor import Executor

    def out_of_memory(*args, **kwargs):
        raise moderngl.Error("GL_OUT_OF_MEMORY")

    monkeypatch.setattr(Executor, "_draw", out_of_memory)
    code, _, err = cli("stylize", "spot", "-p", "toon", "-o", tmp_path / "x.png", *FAST)
    assert_one_line_error(code, err, 4, "GPU failed")
    assert not (tmp_path / "x.png").exists() and _leftovers(tmp_path) == []


def test_a_full_disk_behind_stdout_is_one_line_and_exit_2(tmp_path):
    with open("/dev/full", "w") as full:
        result = subprocess.run([sys.executable, "-m", "npr_post", "nodes"], stdout=full, stderr=subprocess.PIPE,
                                text=True, timeout=60)
    assert_one_line_error(result.returncode, result.stderr, 2, "no space")


@pytest.mark.parametrize("args", [["nodes"], ["nodes", "--json"], ["pipelines"]])
def test_a_reader_that_goes_away_is_exit_0_and_silent(args):
    """`npr-post nodes | head -1`: the pipe closes before the output is written. Nothing more to
    say: exit 0, no traceback, no "Exception ignored" at shutdown."""
    child = subprocess.Popen([sys.executable, "-m", "npr_post", *args], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    child.stdout.close()  # before the child has started up, let alone written
    err = child.stderr.read()
    assert child.wait(timeout=60) == 0 and err == ""


def test_memory_sizes_are_binary_whatever_the_suffix_says():
    from npr_post.core.budget import parse_size

    assert parse_size("512M") == parse_size("512MiB") == parse_size("512mb") == 512 * 2**20
    assert parse_size("1.5GiB") == 3 * 2**29 and parse_size("8G") == 8 * 2**30
    assert parse_size("1000000") == 1_000_000
    for text in ("", "G", "-1G", "lots"):
        with pytest.raises(ValueError):
            parse_size(text)


def test_a_stray_temporary_of_another_shape_is_left_alone(cli, tmp_path):
    """A file that only looks like one of our temporaries (fewer fields: an older release's,
    a hand-made one) is not ours to judge: the next write to the folder works and keeps it."""
    import npr_post.io.atomic as atomic

    stray = tmp_path / f"{atomic.PREFIX}{atomic._HOST}.12345{atomic.SUFFIX}"
    stray.write_bytes(b"stray")
    code, _, err = cli("render", "spot", "-o", tmp_path / "x.exr", "--size", "32x24")
    assert code == 0, err
    assert stray.read_bytes() == b"stray"


def test_two_outputs_on_one_file_are_a_usage_error(cli, tmp_path):
    code, _, err = cli("stylize", "spot", "-p", "comic", "-o", tmp_path / "a.png", "--output",
                       f"edges={tmp_path / 'a.png'}", *FAST)
    assert_one_line_error(code, err, 2, "same file")
    assert list(tmp_path.iterdir()) == []
