"""`npr-post tune`: sweeps, scores, the files it writes, and bad sweeps."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import OpenEXR
import pytest
from conftest import assert_one_line_error, run_subprocess
from node_harness import random_gbuffer

from npr_post.tools.edge_metrics import edge_scores
from npr_post.io.gbuffer_file import write_gbuffer

SIZE = (96, 80)


def synthetic_scene(tmp_path):
    """A flat G-buffer with two raised blocks (depth jumps of 1.5x and 1.3x), a steep slope
    that a low threshold mistakes for lines, and its true line map: the two pixels either
    side of each block's border."""
    width, height = SIZE
    g = random_gbuffer(width, height, seed=0, background_share=0.0)
    g.normal[:] = (0.0, 0.0, 1.0)
    g.ndotl[:] = 0.5
    g.id[:] = 1.0
    depth = np.full((height, width), 3.0, np.float32)
    cols = np.arange(width, dtype=np.float32)
    depth[:, 60:] *= np.float32(1.05) ** (cols[60:] - 60)  # a steep slope, 5 % per pixel
    blocks = np.zeros((height, width), np.uint8)
    for (r0, r1, c0, c1), factor in (((10, 40, 8, 30), 1.5), ((45, 70, 20, 50), 1.3)):
        depth[r0:r1, c0:c1] *= factor
        blocks[r0:r1, c0:c1] = 1
    g.depth[:] = depth
    kernel = np.ones((3, 3), np.uint8)
    truth = (cv2.dilate(blocks, kernel, borderType=cv2.BORDER_REPLICATE)
             != cv2.erode(blocks, kernel, borderType=cv2.BORDER_REPLICATE))
    write_gbuffer(g, tmp_path / "scene.exr")
    cv2.imwrite(str(tmp_path / "truth.png"), np.where(truth, 0, 255).astype(np.uint8))  # dark lines on white
    return truth.astype(np.float32)


def _tune(cli, tmp_path, folder, *extra):
    # line_width 12 at H = 80 is 2 px: the bare 3×3 core, the two pixels either side of a border.
    return cli("tune", tmp_path / "scene.exr", "-p", "comic", "--reference", tmp_path / "truth.png",
               "--sweep", "edges.depth_threshold=0.01:0.4:9:log", "--sweep", "edges.normal_threshold=30,60",
               "--set", "edges.line_width=12", "-o", tmp_path / folder, *extra)


def test_best_setting_finds_the_known_edges_and_stylize_agrees(cli, tmp_path):
    truth = synthetic_scene(tmp_path)
    code, out, err = _tune(cli, tmp_path, "run")
    assert code == 0, err
    folder = tmp_path / "run"
    assert sorted(p.name for p in folder.iterdir()) == ["best.toml", "contact_sheet.png", "results.csv",
                                                        "results.json", "score_plot.png"]
    report = json.loads((folder / "results.json").read_text())
    best = report["best"]
    assert best["f1"] >= 0.95
    assert len(report["settings"]) == 18 and "gpu_ms" in report["settings"][0]
    assert "best:" in out and "settings/s" in out
    # A direct stylize with the written pipeline scores the same.
    code, _, err = cli("stylize", tmp_path / "scene.exr", "-p", folder / "best.toml", "-o", tmp_path / "c.png",
                       "--output", f"edges={tmp_path / 'edges.exr'}")
    assert code == 0, err
    edges = OpenEXR.File(str(tmp_path / "edges.exr"), separate_channels=True).channels()["Y"].pixels
    direct = edge_scores(edges, truth, tolerance=1)
    assert (direct.precision, direct.recall, direct.f1) == (best["precision"], best["recall"], best["f1"])
    # Too low a threshold draws the slope; too high misses the 1.3x block.
    rows = {round(r["edges.depth_threshold"], 4): r for r in report["settings"] if r["edges.normal_threshold"] == 30}
    assert rows[0.01]["precision"] < 0.8 and rows[0.4]["recall"] < 0.8
    sheet = cv2.imread(str(folder / "contact_sheet.png"))
    assert sheet.shape[0] > 2 * SIZE[1] and sheet.shape[1] > 2 * SIZE[0]


