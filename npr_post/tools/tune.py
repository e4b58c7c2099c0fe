"""`npr-post tune`: sweep edge parameters over one G-buffer and score every setting.

Sweeps (`--sweep node.param=…`) are parsed and checked with the pipeline, before
any GL work; every setting of their Cartesian product then runs the nodes that
feed the pipeline's `edges` output — on one context, over a G-buffer uploaded
once, with programs compiled once and parameter-free passes (the edge node's
gradients) computed once — and is scored against a reference line map with
precision, recall and F1 at a pixel tolerance.

References: `silhouette` (the geometric silhouette pass, 1 px wide for a mesh
input, the file's channel for an EXR; the default when there is one), a PNG line
drawing (dark or bright lines, see `load_reference_mask`), or `opencv` (the edge
node's own CPU twin with the same setting: agreement, not quality).
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import sys
import time
import tomllib
import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import tomli_w

from npr_post.tools.edge_metrics import edge_scores, half_width, line_threshold
from npr_post.core.budget import require
from npr_post.core.errors import InputError, UsageError
from npr_post.io.atomic import (atomic_output, check_not_input, remove_stale_temporaries, temporary_name,
                               write_batch)
from npr_post.gpu.textures import read_value
from npr_post.tools.inputs import CameraOptions, ExrOptions, input_path, load_input
from npr_post.tools.check_edges import twin_outputs, without_silhouette
from npr_post.graph.pipeline import SOURCE, Issue, Pipeline, PipelineError, Ref, suggest
from npr_post.graph.writer import pipeline_toml

log = logging.getLogger("npr_post")

SCORE_COLUMNS = ("precision", "recall", "f1", "predicted_pixels", "reference_pixels")


@dataclass(frozen=True)
class Sweep:
    node: str
    param: str
    values: tuple
    scale: str  # "linear", "log" or "list"

    @property
    def name(self) -> str:
        return f"{self.node}.{self.param}"


MAX_SETTINGS = 2_000  # default --max-settings: a sweep's Cartesian product (a thumbnail of up to 200 KB each)


def parse_sweeps(texts: list[str], pipeline: Pipeline, max_settings: int = MAX_SETTINGS) -> list[Sweep]:
    """Parse `node.param=LO:HI:N`, `LO:HI:N:log` and `a,b,c`; raise PipelineError listing every problem.

    Only nodes that feed the `edges` output can be swept (nothing else changes the score),
    and the product of the sweeps may hold at most `max_settings` settings."""
    issues: list[Issue] = []
    scored = set(pipeline.only(["edges"]).nodes) if "edges" in pipeline.outputs else set()
    sweeps: list[Sweep] = []
    seen: set[str] = set()
    if not texts:
        issues.append(Issue("bad-sweep", "no --sweep given (e.g. --sweep edges.depth_threshold=0.02:0.3:8)"))
    for text in texts:
        target, sep, spec = text.partition("=")
        node_name, dot, param_name = target.strip().partition(".")
        where = f"--sweep '{text}'"
        if not sep or not dot or not param_name or not spec.strip():
            issues.append(Issue("bad-sweep", f"{where}: expected node.param=LO:HI:N, LO:HI:N:log or a,b,c"))
            continue
        node = pipeline.nodes.get(node_name)
        if node is None:
            issues.append(Issue("unknown-node", f"{where}: no node '{node_name}'{suggest(node_name, pipeline.nodes)}"
                                f" (nodes: {', '.join(pipeline.nodes)})"))
            continue
        param = node.type.param(param_name)
        if param is None:
            names = [p.name for p in node.type.params]
            issues.append(Issue("unknown-param", f"{where}: '{node.type.name}' has no parameter '{param_name}'"
                                f"{suggest(param_name, names)}", node_name, param_name))
            continue
        if target in seen:
            issues.append(Issue("bad-sweep", f"{where}: {target} is swept twice", node_name, param_name))
            continue
        seen.add(target)
        if param.kind == "ramp":
            issues.append(Issue("bad-sweep", f"{where}: a colour ramp cannot be swept; sweep a number, a whole "
                                "number or a switch", node_name, param_name))
            continue
        values, scale, problem = _values(spec.strip(), param.kind)
        if problem:
            issues.append(Issue("bad-sweep", f"{where}: {problem}", node_name, param_name))
            continue
        bad = [v for v in values if param.check(v)]
        if bad:
            issues.append(Issue("out-of-range", f"{where}: {', '.join(_show(v) for v in bad)} outside "
                                f"{param.describe_range()} for {param_name}", node_name, param_name))
            continue
        if node_name not in scored:
            issues.append(Issue("bad-sweep", f"{where}: node '{node_name}' does not feed the 'edges' output, so "
                                "no setting of it changes the score; sweep a node that does "
                                f"({', '.join(sorted(scored)) or 'none'})", node_name, param_name))
            continue
        sweeps.append(Sweep(node_name, param_name, tuple(param.normalise(v) for v in values), scale))
    total = math.prod(len(s.values) for s in sweeps)
    if not issues:  # a thumbnail (at most 320 x 640, 8-bit) and a table row per setting
        require(total * (THUMBNAIL_WIDTH * MAX_THUMBNAIL_HEIGHT + 1024), f"a sweep of {total:,} settings",
                "sweep fewer values, or raise --max-memory", UsageError)
    if not issues and total > max_settings:
        issues.append(Issue("too-many-settings", f"the sweeps make {total:,} settings, over --max-settings "
                            f"{max_settings:,}; sweep fewer values or raise --max-settings"))
    if issues:
        raise PipelineError("tune", issues)
    return sweeps


def _values(spec: str, kind: str):
    """(values, scale, problem) of one sweep specification."""
    parts = spec.split(":")
    if len(parts) in (3, 4):
        if len(parts) == 4 and parts[3].strip().lower() != "log":
            return (), "", f"the fourth field must be 'log', got '{parts[3]}'"
        try:
            low, high = float(parts[0]), float(parts[1])
            count = int(parts[2])
        except ValueError:
            return (), "", "LO and HI must be numbers and N a whole number"
        if count < 1:
            return (), "", f"N must be at least 1, got {count}"
        if count > 100_000:
            return (), "", f"N = {count} values is too many for one sweep (at most 100000)"
        if not (math.isfinite(low) and math.isfinite(high)):
            return (), "", "LO and HI must be finite"
        if high < low:
            return (), "", f"the range is reversed ({_show(low)} > {_show(high)})"
        if count > 1 and high == low:
            return (), "", f"the range {_show(low)}:{_show(high)} is empty but N = {count}"
        log = len(parts) == 4
        if log and low <= 0:
            return (), "", "a log range needs LO > 0"
        if count == 1:
            values = [low]
        elif log:
            values = list(np.geomspace(low, high, count))
        else:
            values = list(np.linspace(low, high, count))
        values = [float(round(v, 12)) for v in values]
        if kind == "int":
            if any(abs(v - round(v)) > 1e-9 for v in values):
                return (), "", f"the range gives non-whole values for a whole-number parameter: {values}"
            values = [int(round(v)) for v in values]
        return tuple(values), "log" if log else "linear", None
    try:
        values = tomllib.loads(f"v = [{spec}]")["v"]
    except tomllib.TOMLDecodeError:
        return (), "", f"'{spec}' is neither LO:HI:N[:log] nor a list of values a,b,c"
    if not values:
        return (), "", "the list of values is empty"
    return tuple(values), "list", None


def _show(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def line_node(pipeline: Pipeline) -> str | None:
    """The line-drawing node behind the `edges` output (one that declares its line widths,
    NodeType.line_widths), through nodes that only clean its lines (clean_strokes); None when
    there is none."""
    name, seen = pipeline.outputs["edges"].node, set()
    while name != SOURCE and name not in seen:
        seen.add(name)
        spec = pipeline.nodes[name]
        if spec.type.line_widths is not None:
            return name
        upstream = spec.inputs.get("lines")
        if upstream is None:
            return None
        name = upstream.node
    return None


def edges_pipeline(pipeline: Pipeline, drop_silhouette: bool) -> Pipeline:
    """The nodes that feed the `edges` output, alone, cut at the line node (its lines are what
    a threshold sweep changes; clean_strokes after it only drops specks); optionally without
    the silhouette (scored against the silhouette itself, it would match by construction)."""
    if "edges" not in pipeline.outputs:
        raise UsageError(f"pipeline '{pipeline.name}' has no 'edges' output to tune "
                         f"(it has: {', '.join(pipeline.outputs)})")
    node = line_node(pipeline)
    if node is not None:
        pipeline = replace(pipeline, outputs={**pipeline.outputs, "edges": Ref(node, "edges")})
    scored = pipeline.only(["edges"])
    if drop_silhouette:
        scored = replace(scored, nodes={n: without_silhouette(s) for n, s in scored.nodes.items()})
    return scored


def with_setting(pipeline: Pipeline, sweeps: list[Sweep], setting: tuple) -> Pipeline:
    nodes = {name: replace(spec, params=dict(spec.params)) for name, spec in pipeline.nodes.items()}
    for sweep, value in zip(sweeps, setting):
        nodes[sweep.node].params[sweep.param] = value
    return replace(pipeline, nodes=nodes)


def load_reference_mask(path: Path, size: tuple[int, int]) -> np.ndarray:
    """A line drawing as coverage in [0, 1]: its alpha if it has one, else its grey
    level, inverted when the image is mostly bright (dark lines on paper)."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"reference '{path}' is not a readable image")
    full = float(np.iinfo(image.dtype).max) if np.issubdtype(image.dtype, np.integer) else 1.0
    if image.ndim == 3 and image.shape[2] == 4 and image[..., 3].min() < full:
        mask = image[..., 3].astype(np.float32) / full
    else:
        grey = image if image.ndim == 2 else cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2GRAY)
        mask = grey.astype(np.float32) / full
        if mask.mean() > 0.5:
            mask = 1 - mask
    if (mask.shape[1], mask.shape[0]) != tuple(size):
        raise InputError(f"reference '{path}' is {mask.shape[1]}x{mask.shape[0]}, the G-buffer is "
                         f"{size[0]}x{size[1]}")
    return mask


