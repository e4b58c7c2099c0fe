"""The `npr-post` command line (SPEC §4).

Every failure ends as one line on stderr, `npr-post: error: …`, and an exit code:
0 success, 1 some items of a batch failed, 2 usage, 3 bad input data,
4 no usable OpenGL context. `--debug` shows tracebacks and the GL driver.
"""

from __future__ import annotations

import os

# One BLAS thread, unless the caller chose: npr_post's matrix products are small ones over big
# arrays, which OpenBLAS's threads barely speed up, and those threads then spin for a while,
# taking the cores from llvmpipe's next pass (the gradients' pass of a 1M-triangle frame took
# 42 → 67 ms after one, hand-timed). Set before numpy loads OpenBLAS; pool workers inherit it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import atexit
import json
import math
import logging
import signal
import sys
import threading
import traceback
import warnings
from pathlib import Path

import moderngl

from npr_post.core.allocator import keep_freed_memory
from npr_post.core import budget
from npr_post.core.console import ConsoleHandler
from npr_post.core.camera import DEFAULT_AZIMUTH, DEFAULT_ELEVATION, DEFAULT_FOV, DEFAULT_SIZE, PROJECTIONS
from npr_post.core.errors import BatchFailed, GLContextError, NprError, UsageError, first_line
from npr_post.core.frames import FramePattern, Ramp, is_sequence
from npr_post.core.units import DEFAULT_LINE_WIDTH
from npr_post.core.version import __version__
from npr_post.graph.pipeline import PipelineError, bundled_pipelines
from npr_post.graph.writer import pipeline_hash, pipeline_toml
from npr_post.gpu.context import describe, get_context, release_context
from npr_post.io.exr import DEPTH_CONVENTIONS, MAX_MEGAPIXELS, NORMAL_SPACES
from npr_post.io.gbuffer_file import COMPRESSIONS, read_camera
from npr_post.nodes import REGISTRY, load_pipeline
from npr_post.tools import tune as tune_tool
from npr_post.tools.inputs import DEFAULT_SAMPLES, MAX_SAMPLES, CameraOptions, ExrOptions, FileCamera, parse_mapping
from npr_post.tools.inspect import inspect_file, report_lines
from npr_post.tools.render import render
from npr_post.tools.stylize import output_targets, stylize

log = logging.getLogger("npr_post")


class _Parser(argparse.ArgumentParser):
    """argparse that raises UsageError (one line, exit 2) instead of printing usage."""

    def error(self, message):
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH such as 1024x768, got '{text}'") from None
    if width < 1 or height < 1:
        raise argparse.ArgumentTypeError(f"width and height must be positive, got '{text}'")
    return width, height


