"""Frame patterns, --frames lists and camera ranges (SPEC §4), against hand-written expectations."""

import pytest

from npr_post.core.errors import UsageError
from npr_post.core.frames import FramePattern, Ramp, parse_frames


@pytest.mark.parametrize("text, frame, expected", [
    ("gb.####.exr", 7, "gb.0007.exr"),
    ("gb.##.exr", 123, "gb.123.exr"),  # wider than the padding: written in full, as Nuke does
    ("gb.%04d.exr", 42, "gb.0042.exr"),
    ("gb.%d.exr", 42, "gb.42.exr"),
    ("gb.$F4.exr", 5, "gb.0005.exr"),
    ("gb.$F.exr", 5, "gb.5.exr"),
    ("shot_####/gb.####.exr", 3, "shot_0003/gb.0003.exr"),
])
def test_pattern_writes_the_frame_number(text, frame, expected):
    assert FramePattern.find(text).path(frame) == expected


def test_paths_without_a_pattern_and_mixed_patterns():
    assert FramePattern.find("plain.exr") is None
    assert FramePattern.find("my%20drawing.png") is None  # a URL-style escape, not printf padding
    assert parse_frames("1-60000,1-60000") == list(range(1, 60001))  # counted once
    with pytest.raises(UsageError, match="more than one kind"):
        FramePattern.find("a.####.%04d.exr")
    assert FramePattern.find("a.#########.exr").width == 9
    with pytest.raises(UsageError, match="at most 9"):  # (printf's and Houdini's take one digit)
        FramePattern.find("a.##########.exr")


def test_frames_on_disk_are_the_exact_matches(tmp_path):
    for name in ["gb.0001.exr", "gb.0002.exr", "gb.0010.exr", "gb.12.exr", "gb.00003.exr", "gb.abcd.exr",
                 "other.0004.exr", "gb.0005.exr.bak"]:
        (tmp_path / name).write_bytes(b"")
    # 12 and 00003 are not names #### writes; the rest are not the pattern's at all.
    assert FramePattern.find(str(tmp_path / "gb.####.exr")).on_disk() == [1, 2, 10]
    assert FramePattern.find(str(tmp_path / "gb.%d.exr")).on_disk() == [12]


@pytest.mark.parametrize("text, expected", [
    ("5", [5]),
    ("1-5", [1, 2, 3, 4, 5]),
    ("1-10x3", [1, 4, 7, 10]),
    ("1,5,9", [1, 5, 9]),
    ("9,1-3,2", [1, 2, 3, 9]),
    ("0-4x2, 7", [0, 2, 4, 7]),
])
def test_frames_lists(text, expected):
    assert parse_frames(text) == expected


def test_frames_240_with_a_step_of_two():
    frames = parse_frames("1-240x2")
    assert len(frames) == 120 and frames[0] == 1 and frames[-1] == 239


@pytest.mark.parametrize("text, fragment", [
    ("5-1", "ends before it starts"), ("1-5x0", "at least 1"), ("-3", "not N"), ("a-b", "not N"),
    ("", "not N"), ("1-999999999", "more than"), ("1..5", "not N"),
    ("1 2 3", "not N"),  # not frame 123
    ("1" * 11, "go up to 1,000,000,000"), ("5-" + "9" * 30, "go up to"),  # too big, said so
    ("9" * 31, "not N"), ("9" * 5000, "not N"),  # bounded digits: a usage error, not a crash
    ("1-60000,60001-120000", "more than 100,000"),  # each list under the limit, together over it
])
def test_bad_frames_lists(text, fragment):
    with pytest.raises(UsageError, match=fragment):
        parse_frames(text)


def test_a_turntable_range_loops():
    ramp = Ramp((0.0,), (360.0,))
    values = [ramp.at(k, 24) for k in range(24)]
    assert values[0] == 0.0 and values[6] == 90.0 and values[-1] == 345.0
    assert ramp.at(24, 24) % 360 == values[0]  # frame n is frame 0's view
    light = Ramp((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)).at(1, 2)
    assert light == (0.5, 0.0, 0.5)
    assert not Ramp((3.0,), (3.0,)).moves and Ramp((3.0,), (3.0,)).at(5, 10) == 3.0


class _Terminal:
    """A stream that says it is a terminal and keeps what was written."""

    def __init__(self, tty: bool):
        self.tty, self.text = tty, ""

    def isatty(self) -> bool:
        return self.tty

    def write(self, text: str) -> None:
        self.text += text

    def flush(self) -> None:
        pass