REFERENCES = ("silhouette", "silhouette+creases", "opencv")  # or the path of a PNG line drawing
SILHOUETTES = ("silhouette", "silhouette+creases")  # drawn 1 px wide by the silhouette pass


def check_reference(requested: str | None) -> None:
    """Before any work: a named reference must be one of REFERENCES or an existing file."""
    if requested not in (None, *REFERENCES) and not Path(requested).is_file():
        raise InputError(f"reference '{requested}' does not exist (use silhouette, silhouette+creases, opencv or "
                         "a PNG file)")


def reference_silhouette_width(requested: str | None) -> str | None:
    """The silhouette references are the geometric silhouette drawn 1 px wide (a mesh input
    renders it so); other references leave the width to the pipeline."""
    return "1px" if (requested or "silhouette") in SILHOUETTES else None


def choose_reference(requested: str | None, gpu, source: Path, mesh=None,
                     crease_angle: float | None = None) -> tuple[str | np.ndarray, str, bool]:
    """(target, name, drop_silhouette) for run_sweeps.

    Default: the input's silhouette channel; without one, the OpenCV twin with a warning
    (an explicit `silhouette` is then an error). The silhouette is left out of the scored
    edges when it is the reference, which they would otherwise match by construction.
    `silhouette+creases` adds the mesh's visible crease edges (tools/crease_reference.py),
    faces more than `crease_angle` degrees apart: it needs the mesh."""
    reference = requested or "silhouette"
    gpu.complete()  # its roles are read back here
    if reference == "silhouette+creases":
        if mesh is None or "silhouette" not in gpu.roles:
            raise InputError(f"--reference silhouette+creases needs a mesh input: '{source}' holds no dihedral "
                             "angles (use silhouette, opencv or a PNG line drawing)")
        from npr_post.tools.crease_reference import DEFAULT_ANGLE, crease_segments, draw_visible_creases

        segments = crease_segments(mesh.positions, mesh.faces, DEFAULT_ANGLE if crease_angle is None else crease_angle)
        creases = draw_visible_creases(segments, gpu.world_to_camera, gpu.world_to_ndc,
                                       read_value(gpu.roles["depth"], "float"),
                                       read_value(gpu.roles["coverage"], "float"))
        return np.maximum(read_value(gpu.roles["silhouette"], "float"), creases), reference, True
    if reference == "silhouette":
        if "silhouette" in gpu.roles:
            return read_value(gpu.roles["silhouette"], "float"), "silhouette", True
        if requested:
            raise InputError(f"'{source}' has no silhouette channel to use as the reference")
        log.warning("warning: '%s' has no silhouette channel: scoring against the OpenCV twin instead", source)
        reference = "opencv"
    if reference == "opencv":
        return "opencv", "opencv", False
    return load_reference_mask(Path(reference), gpu.size), reference, False