def test_the_same_inputs_give_the_same_table(cli, tmp_path):
    synthetic_scene(tmp_path)
    assert _tune(cli, tmp_path, "a")[0] == 0
    assert _tune(cli, tmp_path, "b")[0] == 0
    assert (tmp_path / "a" / "results.csv").read_bytes() == (tmp_path / "b" / "results.csv").read_bytes()
    assert (tmp_path / "a" / "best.toml").read_bytes() == (tmp_path / "b" / "best.toml").read_bytes()
    rows = list(csv.reader((tmp_path / "a" / "results.csv").open()))
    assert rows[0] == ["setting", "edges.depth_threshold", "edges.normal_threshold", "precision", "recall", "f1",
                       "predicted_pixels", "reference_pixels"]


def test_progress_lines_when_not_a_terminal(cli, tmp_path):
    synthetic_scene(tmp_path)
    code, _, err = _tune(cli, tmp_path, "p")
    assert code == 0
    assert "npr-post: tune 1/18:" in err and "npr-post: tune 18/18:" in err


def test_mesh_input_scores_against_its_silhouette(cli, tmp_path):
    code, out, err = cli("tune", "spot", "--size", "120x100", "--azimuth", "215",
                         "--sweep", "edges.depth_threshold=0.05,0.1,0.2", "-o", tmp_path / "m")
    assert code == 0, err
    assert "scored against silhouette" in out
    report = json.loads((tmp_path / "m" / "results.json").read_text())
    assert report["reference"] == "silhouette" and report["best"]["f1"] > 0.7
    # Scored without the silhouette it is scored against (else it is found by construction):
    # a setting that draws no depth, crease or id line finds none of it.
    code, _, err = cli("tune", "spot", "--size", "120x100", "--azimuth", "215", "--set", "edges.normal_threshold=180",
                       "--set", "edges.id_edges=false", "--sweep", "edges.depth_threshold=0.05,100",
                       "-o", tmp_path / "n")
    assert code == 0, err
    settings = json.loads((tmp_path / "n" / "results.json").read_text())["settings"]
    assert settings[1]["predicted_pixels"] == 0 and settings[1]["recall"] == 0 and settings[1]["f1"] == 0
    assert settings[0]["f1"] > 0.7


def test_tune_scores_the_line_node_behind_a_clean_up(cli, tmp_path):
    """ink runs clean_strokes after sobel_edges: tune scores sobel_edges' own lines, with its
    widths (at 120x100 its 0.4-px lines, which the clean-up's level is low enough to keep)."""
    from npr_post.nodes import load_pipeline
    from npr_post.tools.tune import line_node

    assert line_node(load_pipeline("ink")) == "edges" and load_pipeline("ink").outputs["edges"].node == "clean"
    code, _, err = cli("tune", "spot", "-p", "ink", "--size", "120x100", "--azimuth", "215",
                       "--sweep", "edges.depth_threshold=0.05,0.1,0.2", "-o", tmp_path / "i")
    assert code == 0, err
    assert json.loads((tmp_path / "i" / "results.json").read_text())["best"]["f1"] > 0.8


def test_log_and_list_sweeps_and_ints(cli, tmp_path):
    from npr_post.nodes import load_pipeline
    from npr_post.tools.tune import _values, parse_sweeps

    pipeline = load_pipeline("comic")
    sweeps = parse_sweeps(["edges.depth_threshold=0.01:1:3:log", "edges.id_edges=true,false"], pipeline)
    assert sweeps[0].values == pytest.approx((0.01, 0.1, 1.0)) and sweeps[0].scale == "log"
    assert sweeps[1].values == (True, False)
    assert _values("2:6:3", "int") == ((2, 4, 6), "linear", None)  # whole-number parameters