def _light(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z such as 1,1,1, got '{text}'")
    if not all(math.isfinite(v) for v in values) or not any(values):
        raise argparse.ArgumentTypeError(f"must be a finite, non-zero direction, got '{text}'")
    return values


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got '{text}'")
    return value


def _degrees(text: str) -> float:
    value = _number(text)
    if abs(value) > 1e6:
        raise argparse.ArgumentTypeError(f"must be within ±1e6 degrees, got '{text}'")
    return value


def _ramp(parse_one):
    """An argparse type for a value or a sequence range `A:B` (SPEC §4 turntables): a Ramp."""
    def parse(text: str) -> Ramp:
        halves = text.split(":")
        if len(halves) > 2 or not all(halves):
            raise argparse.ArgumentTypeError(f"expected a value or a range A:B, got '{text}'")
        values = [parse_one(half) for half in halves]
        values = [v if isinstance(v, tuple) else (v,) for v in values]
        return Ramp(values[0], values[-1])
    return parse


def _path(text: str) -> str:
    """A file or folder argument: not empty (Path('') is '.', the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path; give a file name")
    return text


def _positive(text: str) -> float:
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be greater than 0, got '{text}'")
    return value


MAX_DISTANCE = 1e4  # bounding-sphere radii: beyond it float32 depth cannot tell the surface apart


def _distance(text: str) -> float:
    value = _positive(text)
    if not 1e-3 <= value <= MAX_DISTANCE:
        raise argparse.ArgumentTypeError(f"must be between 0.001 and {MAX_DISTANCE:g} radii, got '{text}'")
    return value


def _line_width(text: str) -> str:
    """W (× height / 480) up to MAX_RELATIVE_WIDTH, or Npx up to MAX_PIXEL_WIDTH."""
    spec = text.strip().lower()
    absolute = spec.endswith("px")
    value = _number(spec[:-2] if absolute else spec)
    limit = MAX_PIXEL_WIDTH if absolute else MAX_RELATIVE_WIDTH
    if not 0 <= value <= limit:
        raise argparse.ArgumentTypeError(f"must be between 0 and {limit:g}{'px' if absolute else ''}, got '{text}'")
    return text


MAX_RELATIVE_WIDTH = 32.0  # 72 px at 1080p
MAX_PIXEL_WIDTH = 128.0


def _memory(text: str) -> int:
    try:
        return budget.parse_size(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a size such as 4G or 512M, got '{text}'") from None


def _angle(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected degrees, got '{text}'") from None
    if not 0 <= value <= 180:
        raise argparse.ArgumentTypeError(f"must be between 0 and 180 degrees, got '{text}'")
    return value


def _int_in(low: int, high: int | None, unit: str = ""):
    """An argparse type: a whole number in [low, high] (high None: no upper bound)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number{unit}, got '{text}'") from None
        if value < low or (high is not None and value > high):
            bound = f"at least {low}" if high is None else f"between {low} and {high}"
            raise argparse.ArgumentTypeError(f"must be {bound}{unit}, got '{text}'")
        return value
    return parse


_samples = _int_in(1, MAX_SAMPLES)
_count = _int_in(1, None)
_tolerance = _int_in(0, 64, " pixels")


def _fov(text: str) -> float:
    value = _positive(text)
    if not 0.01 <= value < 180:
        raise argparse.ArgumentTypeError(f"must be between 0.01 and 180 degrees, got '{text}'")
    return value


def _camera_flags() -> argparse.ArgumentParser:
    def point(text: str) -> tuple[float, float, float]:  # --look-at: any finite world point
        values = tuple(_number(part) for part in text.split(","))
        if len(values) != 3:
            raise argparse.ArgumentTypeError(f"expected X,Y,Z such as 0,1.5,0, got '{text}'")
        if max(abs(v) for v in values) > MAX_COORDINATE:
            raise argparse.ArgumentTypeError(f"must be within ±{MAX_COORDINATE:g}, got '{text}'")
        return values

    def extent(text: str) -> float:  # --ortho-height: world units
        value = _positive(text)
        if value > MAX_COORDINATE:
            raise argparse.ArgumentTypeError(f"must be at most {MAX_COORDINATE:g}, got '{text}'")
        return value

    flags = argparse.ArgumentParser(add_help=False)
    group = flags.add_argument_group("mesh inputs: camera, light, normals")
    # Defaults of None here are filled in by _camera_options, which also refuses an orbit flag
    # given together with --camera-from.
    group.add_argument("--size", type=_size, default=None, metavar="WxH",
                       help=f"image size in pixels (default {DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}, or the display "
                            "window of --camera-from's file)")
    group.add_argument("--azimuth", type=_ramp(_degrees), default=None, metavar="DEG",
                       help=f"orbit angle around the up axis; 0 looks at the model's +Z side (-Y for --up 0,0,1) "
                            f"(default {DEFAULT_AZIMUTH:g}); A:B with --frames: a turntable, frame k of n at k/n "
                            "(a range starting below 0 needs the = form: --azimuth=-180:180)")
    group.add_argument("--elevation", type=_ramp(_degrees), default=None, metavar="DEG",
                       help=f"orbit angle above the horizon, toward --up (default {DEFAULT_ELEVATION:g}); A:B with "
                            "--frames: a range")
    group.add_argument("--distance", type=_distance, default=None, metavar="D",
                       help="camera distance in bounding-sphere radii (default: the mesh's bounding sphere "
                            "touches the narrower side of the image)")
    group.add_argument("--fov", type=_fov, default=None, metavar="DEG",
                       help=f"vertical field of view, perspective (default {DEFAULT_FOV:g})")
    group.add_argument("--projection", choices=PROJECTIONS, default=None,
                       help="perspective or orthographic (default perspective)")
    group.add_argument("--ortho-height", type=extent, default=None, metavar="H",
                       help="orthographic only: the height of the view in world units (default: the bounding "
                            "sphere touches the narrower side of the image)")
    group.add_argument("--look-at", type=point, default=None, metavar="X,Y,Z",
                       help="world point the camera looks at and orbits around (default: the mesh's "
                            "bounding-sphere centre)")
    group.add_argument("--up", type=_light, default=None, metavar="X,Y,Z",
                       help="world direction that is up in the image; the orbit turns around it (default 0,1,0)")
    group.add_argument("--camera-from", default=None, metavar="FILE.exr", type=_path,
                       help="use the camera of a G-buffer EXR (ours or another tool's worldToCamera/worldToNDC), "
                            "so the mesh lands on the same pixels; the size defaults to the file's")
    group.add_argument("--crease-angle", type=_angle, default=None, metavar="DEG",
                       help="for meshes without normals: faces meeting at more than DEG degrees keep apart "
                            "normals, so hard edges stay sharp (default: smooth everywhere)")
    group.add_argument("--silhouette-width", type=_line_width, default=DEFAULT_LINE_WIDTH, metavar="W",
                       help=f"silhouette line width: W x height / 480 pixels (Freestyle's convention), or Npx "
                            f"(default {DEFAULT_LINE_WIDTH})")
    group.add_argument("--light", type=_ramp(_light), default=None, metavar="X,Y,Z",
                       help="camera-space direction toward the light (default 1,1,1: up, right, front); "
                            "on an EXR input it re-lights: N·L is recomputed from the normals; "
                            "X,Y,Z:X,Y,Z with --frames: interpolated over the frames")
    return flags


MAX_COORDINATE = 1e9  # world units, for --look-at and --ortho-height: past it float32 depth is noise


def _exr_flags() -> argparse.ArgumentParser:
    flags = argparse.ArgumentParser(add_help=False)
    group = flags.add_argument_group("EXR inputs")
    group.add_argument("--view", default=None, help="the view to read from a multi-view file (default: the first)")
    group.add_argument("--map", dest="mapping", action="append", default=[], metavar="ROLE=CHANNEL[,…]",
                       help="take a role from named channels, e.g. depth=depth.main:Z or normal=nx,ny,nz")
    group.add_argument("--depth-convention", choices=DEPTH_CONVENTIONS, default=None,
                       help="what the depth channel holds (default: planar, or the file's npr_post/depth)")
    group.add_argument("--normal-space", choices=NORMAL_SPACES, default=None,
                       help="the normals' space (default: from metadata, the layout, else a heuristic)")
    group.add_argument("--max-megapixels", type=_positive, default=MAX_MEGAPIXELS, metavar="MP",
                       help=f"refuse images larger than this (default {MAX_MEGAPIXELS:g})")
    return flags


def _camera_options(args) -> CameraOptions:
    """The camera flags as CameraOptions, checked together (exit 2) and, for --camera-from, with
    the file's header read: all before any GL work."""
    orbit = {"--azimuth": args.azimuth, "--elevation": args.elevation, "--distance": args.distance,
             "--fov": args.fov, "--projection": args.projection, "--ortho-height": args.ortho_height,
             "--look-at": args.look_at, "--up": args.up}
    file_camera = None
    if args.camera_from is not None:
        given = [flag for flag, value in orbit.items() if value is not None]
        if given:
            raise UsageError(f"--camera-from takes the whole camera from '{args.camera_from}'; drop "
                             f"{', '.join(given)}")
        world_to_camera, world_to_ndc, size = read_camera(args.camera_from, getattr(args, "max_megapixels", None))
        if args.size is not None and abs(args.size[0] * size[1] - size[0] * args.size[1]) > max(size):
            raise UsageError(f"--size {args.size[0]}x{args.size[1]} does not have the aspect of "
                             f"'{args.camera_from}' ({size[0]}x{size[1]}): the image would stretch")
        file_camera = FileCamera(Path(args.camera_from), world_to_camera, world_to_ndc, size)
    projection = args.projection or "perspective"
    if args.ortho_height is not None and projection != "orthographic":
        raise UsageError("--ortho-height needs --projection orthographic")

    def value(given, default):
        if isinstance(given, Ramp):  # a sequence's range starts here; tools/sequence.py moves it
            given = given.at(0, 1)
        return default if given is None else given

    return CameraOptions(size=args.size, azimuth=value(args.azimuth, DEFAULT_AZIMUTH),
                         elevation=value(args.elevation, DEFAULT_ELEVATION), distance=args.distance,
                         fov=value(args.fov, DEFAULT_FOV), light=value(args.light, None),
                         crease_angle=args.crease_angle,
                         silhouette_width=args.silhouette_width, samples=getattr(args, "samples", 1),
                         projection=projection, ortho_height=args.ortho_height, look_at=args.look_at,
                         up=value(args.up, (0.0, 1.0, 0.0)), camera_from=file_camera)


def _camera_ramps(args, sequence: bool) -> dict[str, Ramp]:
    """The camera flags given as ranges (A:B); refused outside a sequence run."""
    ramps = {name: getattr(args, name) for name in ("azimuth", "elevation", "light")
             if isinstance(getattr(args, name, None), Ramp) and getattr(args, name).moves}
    if ramps and not sequence:
        raise UsageError(f"{', '.join('--' + n for n in ramps)} given as a range: a range needs a sequence "
                         "(--frames and an output pattern such as out.####.png)")
    return ramps


def _exr_options(args) -> ExrOptions:
    return ExrOptions(view=args.view, mapping=parse_mapping(args.mapping), depth_convention=args.depth_convention,
                      normal_space=args.normal_space, max_megapixels=args.max_megapixels)


def _common_flags() -> argparse.ArgumentParser:
    """Flags taken before or after the command. SUPPRESS: a subcommand's parser must not
    overwrite what the top-level parser already read with its own default."""
    flags = argparse.ArgumentParser(add_help=False, argument_default=argparse.SUPPRESS)
    flags.add_argument("--debug", action="store_true", help="show tracebacks and the OpenGL driver in use")
    flags.add_argument("-v", "--verbose", action="store_true", help="say what was assumed or repaired")
    flags.add_argument("--max-memory", type=_memory, metavar="SIZE",
                       help="refuse requests estimated to need more memory, e.g. 4G or 512M "
                            f"(default: half of this machine's, {budget.show(budget.default_limit())})")
    return flags


def _input_and_pipeline(parser, default_pipeline: str | None) -> None:
    """INPUT, -p and --set: shared by the commands that run a pipeline."""
    parser.add_argument("input", metavar="INPUT", type=_path, help="a mesh (or bundled mesh name) or a G-buffer .exr")
    parser.add_argument("-p", "--pipeline", required=default_pipeline is None, default=default_pipeline,
                        metavar="PIPELINE", help="a pipeline .toml file or a bundled pipeline name"
                        + (f" (default {default_pipeline})" if default_pipeline else ""))
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="override a parameter; VALUE is TOML (e.g. 3, 0.5, [0.8,0.5,0.3])")
    parser.add_argument("--no-fuse", dest="fuse", action="store_false",
                        help="run one GPU pass per node pass instead of fusing per-pixel chains (debugging; "
                             "--debug prints the passes)")