class Progress:
    """A bar on a terminal; plain lines otherwise."""

    def __init__(self, total: int, stream=None):
        self.total, self.stream = total, stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, done: int, label: str) -> None:
        if self.tty:
            filled = int(30 * done / self.total)
            self.stream.write(f"\rtune [{'#' * filled}{'.' * (30 - filled)}] {done}/{self.total} {label[:40]:<40}")
            if done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(f"npr-post: tune {done}/{self.total}: {label}\n")
        self.stream.flush()


@dataclass
class TuneResult:
    sweeps: list[Sweep]
    rows: list[dict]  # one per setting, in sweep order
    best: int  # index into rows
    thumbnails: list[np.ndarray]
    seconds: float
    reference_name: str


THUMBNAIL_WIDTH = 320  # pixels: a contact-sheet tile, the subject's bounding box scaled to it
MAX_THUMBNAIL_HEIGHT = 640


def subject_box(coverage: np.ndarray, margin: float = 0.05) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1): the covered pixels' bounding box grown by `margin` of its size on each
    side, within the image; None where nothing is covered."""
    rows, cols = np.nonzero(coverage > 0)
    if rows.size == 0:
        return None
    height, width = coverage.shape
    pad_x = max(2, round(margin * (cols.max() - cols.min() + 1)))
    pad_y = max(2, round(margin * (rows.max() - rows.min() + 1)))
    return (max(0, int(cols.min()) - pad_x), max(0, int(rows.min()) - pad_y),
            min(width, int(cols.max()) + 1 + pad_x), min(height, int(rows.max()) + 1 + pad_y))


def run_sweeps(stylizer, pipeline: Pipeline, gpu, sweeps: list[Sweep], reference: str | np.ndarray,
               reference_name: str, tolerance: int = 1, drop_silhouette: bool = False,
               progress: Progress | None = None, thumbnail_width: int = THUMBNAIL_WIDTH,
               subject: tuple[int, int, int, int] | None = None) -> TuneResult:
    """Score every setting; `reference` is a coverage array, or 'opencv' for the CPU twin.

    drop_silhouette: score the edges without the silhouette merged in (when the reference
    is the silhouette, which would otherwise match by construction).
    subject: (x0, y0, x1, y1), the part of the image the contact sheet shows (the subject's
    bounding box); None: all of it. Thumbnails are `thumbnail_width` wide whatever its size.
    """
    import cv2

    scored = edges_pipeline(pipeline, drop_silhouette)
    settings = list(itertools.product(*(s.values for s in sweeps)))
    rows, thumbnails = [], []
    x0, y0, x1, y1 = subject or (0, 0, gpu.size[0], gpu.size[1])
    scale = thumbnail_width / (x1 - x0)
    thumb_size = (thumbnail_width, max(1, min(round((y1 - y0) * scale), MAX_THUMBNAIL_HEIGHT)))
    shrink = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    start = time.perf_counter()
    with stylizer.executor.reusing_parameter_free_passes():
        for index, setting in enumerate(settings):
            t0 = time.perf_counter()
            candidate = with_setting(scored, sweeps, setting)
            edges = stylizer.run(candidate, gpu, names={"edges"})["edges"]
            gpu_ms = (time.perf_counter() - t0) * 1e3
            target = reference if not isinstance(reference, str) else _twin_edges(candidate, gpu)
            edge_node = candidate.nodes[candidate.outputs["edges"].node]
            # A pixel of a line W px wide drawn over a 1-px reference line is on it when within
            # W/2 of its centre: precision takes that tolerance, so widening does not cap the
            # score; recall keeps the one asked (a wide line covers its reference centre anyway,
            # and a wider tolerance there would favour wide lines). The OpenCV twin draws the
            # candidate's own widths, so against it both keep the tolerance asked.
            within = tolerance if isinstance(reference, str) else max(tolerance, half_width(edge_node, gpu.size[1]))
            scores = edge_scores(edges, target, tolerance, line_threshold(edge_node, gpu.size[1]),
                                 precision_tolerance=within)
            rows.append({"setting": index, **{s.name: v for s, v in zip(sweeps, setting)},
                         "precision": scores.precision, "recall": scores.recall, "f1": scores.f1,
                         "precision_tolerance_px": within,
                         "predicted_pixels": scores.predicted, "reference_pixels": scores.reference,
                         "gpu_ms": round(gpu_ms, 3), "total_ms": round((time.perf_counter() - t0) * 1e3, 3)})
            # Kept as the contact sheet draws it, 8-bit dark lines on white: a quarter of float32.
            small = cv2.resize(np.ascontiguousarray(edges[y0:y1, x0:x1]), thumb_size, interpolation=shrink)
            thumbnails.append((255 * (1 - np.clip(small, 0, 1))).astype(np.uint8))
            if progress:
                progress.update(index + 1, " ".join(f"{s.param}={_show(v)}" for s, v in zip(sweeps, setting))
                                + f" f1={scores.f1:.3f}")
    seconds = time.perf_counter() - start
    # Best: highest F1; ties go to the earliest setting, so the choice is reproducible.
    best = max(range(len(rows)), key=lambda i: (round(rows[i]["f1"], 12), -i))
    return TuneResult(sweeps, rows, best, thumbnails, seconds, reference_name)


def findings(result: TuneResult) -> list[str]:
    """What a user should know about a sweep beyond its best setting, one line each: a blank
    reference (every score 0), a swept parameter that never changed the score, and a best
    value at the end of a swept range (the optimum may lie beyond it)."""
    said = []
    if all(row["reference_pixels"] == 0 for row in result.rows):
        said.append(f"the reference ({result.reference_name}) has no line pixel: every setting scores 0; "
                    "choose another --reference")
        return said
    best = result.rows[result.best]
    for index, sweep in enumerate(result.sweeps):
        others = [s.name for s in result.sweeps if s is not sweep]
        groups: dict[tuple, set] = {}
        for row in result.rows:
            key = tuple(_hashable(row[name]) for name in others)
            groups.setdefault(key, set()).add((row["precision"], row["recall"], row["f1"]))
        if all(len(scores) == 1 for scores in groups.values()):
            said.append(f"sweeping {sweep.name} never changed the score: over these values it does not move a "
                        "scored line pixel (a pixel counts when covered at least half as much as its line's core)")
            continue
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in sweep.values)
        if numeric and len(sweep.values) >= 3 and best[sweep.name] in (min(sweep.values), max(sweep.values)):
            # Only when the score really climbs toward that end: a plateau is no reason to widen.
            line = sorted((r for r in result.rows
                           if all(_hashable(r[n]) == _hashable(best[n]) for n in others)), key=lambda r: r[sweep.name])
            end = line[0] if best[sweep.name] == min(sweep.values) else line[-1]
            inner = line[1] if end is line[0] else line[-2]
            if end["f1"] > inner["f1"]:
                side = "low" if end is line[0] else "high"
                said.append(f"the best {sweep.name} = {_show(best[sweep.name])} lies at the {side} end of the sweep: "
                            "widen it")
    return said


def _hashable(value):
    return tuple(value) if isinstance(value, list) else value


def _twin_edges(pipeline: Pipeline, gpu) -> np.ndarray:
    return twin_outputs(pipeline.nodes[pipeline.outputs["edges"].node], gpu)["edges"]


# --- writing the results --------------------------------------------------------------

def results_csv(result: TuneResult) -> str:
    """The table without timings: two runs on the same inputs give the same bytes."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["setting", *(s.name for s in result.sweeps), *SCORE_COLUMNS])
    for row in result.rows:
        writer.writerow([row["setting"], *(_csv_value(row[s.name]) for s in result.sweeps),
                         f"{row['precision']:.6f}", f"{row['recall']:.6f}", f"{row['f1']:.6f}",
                         row["predicted_pixels"], row["reference_pixels"]])
    return out.getvalue()