def test_bad_sweeps_exit_2_before_any_gl(tmp_path):
    result = run_subprocess(
        "tune", "spot", "-o", tmp_path / "x",
        "--sweep", "edgez.depth_threshold=0.1:0.2:3",       # unknown node
        "--sweep", "edges.depth_treshold=0.1:0.2:3",        # unknown parameter
        "--sweep", "edges.softness=0.2:0.2:3",              # empty range
        "--sweep", "edges.line_width=4:1:3",                # reversed
        "--sweep", "edges.normal_threshold=100:300:3",      # outside [0, 180]
        "--sweep", "toon.ambient=0.1:0.5:0",                # N < 1
        "--sweep", "toon.levels=1:4:3",                     # 2.5 is not a whole number
        env={"NPR_POST_LIBEGL": "libnoegl.so.9"})
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 7 and all(line.startswith("npr-post: error: tune: ") for line in lines)
    text = result.stderr
    for fragment in ("did you mean 'edges'", "did you mean 'depth_threshold'", "empty", "reversed",
                     "outside [0, 180]", "at least 1", "non-whole"):
        assert fragment in text, fragment
    assert not (tmp_path / "x").exists()


def test_a_frame_pattern_is_a_usage_error_naming_one_frame(cli, tmp_path):
    """tune sweeps one frame: a sequence's pattern is a usage error (exit 2) that says so, not
    a missing file (exit 3)."""
    code, _, err = cli("tune", tmp_path / "gb.####.exr", "-o", tmp_path / "x", "--sweep",
                       "edges.depth_threshold=0.1:0.2:2")
    assert_one_line_error(code, err, 2, "give one frame's file")
    assert not (tmp_path / "x").exists()


def test_warnings_for_an_idle_parameter_an_edge_of_range_best_and_a_blank_reference(cli, tmp_path):
    synthetic_scene(tmp_path)
    common = ["tune", tmp_path / "scene.exr", "-p", "comic", "--set", "edges.line_width=12"]
    # softness moves the soft threshold symmetrically about it: no pixel crosses 0.5 here.
    code, _, err = cli(*common, "--reference", tmp_path / "truth.png", "--sweep", "edges.softness=0.1,0.2,0.3",
                       "--sweep", "edges.depth_threshold=0.2,0.3,0.4", "-o", tmp_path / "a")
    assert code == 0, err
    report = json.loads((tmp_path / "a" / "results.json").read_text())
    warnings = report["warnings"]
    assert any(w.startswith("sweeping edges.softness never changed the score") for w in warnings), warnings
    assert report["best"]["edges.softness"] == 0.1  # (a tie: the earliest setting, reproducibly)
    # 0.2 still finds the 1.5x block (ln 1.5 / 2 = 0.20), 0.3 and 0.4 do not: the best is at the end.
    assert any("edges.depth_threshold = 0.2 lies at the low end" in w for w in warnings), warnings
    assert all(f"npr-post: warning: {w}" in err for w in warnings)
    # A plateau at the end is no reason to widen. g_d is ln(1.3)/2 = 0.13 and ln(1.5)/2 = 0.20 at
    # the blocks, ln(1.05) = 0.049 on the slope: 0.07 and 0.09 find both blocks and not the slope
    # alike (the best, 0.07, at the low end, ties its neighbour), 0.25 finds neither.
    code, _, err = cli(*common, "--reference", tmp_path / "truth.png", "--sweep",
                       "edges.depth_threshold=0.07,0.09,0.25", "-o", tmp_path / "b")
    report = json.loads((tmp_path / "b" / "results.json").read_text())
    assert report["best"]["edges.depth_threshold"] == 0.07
    assert report["settings"][0]["f1"] == report["settings"][1]["f1"] > report["settings"][2]["f1"]
    assert report["warnings"] == []  # neither "never changed" nor "the low end"
    # A reference with no line pixel: every score is 0, and tune says so.
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((SIZE[1], SIZE[0]), 255, np.uint8))
    code, _, err = cli(*common, "--reference", tmp_path / "blank.png", "--sweep", "edges.depth_threshold=0.1,0.2",
                       "-o", tmp_path / "c")
    assert code == 0, err
    warnings = json.loads((tmp_path / "c" / "results.json").read_text())["warnings"]
    assert warnings and warnings[0].startswith("the reference") and "no line pixel" in warnings[0]
    assert "no line pixel" in err