def test_progress_is_a_bar_on_a_terminal_and_lines_elsewhere():
    from npr_post.tools.progress import Progress

    results = [{"frame": 1, "status": "done", "seconds": 0.1},
               {"frame": 2, "status": "failed", "error": "'gb.0002.exr' is damaged"},
               {"frame": 3, "status": "done", "seconds": 0.1}]
    for tty in (True, False):
        stream = _Terminal(tty)
        progress = Progress(stream)
        progress.start(4, 1)
        for result in results:
            progress.update(result)
        progress.finish()
        lines = stream.text.split("\n")
        assert "npr-post: 1 of 4 frames up to date, skipped (--force redoes them)" in lines
        assert "npr-post: frame 2 failed: 'gb.0002.exr' is damaged" in [line.split("\r\x1b[K")[-1] for line in lines]
        if tty:  # redrawn in place: the last state ends the bar, then one newline
            assert "\r[" in stream.text and stream.text.endswith("\n")
            assert "[########################] 4/4 frames" in stream.text and "1 failed" in stream.text
            assert not any(line.startswith("npr-post: frame 3 done") for line in lines)
        else:
            assert "\r" not in stream.text
            assert any(line.startswith("npr-post: frame 3 done in 0.10 s (4/4 frames,") for line in lines)


def test_a_warning_takes_the_bar_off_its_line_first():
    from npr_post.tools.progress import Progress

    stream = _Terminal(True)
    progress = Progress(stream)
    progress.start(2, 0)
    progress.update({"frame": 1, "status": "done", "seconds": 0.1})
    assert progress.clear() is True and stream.text.endswith("\r\x1b[K")
    stream.write("npr-post: warning: assumed: something\n")
    progress.update({"frame": 2, "status": "done", "seconds": 0.1})
    assert "\x1b[K" + "npr-post: warning" in stream.text.replace("\r", "")


def test_progress_never_waits_for_a_decode_that_has_the_console():
    """The GPU stage's thread reports each frame; while another thread's EXR decode holds
    CONSOLE (its stdout and stderr redirected), the report waits in memory instead of the
    thread, and comes out, in order, as soon as the decode's capture ends."""
    import threading

    from npr_post.io.exr.decode import captured_output
    from npr_post.tools.progress import Progress

    stream = _Terminal(False)
    progress = Progress(stream)
    progress.start(3, 0)
    held, release = threading.Event(), threading.Event()

    def decode():
        with captured_output():
            held.set()
            release.wait(10)

    decoder = threading.Thread(target=decode)
    decoder.start()
    held.wait(10)
    try:
        finished = threading.Event()
        reporter = threading.Thread(target=lambda: (progress.update({"frame": 1, "status": "done", "seconds": 0.1}),
                                                    progress.update({"frame": 2, "status": "failed", "error": "bad"}),
                                                    finished.set()))
        reporter.start()
        assert finished.wait(5), "update() waited for the console"
        assert stream.text == ""
    finally:
        release.set()
        decoder.join()
        reporter.join()
    assert [line.split(" (")[0] for line in stream.text.splitlines()] == [
        "npr-post: frame 1 done in 0.10 s", "npr-post: frame 2 failed: bad"]  # (out with the capture's end)
    progress.update({"frame": 3, "status": "done", "seconds": 0.1})
    progress.finish()
    lines = stream.text.splitlines()
    assert [line.split(" (")[0] for line in lines] == [
        "npr-post: frame 1 done in 0.10 s", "npr-post: frame 2 failed: bad", "npr-post: frame 3 done in 0.10 s"]


def test_the_batch_record_serialises_each_entry_once(tmp_path, monkeypatch):
    """The record is rewritten after every frame; each frame's entry is turned into JSON once
    (a frame recorded again, again), so a save does not grow with the whole shot's encoding.
    What it writes reads back as the frames it holds."""
    import json

    import npr_post.io.batch_record as batch_record
    from npr_post.io.batch_record import BatchRecord

    dumped = []
    dumps = json.dumps
    monkeypatch.setattr(batch_record.json, "dumps", lambda value, **kw: (dumped.append(value), dumps(value, **kw))[1])
    record = BatchRecord(tmp_path / batch_record.RECORD_NAME)
    for frame in range(1, 6):
        record.frames[f"/shot/c.{frame:04d}.png"] = {"frame": frame, "status": "done", "outputs": {"color": "x"}}
        record.save()
        record.save()  # (twice: without the cache every save dumps every entry again, 30 in all)
    entries = [value for value in dumped if isinstance(value, dict) and "status" in value]
    assert len(entries) == 5  # one per frame, not one per frame and save
    record.frames["/shot/c.0003.png"] = {"frame": 3, "status": "failed", "error": "bad"}
    record.save()
    assert [value for value in dumped if isinstance(value, dict)][-1]["status"] == "failed"
    assert BatchRecord.load(tmp_path).frames == record.frames
    assert json.loads((tmp_path / batch_record.RECORD_NAME).read_text())["format"] == batch_record.FORMAT