def _csv_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.10g}"
    if isinstance(value, tuple):
        return "[" + ", ".join(_csv_value(v) for v in value) + "]"
    return str(value)


def _toml(value) -> str:
    """One value as TOML, for the comment line of best.toml."""
    return tomli_w.dumps({"v": list(value) if isinstance(value, tuple) else value})[4:].strip()


def contact_sheet(result: TuneResult) -> np.ndarray:
    """A grid of the edge maps (dark lines on white), each captioned with its values and F1.

    Two sweeps: rows follow the first, columns the second; otherwise a near-square grid."""
    import cv2

    count = len(result.rows)
    if len(result.sweeps) == 2:
        rows, cols = len(result.sweeps[0].values), len(result.sweeps[1].values)
    else:
        cols = math.ceil(math.sqrt(count))
        rows = math.ceil(count / cols)
    th, tw = result.thumbnails[0].shape
    caption = 16 * len(result.sweeps) + 20
    sheet = np.full((rows * (th + caption + 6), cols * (tw + 6)), 255, np.uint8)
    for index, (row, thumb) in enumerate(zip(result.rows, result.thumbnails)):
        r, c = divmod(index, cols)
        y, x = r * (th + caption + 6) + 3, c * (tw + 6) + 3
        sheet[y:y + th, x:x + tw] = thumb
        text = [f"{s.param}={_show(row[s.name])}" for s in result.sweeps] + [f"F1 {row['f1']:.3f}"]
        for line, label in enumerate(text):
            cv2.putText(sheet, label, (x + 2, y + th + 14 + 16 * line), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                        0, 1, cv2.LINE_AA)
        if index == result.best:
            cv2.rectangle(sheet, (x - 2, y - 2), (x + tw + 1, y + th + caption), 0, 2)
    return sheet