def test_contact_sheet_tiles_show_the_subject_at_320_px(cli, tmp_path):
    code, _, err = cli("tune", "spot", "--size", "400x300", "--azimuth", "215",
                       "--sweep", "edges.depth_threshold=0.05,0.1", "-o", tmp_path / "m")
    assert code == 0, err
    sheet = cv2.imread(str(tmp_path / "m" / "contact_sheet.png"), cv2.IMREAD_GRAYSCALE)
    assert sheet.shape[1] == 2 * (320 + 6)  # two tiles side by side, 320 px each
    tile_height = sheet.shape[0] - (16 + 20) - 6  # one row of tiles: the caption (one sweep) and the gaps
    tile = sheet[3:3 + tile_height, 3:3 + 320]
    # Cropped to the subject: its lines reach close to the tile's left and right sides.
    dark_cols = np.nonzero((tile < 128).any(axis=0))[0]
    assert dark_cols.min() < 40 and dark_cols.max() > 280


def test_wide_lines_are_not_capped_against_the_1px_silhouette(cli, tmp_path):
    """Before half-width matching, a 6-wide (4.5 px at 360) line scored F1 0.74 against the 1-px
    silhouette where a 1-wide one scored 0.92: every pixel of it off the reference's centre
    counted as wrong."""
    code, _, err = cli("tune", "spot", "--size", "480x360", "--azimuth", "215",
                       "--sweep", "edges.line_width=1,6", "-o", tmp_path / "w")
    assert code == 0, err
    rows = {r["edges.line_width"]: r for r in json.loads((tmp_path / "w" / "results.json").read_text())["settings"]}
    assert rows[6.0]["f1"] > 0.9 and rows[6.0]["f1"] >= rows[1.0]["f1"] - 0.02
    assert rows[6.0]["precision_tolerance_px"] == 3 and rows[1.0]["precision_tolerance_px"] == 1


def test_a_step_and_a_crease_against_a_drawing_of_both_keep_the_crease(cli, tmp_path):
    """The synthetic blocks plus a 70° crease along a row: scored against a line drawing with
    both, the best setting keeps the crease (normal_threshold below 70°) at F1 ≥ 0.95."""
    width, height = SIZE
    g = random_gbuffer(width, height, seed=0, background_share=0.0)
    g.ndotl[:] = 0.5
    g.id[:] = 1.0
    g.depth[:] = 3.0
    blocks = np.zeros((height, width), np.uint8)
    blocks[10:40, 8:30] = 1
    g.depth[blocks > 0] *= 1.5
    half = np.radians(35.0)
    g.normal[:] = (0.0, np.sin(half), np.cos(half))
    g.normal[60:] = (0.0, -np.sin(half), np.cos(half))  # a crease between rows 59 and 60
    kernel = np.ones((3, 3), np.uint8)
    truth = cv2.dilate(blocks, kernel, borderType=cv2.BORDER_REPLICATE) != cv2.erode(blocks, kernel,
                                                                                      borderType=cv2.BORDER_REPLICATE)
    truth[59:61, :] = True
    write_gbuffer(g, tmp_path / "crease.exr")
    cv2.imwrite(str(tmp_path / "both.png"), np.where(truth, 0, 255).astype(np.uint8))
    code, out, err = cli("tune", tmp_path / "crease.exr", "-p", "comic", "--reference", tmp_path / "both.png",
                         "--set", "edges.line_width=12", "--sweep", "edges.depth_threshold=0.05,0.1,0.4",
                         "--sweep", "edges.normal_threshold=30,60,90", "-o", tmp_path / "t")
    assert code == 0, err
    best = json.loads((tmp_path / "t" / "results.json").read_text())["best"]
    assert best["f1"] >= 0.95 and best["edges.normal_threshold"] < 70, best