def _sequence_flags() -> argparse.ArgumentParser:
    flags = argparse.ArgumentParser(add_help=False)
    group = flags.add_argument_group("frame sequences (a frame pattern ####, %04d or $F4 in INPUT and outputs)")
    group.add_argument("--frames", default=None, metavar="LIST",
                       help="frames to run: 1-240, 1-240x2 (every 2nd), 1,5,9 or a mix (default: the INPUT "
                            "pattern's files on disk; a mesh INPUT with --frames renders a turntable)")
    group.add_argument("--force", action="store_true",
                       help="redo every frame, even those npr_post_batch.json records as up to date")
    group.add_argument("--workers", type=_int_in(0, MAX_WORKERS), default=0, metavar="N",
                       help="run the frames in N local worker processes, each with its own GL context "
                            "(default 0: in this process)")
    group.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run the frames on an existing Dask distributed cluster, e.g. tcp://10.0.0.5:8786 "
                            "(pip install 'npr_post[dask]'; workers read and write the same paths)")
    group.add_argument("--json", action="store_true", help="print the run's summary as JSON")
    return flags


MAX_WORKERS = 256


def build_parser() -> argparse.ArgumentParser:
    common = _common_flags()
    parser = _Parser(prog="npr-post", parents=[common],
                     description="Non-photorealistic rendering as an image-space compositing step.")
    parser.add_argument("--version", action="version", version=f"npr-post {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    commands.required = True

    render = commands.add_parser("render", parents=[common, _camera_flags(), _sequence_flags()],
                                 help="render a mesh's G-buffer to an EXR file",
                                 description="Render a mesh's G-buffer (SPEC §2) to an EXR file.")
    render.add_argument("mesh", metavar="MESH", type=_path,
                        help="OBJ, PLY, STL, OFF, glTF or GLB file, or a bundled mesh name (spot)")
    render.add_argument("-o", "--output", required=True, metavar="OUT.exr", type=_path, help="EXR file to write")
    render.add_argument("--compression", choices=COMPRESSIONS, default="zip",
                        help="lossless EXR compression (default zip)")
    render.add_argument("--autocrop", action="store_true",
                        help="store only the box around what is not background (the EXR's data window, as "
                             "Arnold and Nuke do): smaller files, decoded in proportion; npr_post reads them back "
                             "bit for bit, but most other tools read 0 outside the box, Z included")
    render.set_defaults(run=_render)

    inputs = [common, _camera_flags(), _exr_flags()]
    stylize = commands.add_parser(
        "stylize", parents=inputs + [_sequence_flags()], help="stylise a mesh or a G-buffer EXR through a pipeline",
        description="Run a pipeline on a mesh (rendered in the same process) or a G-buffer EXR and write its "
                    "outputs. PNG/JPEG are 8-bit sRGB with alpha from coverage; EXR is linear float.")
    _input_and_pipeline(stylize, None)
    stylize.add_argument("-o", dest="output", required=True, metavar="OUT", type=_path,
                         help="where the pipeline's 'color' output goes (.png, .jpg or .exr)")
    stylize.add_argument("--output", dest="extra_outputs", action="append", default=[], metavar="NAME=PATH",
                         help="also write the pipeline output NAME to PATH (repeatable)")
    stylize.add_argument("--samples", type=_samples, default=None, metavar="N",
                         help=f"render NxN samples per pixel and box-filter the colour and line outputs, so "
                              f"silhouettes are anti-aliased (mesh inputs; default {DEFAULT_SAMPLES}; G-buffer data "
                              f"outputs take one sample per pixel)")
    stylize.set_defaults(run=_stylize)

    check = commands.add_parser(
        "check-edges", parents=inputs, help="cross-check the GPU edge map against OpenCV",
        description="Run a pipeline's edge node on the GPU and its OpenCV twin on the same buffers; report "
                    "precision, recall and F1 at a pixel tolerance. Exit 1 when F1 is below the threshold.")
    _input_and_pipeline(check, "comic")
    check.add_argument("--node", default="edges", help="the edge node's name in the pipeline (default edges)")
    check.add_argument("--tolerance", type=_tolerance, default=1, metavar="PX",
                       help="match tolerance in pixels (default 1)")
    check.add_argument("--json", action="store_true", help="print the report as JSON")
    check.add_argument("--save", metavar="DIR", type=_path, help="write gpu_edges.png, cpu_edges.png and difference.png "
                                                     "(a sequence: into DIR/NNNN/ per frame)")
    check.add_argument("--frames", default=None, metavar="LIST",
                       help="a sequence (a frame pattern such as #### in INPUT, or a mesh turntable): the frames "
                            "to check, e.g. 1-24x2 (default: the INPUT pattern's files on disk)")
    check.set_defaults(run=_check_edges)

    tune = commands.add_parser(
        "tune", parents=inputs, help="sweep edge thresholds offline and score every setting",
        description="Run every setting of the sweeps' Cartesian product over one G-buffer and score the "
                    "pipeline's 'edges' output against a reference. Writes results.csv, results.json, "
                    "contact_sheet.png, score_plot.png and best.toml into DIR.")
    _input_and_pipeline(tune, "comic")
    tune.add_argument("--sweep", action="append", default=[], metavar="NODE.PARAM=SPEC",
                      help="LO:HI:N (linear), LO:HI:N:log, or a,b,c (repeatable: the product is swept)")
    tune.add_argument("-o", "--output", required=True, metavar="DIR", type=_path, help="folder for the results")
    tune.add_argument("--max-settings", type=_count, default=tune_tool.MAX_SETTINGS, metavar="N",
                      help=f"refuse sweeps of more settings than this (default {tune_tool.MAX_SETTINGS:,})")
    tune.add_argument("--reference", default=None, metavar="REF",
                      help="'silhouette' (default when the input has one), 'silhouette+creases' (a mesh input: "
                           "its visible edges between faces more than --crease-angle, default 40, degrees apart "
                           "too), 'opencv', or a PNG line drawing")
    tune.add_argument("--tolerance", type=_tolerance, default=1, metavar="PX",
                       help="match tolerance in pixels (default 1)")
    tune.set_defaults(run=_tune)

    serve = commands.add_parser(
        "serve", parents=inputs, help="a local page to tune a pipeline's parameters by eye",
        description="Serve a local web page that shows INPUT through the pipeline with a control for every "
                    "parameter, re-rendered on the GPU as the controls move; 'Save pipeline' writes a file "
                    "stylize -p accepts. Binds 127.0.0.1 only (unless --host) and prints a URL with a random "
                    "token that every request must carry. Ctrl-C stops it. Needs pip install 'npr_post[serve]'.")
    _input_and_pipeline(serve, None)
    serve.add_argument("--samples", type=_samples, default=None, metavar="N",
                       help=f"as stylize's (mesh inputs; default {DEFAULT_SAMPLES}): the full image is what "
                            "stylize writes; the preview takes one sample")
    serve.add_argument("--frames", default=None, metavar="LIST",
                       help="a sequence INPUT (a frame pattern such as gb.####.exr): the frames the page's frame "
                            "slider offers (default: the pattern's files on disk)")
    serve.add_argument("--host", default=None, metavar="ADDRESS",
                       help="the address to listen on (default 127.0.0.1: this machine only); another address "
                            "lets others reach the page (the token still guards it)")
    serve.add_argument("--port", type=_int_in(0, 65535), default=8765, metavar="N",
                       help="the port (default 8765; 0 picks a free one)")
    serve.set_defaults(run=_serve)

    inspect = commands.add_parser("inspect", parents=[common, _exr_flags()],
                                  help="list an EXR's parts, channels, windows and the roles found",
                                  description="Describe an EXR file: parts, views, channels with types and "
                                              "windows, the G-buffer roles found and what was assumed. Exit 3 "
                                              "for a damaged file, after printing what could be read.")
    inspect.add_argument("file", metavar="FILE.exr", type=_path)
    inspect.add_argument("--json", action="store_true", help="print JSON")
    inspect.set_defaults(run=_inspect)

    nodes = commands.add_parser("nodes", parents=[common], help="list node types: sockets, parameters, docs")
    nodes.add_argument("--json", action="store_true", help="print JSON")
    nodes.set_defaults(run=_nodes)
    pipelines = commands.add_parser("pipelines", parents=[common], help="list bundled pipelines")
    pipelines.add_argument("--json", action="store_true", help="print JSON")
    pipelines.set_defaults(run=_pipelines)
    return parser


def _render(args) -> int:
    targets = {"gbuffer": args.output}
    if is_sequence(args.mesh, targets, args.frames):
        from npr_post.tools import sequence
        from npr_post.tools.frame_worker import BatchSpec

        if FramePattern.find(args.mesh) is not None and args.mesh.lower().endswith(".exr"):
            raise UsageError(f"render takes a mesh; '{args.mesh}' is a G-buffer sequence (use stylize)")
        if not args.output.lower().endswith(".exr"):
            raise UsageError(f"render writes EXR files; '{args.output}' does not end in .exr")
        camera = _camera_options(args)
        jobs = sequence.plan_frames(args.mesh, targets, args.frames, camera, _camera_ramps(args, True))
        return _run_sequence(args, "render", BatchSpec("render", compression=args.compression, autocrop=args.autocrop), jobs, None)
    _camera_ramps(args, False)
    _refuse_sequence_flags(args)
    _log_driver(args)
    report = render(args.mesh, args.output, _camera_options(args), args.compression, autocrop=args.autocrop)
    print(f"wrote {report.path} ({report.width}x{report.height}, {report.triangles} triangles, "
          f"{report.coverage:.0%} covered)")
    return 0


def _stylize(args) -> int:
    pipeline = load_pipeline(args.pipeline, args.overrides)
    for name in pipeline.culled:
        log.warning("warning: node '%s' reaches no output and is skipped", name)
    targets = output_targets(pipeline, args.output, args.extra_outputs)
    if is_sequence(args.input, targets, args.frames):
        from npr_post.tools import sequence
        from npr_post.tools.frame_worker import BatchSpec

        camera = _camera_options(args)
        jobs = sequence.plan_frames(args.input, {k: str(v) for k, v in targets.items()}, args.frames, camera,
                                    _camera_ramps(args, True))
        if jobs[0].is_exr and camera.samples not in (None, 1):
            raise UsageError(f"--samples {camera.samples} needs a mesh input: a G-buffer holds one sample per pixel")
        spec = BatchSpec("stylize", pipeline_toml(pipeline), str(Path(pipeline.source).absolute()),
                         _exr_options(args), args.fuse)
        return _run_sequence(args, "stylize", spec, jobs, pipeline_hash(pipeline))
    _camera_ramps(args, False)
    _refuse_sequence_flags(args)
    _log_driver(args)
    written = stylize(args.input, pipeline, targets, _camera_options(args), _exr_options(args), fuse=args.fuse)
    if args.json:
        print(json.dumps({"outputs": {name: str(path) for name, path in written.items()}}, indent=2))
    else:
        for name, path in written.items():
            print(f"wrote {path} ({name})")
    return 0


def _refuse_sequence_flags(args) -> None:
    given = [flag for flag, on in (("--force", args.force), ("--workers", args.workers),
                                   ("--scheduler", args.scheduler is not None)) if on]
    if given:
        raise UsageError(f"{' and '.join(given)} only appl{'ies' if len(given) == 1 else 'y'} to a sequence "
                         "(a frame pattern such as #### in INPUT and the outputs, or --frames)")


def _run_sequence(args, command: str, spec, jobs, pipeline_digest: str | None) -> int:
    """Run a sequence's frames (SPEC §4) and report; exit 1 when any frame failed. (The batch
    machinery, with multiprocessing and the frame workers, is imported by the commands that
    run one: a single frame's process does not pay for it.)"""
    from npr_post.tools import sequence
    from npr_post.tools.progress import Progress

    if args.workers and args.scheduler is not None:
        raise UsageError("--workers and --scheduler both choose where the frames run; give one")
    if args.workers == 0 and args.scheduler is None:
        _log_driver(args)
    runner = sequence.Runner(args.workers, args.scheduler, log.getEffectiveLevel())
    progress = Progress(sys.stderr)

    def clear_bar(record) -> bool:  # a logging filter: a warning never lands on the bar's line
        return progress.clear()

    for handler in log.handlers:
        handler.addFilter(clear_bar)
    try:
        summary = sequence.run_batch(spec, jobs, pipeline_digest, runner, args.force, progress)
    finally:
        for handler in log.handlers:
            handler.removeFilter(clear_bar)
    report = summary.as_dict()
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        stages = ", ".join(f"{stage} {seconds:.3f} s" for stage, seconds in report["median_stage_seconds"].items())
        rate = f", {report['frames_per_second']:.2f} frames/s" if report["frames_per_second"] else ""
        print(f"{command}: {summary.frames} frames: {len(summary.done)} written, {len(summary.skipped)} up to date, "
              f"{len(summary.failed)} failed in {summary.seconds:.2f} s{rate}"
              + (f" (median per frame: {stages})" if stages else ""))
        print(f"record: {', '.join(summary.records)}")
    if summary.failed:
        frames = ", ".join(str(frame) for frame, _ in summary.failed)
        raise BatchFailed(f"{len(summary.failed)} of {summary.frames} frames failed: {frames} (each is named above "
                          "and in the record; rerun to redo only those)")
    return 0


def _check_edges(args) -> int:
    from npr_post.tools import check_edges as check_edges_tool

    pipeline = load_pipeline(args.pipeline, args.overrides)
    if is_sequence(args.input, {}, args.frames):
        return _check_edges_sequence(args, pipeline)
    _camera_ramps(args, False)
    _log_driver(args)
    report = check_edges_tool.check_input(args.input, pipeline, _camera_options(args), _exr_options(args),
                                          args.node, args.tolerance, Path(args.save) if args.save else None,
                                          args.fuse)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print("\n".join(check_edges_tool.report_lines(report)))
    return 0 if report["passed"] else 1


def _check_edges_sequence(args, pipeline) -> int:
    """check-edges on every frame: a report per frame, exit 1 when any frame fails or is unreadable."""
    from npr_post.tools import check_edges as check_edges_tool
    from npr_post.tools import sequence

    jobs = sequence.plan_frames(args.input, {}, args.frames, _camera_options(args), _camera_ramps(args, True))
    save = Path(args.save) if args.save else None
    if save is not None and save.exists() and not save.is_dir():
        raise UsageError(f"--save '{save}' exists and is not a folder")
    _log_driver(args)
    reports, failed, unreadable = [], [], []
    for frame, report, error in check_edges_tool.check_frames(jobs, pipeline, _exr_options(args), args.node,
                                                              args.tolerance, save, args.fuse):
        if report is None:
            failed.append(frame)
            unreadable.append(frame)
            print(f"npr-post: frame {frame} failed: {_one_line(error)}", file=sys.stderr)
            continue
        report["frame"] = frame
        reports.append(report)
        if not report["passed"]:
            failed.append(frame)
        if not args.json:
            print(f"frame {frame}: " + "\n".join(check_edges_tool.report_lines(report)))
    scores = [report["f1"] for report in reports]
    if args.json:
        print(json.dumps({"frames": reports, "failed": failed, "passed": not failed}, indent=2))
    else:
        worst = f", f1 worst {min(scores):.4f} median {sorted(scores)[len(scores) // 2]:.4f}" if scores else ""
        print(f"check-edges: {len(jobs)} frames, {len(jobs) - len(failed)} passed{worst}"
              + (f"; failed: {', '.join(map(str, failed))}" if failed else ""))
    if unreadable:  # (as a stylize batch ends; a frame below the threshold is the check's answer, not an error)
        print(f"npr-post: error: {len(unreadable)} of {len(jobs)} frames could not be checked: "
              f"{', '.join(map(str, unreadable))} (each is named above)", file=sys.stderr)
    return 1 if failed else 0


def _tune(args) -> int:
    pipeline = load_pipeline(args.pipeline, args.overrides)
    _camera_ramps(args, False)
    sweeps = tune_tool.parse_sweeps(args.sweep, pipeline, args.max_settings)
    if "edges" not in pipeline.outputs:
        raise UsageError(f"pipeline '{pipeline.name}' has no 'edges' output to tune")
    folder = Path(args.output)  # tune_input checks it (check_results_folder) before any GL work
    if is_sequence(args.input, {}, None):
        raise UsageError(f"tune sweeps one frame; '{args.input}' is a sequence: give one frame's file "
                         "(the thresholds found serve the shot)")
    tune_tool.check_reference(args.reference)
    _log_driver(args)
    outcome = tune_tool.tune_input(args.input, pipeline, sweeps, folder, _camera_options(args), _exr_options(args),
                                   args.reference, args.tolerance, args.fuse)
    result = outcome.result
    best = result.rows[result.best]
    values = " ".join(f"--set {s.name}={best[s.name]}" for s in result.sweeps)
    print(f"tune: {len(result.rows)} settings in {result.seconds:.2f} s "
          f"({len(result.rows) / max(result.seconds, 1e-9):.1f} settings/s), scored against "
          f"{result.reference_name} within {args.tolerance} px")
    print(f"best: {values}  f1 {best['f1']:.4f}  precision {best['precision']:.4f}  recall {best['recall']:.4f}")
    print(f"wrote {', '.join(str(p) for p in outcome.written.values())}")
    return 0


def _serve(args) -> int:
    from npr_post.tools import serve as serve_tool  # its server libraries load only for this command

    serve_tool.require_server_libraries()
    pipeline = load_pipeline(args.pipeline, args.overrides)
    for name in pipeline.culled:
        log.warning("warning: node '%s' reaches no output and is skipped", name)
    sequenced = is_sequence(args.input, {}, args.frames)
    camera = _camera_options(args)
    ramps = _camera_ramps(args, sequenced)
    sock = serve_tool.open_socket(args.host or "127.0.0.1", args.port)  # a port in use fails before any GL work
    try:
        session = serve_tool.Session(args.input, pipeline, camera, _exr_options(args), args.fuse, args.frames, ramps)
        try:
            return serve_tool.serve(session, sock)
        finally:
            session.close()
    finally:
        sock.close()


def _inspect(args) -> int:
    report, failure = inspect_file(args.file, _exr_options(args))
    print(json.dumps(report, indent=2) if args.json else "\n".join(report_lines(report)))
    if failure is not None:
        raise failure
    return 0


def _nodes(args) -> int:
    described = [node.describe() for node in REGISTRY.values()]
    if args.json:
        print(json.dumps(described, indent=2))
        return 0
    for node in described:
        print(f"{node['type']}: {node['doc']}")
        for kind in ("inputs", "outputs"):
            for socket in node[kind]:
                optional = " (optional)" if socket.get("optional") else ""
                print(f"  {kind[:-1]:<6} {socket['name']:<14} {socket['format']:<5} {socket['doc']}{optional}")
        for param in node["params"]:
            print(f"  param  {param['name']:<14} {param['kind']:<5} default {param['default']!s:<16} "
                  f"range {param['range']}: {param['doc']}")
        print()
    return 0


def _pipelines(args) -> int:
    listed = []
    for name, path in bundled_pipelines().items():
        pipeline = load_pipeline(str(path))
        listed.append({"name": name, "doc": pipeline.doc, "outputs": list(pipeline.outputs), "path": str(path)})
    if args.json:
        print(json.dumps(listed, indent=2))
    else:
        for item in listed:
            print(f"{item['name']:<12} {item['doc']}  [outputs: {', '.join(item['outputs'])}]")
    return 0


def _log_driver(args) -> None:
    """With --debug, name the GL driver before any GPU work."""
    if args.debug:
        log.debug("%s", describe(get_context()))


def _configure_logging(args) -> None:
    handler = ConsoleHandler(sys.stderr)  # waits while a decode on another thread captures stderr
    handler.setFormatter(logging.Formatter("npr-post: %(message)s"))
    log.handlers[:] = [handler]
    log.propagate = False
    log.setLevel(logging.DEBUG if args.debug else logging.INFO if args.verbose else logging.WARNING)
    # trimesh logs its own warnings about files we already judge and report; matplotlib about
    # its font cache (with an unwritable HOME it makes a temporary one, which is fine).
    for name in ("trimesh", "matplotlib"):
        logging.getLogger(name).setLevel(logging.DEBUG if args.debug else logging.CRITICAL)


class _Terminated(BaseException):
    """SIGTERM or SIGHUP, raised where the program is, so that every `with` block unwinds and
    removes its temporaries, as KeyboardInterrupt does for SIGINT."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum, frame):
    raise _Terminated(signum)


MAX_PROBLEM_LINES = 20  # a screenful of a pipeline file's problems; the rest are counted


def main(argv=None) -> int:
    keep_freed_memory()
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    previous = {s: signal.signal(s, _raise_terminated) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        with warnings.catch_warnings():
            if not debug:  # numpy's RuntimeWarnings and the like are not messages for the user
                warnings.simplefilter("ignore")
            args = build_parser().parse_args(argv)
            for name, default in (("debug", False), ("verbose", False), ("max_memory", None)):
                if not hasattr(args, name):
                    setattr(args, name, default)
            _configure_logging(args)
            budget.set_limit(args.max_memory)
            return args.run(args)
    except KeyboardInterrupt:
        return _fail("interrupted", 130, debug)
    except _Terminated as exc:
        return _fail(f"terminated by {signal.Signals(exc.signum).name}", 128 + exc.signum, debug)
    except BrokenPipeError:  # the reader went away (npr-post … | head): nothing left to say
        return 0
    except PipelineError as exc:
        lines = exc.lines()
        shown = lines if len(lines) <= MAX_PROBLEM_LINES else lines[:MAX_PROBLEM_LINES - 1] + [
            f"{exc.source}: … and {len(lines) - MAX_PROBLEM_LINES + 1} more problems"]
        for line in shown[:-1]:
            print(f"npr-post: error: {_one_line(line)}", file=sys.stderr)
        return _fail(shown[-1], exc.exit_code, debug)
    except NprError as exc:
        return _fail(str(exc), exc.exit_code, debug)
    except OSError as exc:  # a path the user gave that the system refused (disk full, read-only, …)
        where = f" '{exc.filename}'" if exc.filename else ""
        return _fail(f"cannot write or read{where}: {exc.strerror or exc}", UsageError.exit_code, debug)
    except MemoryError:
        return _fail("out of memory: make the request smaller (--size, --samples, the sweep, or the input) "
                     "or raise --max-memory", 3, debug)
    except Exception as exc:
        if isinstance(exc, moderngl.Error):
            return _fail(f"the GPU failed: {first_line(exc)}", GLContextError.exit_code, debug)
        # A bug in npr_post: still one line, with the way to see more.
        return _fail(f"internal error: {type(exc).__name__}: {first_line(exc)} (rerun with --debug for a "
                     "traceback)", 1, debug)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _one_line(message: str) -> str:
    """A message as one line: newlines and other control characters (from a file name, say)
    are shown escaped, and undecodable bytes as \\x.. escapes."""
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in str(message))


def _fail(message: str, code: int, debug: bool) -> int:
    if debug:
        traceback.print_exc()
    print(f"npr-post: error: {_one_line(message)}", file=sys.stderr)
    return code


def entry() -> None:
    """The `npr-post` command (and `python -m npr_post`): main(), then a quick exit. Python's
    own teardown (every module and object let go one by one) took 20–37 ms of a 500 ms
    `stylize X.exr` process here (10–13 interleaved runs, hand-timed); the system frees it all
    at once. Only with no other thread and no child process alive, and after what an exit must
    still do: the GL context released (Mesa finishes writing its shader cache), the atexit
    handlers (logging's flush, weakref finalizers such as temporary folders), stdout and
    stderr flushed. Otherwise, or if a flush fails, the ordinary exit."""
    code = main()
    children = "multiprocessing" in sys.modules and sys.modules["multiprocessing"].active_children()
    if threading.active_count() > 1 or children:
        sys.exit(code)
    try:
        release_context()
    except Exception:  # (whatever GL says now, the ordinary exit still ends the run)
        sys.exit(code)
    atexit._run_exitfuncs()
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:  # (None where the descriptor was closed: `npr-post … >&-`)
                stream.flush()
    except (OSError, ValueError):
        sys.exit(code)
    os._exit(code)


if __name__ == "__main__":
    entry()