def score_plot(result: TuneResult) -> bytes:
    """PNG bytes: precision, recall and F1 against each swept parameter (the best over the
    other sweeps at each value)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    figure, axes = plt.subplots(1, len(result.sweeps), figsize=(4.2 * len(result.sweeps), 3.4), squeeze=False)
    for axis, sweep in zip(axes[0], result.sweeps):
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in sweep.values)
        positions = list(sweep.values) if numeric else list(range(len(sweep.values)))
        for metric in ("precision", "recall", "f1"):
            best_rows = [max((r for r in result.rows if r[sweep.name] == value), key=lambda r: r["f1"])
                         for value in sweep.values]
            axis.plot(positions, [r[metric] for r in best_rows], marker="o", label=metric,
                      linewidth=2.2 if metric == "f1" else 1.0)
        if sweep.scale == "log":
            axis.set_xscale("log")
            # The swept values themselves as ticks, no minor-tick labels: matplotlib's own
            # log labels (1e-2 with minor labels between) overlap at a few values a decade.
            axis.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
            shown = list(sweep.values)[::max(1, math.ceil(len(sweep.values) / 8))]
            axis.set_xticks(shown, [f"{v:.3g}" for v in shown], rotation=45 if len(shown) > 4 else 0)
        if not numeric:
            axis.set_xticks(positions, [_show(v) for v in sweep.values])
        axis.set_xlabel(sweep.name)
        axis.set_ylim(0, 1.02)
        axis.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"score vs {result.reference_name}")
    axes[0][0].legend(loc="lower left")
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    plt.close(figure)
    return buffer.getvalue()


def write_results(folder: Path, result: TuneResult, pipeline: Pipeline, meta: dict, inputs=()) -> dict[str, Path]:
    """results.csv, results.json, contact_sheet.png, score_plot.png and best.toml in `folder`."""
    import cv2

    if folder.exists() and not folder.is_dir():
        raise UsageError(f"-o '{folder}' exists and is not a folder")
    best_row = result.rows[result.best]
    best_setting = tuple(best_row[s.name] for s in result.sweeps)
    best_pipeline = with_setting(pipeline, result.sweeps, best_setting)
    settings = ", ".join(f"{s.name}={_toml(v)}" for s, v in zip(result.sweeps, best_setting))
    comment = (f"Written by npr-post tune: the best of {len(result.rows)} settings by F1 against "
               f"{result.reference_name}\n(f1 {best_row['f1']:.6f}, precision {best_row['precision']:.6f}, "
               f"recall {best_row['recall']:.6f}): {settings}")
    payload = {**meta, "sweeps": [{"name": s.name, "scale": s.scale, "values": list(s.values)} for s in result.sweeps],
               "settings": result.rows, "best": best_row, "warnings": findings(result),
               "seconds": round(result.seconds, 3),
               "settings_per_second": round(len(result.rows) / result.seconds, 3) if result.seconds else None}
    ok, sheet = cv2.imencode(".png", contact_sheet(result))
    files = {
        "results.csv": results_csv(result).encode(),
        "results.json": (json.dumps(payload, indent=2, default=list) + "\n").encode(),
        "contact_sheet.png": sheet.tobytes(),
        "score_plot.png": score_plot(result),
        "best.toml": pipeline_toml(best_pipeline, comment).encode(),
    }
    if not folder.exists():  # a new folder is built beside its final name and renamed into place
        return _write_new_folder(folder, files)
    with write_batch():  # in an existing folder, the five files are replaced together, or none
        for name, data in files.items():
            with atomic_output(folder / name, inputs) as temp:
                temp.write_bytes(data)
    return {name: folder / name for name in files}


def _write_new_folder(folder: Path, files: dict[str, bytes]) -> dict[str, Path]:
    parent = folder.parent if str(folder.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot make '{parent}': {exc.strerror or exc}") from exc
    remove_stale_temporaries(parent)
    building = temporary_name(parent)
    try:
        building.mkdir()
        for name, data in files.items():
            (building / name).write_bytes(data)
        os.rename(building, folder)
    except OSError as exc:
        raise UsageError(f"cannot write '{folder}': {exc.strerror or exc}") from exc
    finally:
        if building.exists():
            for child in building.iterdir():
                child.unlink()
            building.rmdir()
    return {name: folder / name for name in files}


RESULT_FILES = ("results.csv", "results.json", "contact_sheet.png", "score_plot.png", "best.toml")


def check_results_folder(folder: Path, inputs) -> None:
    """Before any work: the folder can be made or written, and no result file would land on
    an input (`-p DIR/best.toml`, `--reference DIR/score_plot.png`)."""
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"-o '{folder}' exists and is not a folder")
    parent = folder if folder.exists() else folder.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write the results in '{folder}': '{parent}' is not writable")
    for name in RESULT_FILES:
        check_not_input(folder / name, [p for p in inputs if Path(p).exists()])


@dataclass
class TuneOutcome:
    result: TuneResult
    written: dict[str, Path]
    source: Path


def tune_input(input_text: str, pipeline: Pipeline, sweeps: list[Sweep], folder: Path,
               camera: CameraOptions = CameraOptions(), exr: ExrOptions = ExrOptions(),
               reference: str | None = None, tolerance: int = 1, fuse: bool = True) -> TuneOutcome:
    """Load INPUT, choose the reference, sweep, and write the results folder."""
    check_reference(reference)
    source, _ = input_path(input_text)
    check_results_folder(folder, [source, Path(pipeline.source)]
                         + ([Path(reference)] if reference not in (None, *REFERENCES) else []))
    # One sample per pixel: references and the CPU twin read the G-buffer at the output size.
    loaded = load_input(input_text, pipeline, replace(camera, samples=1), exr,
                        silhouette_width=reference_silhouette_width(reference),
                        fuse=fuse)
    with loaded.gpu:
        target, name, drop_silhouette = choose_reference(reference, loaded.gpu, loaded.source, loaded.mesh,
                                                         camera.crease_angle)
        progress = Progress(math.prod(len(s.values) for s in sweeps))
        subject = subject_box(loaded.stylizer.coverage(loaded.gpu))
        result = run_sweeps(loaded.stylizer, pipeline, loaded.gpu, sweeps, target, name, tolerance,
                            drop_silhouette, progress, subject=subject)
        size = list(loaded.gpu.size)
    for line in findings(result):
        log.warning("warning: %s", line)
    meta = {"input": str(loaded.source), "pipeline": pipeline.name, "reference": name,
            "tolerance_px": tolerance, "size": size}
    inputs = [loaded.source, Path(pipeline.source)] + ([Path(name)] if name not in REFERENCES else [])
    written = write_results(folder, result, pipeline, meta, inputs=[p for p in inputs if p.exists()])
    return TuneOutcome(result, written, loaded.source)
