"""The G-buffer EXR file that npr_post writes and reads back (SPEC §2).

One scanline part, every channel FLOAT, lossless compression (ZIP by default). The data
window is the display window, or with `autocrop` the smallest box holding every texel that is
not its channel's background (Arnold's and Nuke's autocrop): a reader places it in the display
window, npr_post with SPEC §2's backgrounds around it (bit for bit the full file's G-buffer,
which holds no NaN or Inf), most other tools with 0 — Z included, where SPEC §2 says 1e10.
Matrices are stored with OpenEXR's meaning (camera.to_exr_matrices: RenderMan's
left-handed +z-forward camera, NDC (0, 0) upper left to (1, 1) lower right) as M44f
in Imath's row-vector convention, p' = p · M: the transposes of column-vector matrices.
`npr_post/projection` says "perspective" or "orthographic", as Frame reads it off the matrices.
Reading (ours and other tools' files, safely) is npr_post/io/exr; read_camera takes the camera
of any G-buffer file for `--camera-from`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from npr_post.core.version import __version__
from npr_post.core.errors import InputError, UsageError, first_line, not_a_file
from npr_post.core.bbox import differing_extent, united
from npr_post.core.camera import camera_problem, from_exr_matrices, to_exr_matrices
from npr_post.io.atomic import atomic_output
from npr_post.io.exr import load_gbuffer
from npr_post.io.exr.decode import MAX_MEGAPIXELS, is_exr_file, read_header
from npr_post.core.gbuffer import CHANNELS, ROLES, Frame, GBuffer

# Lossless codecs only: data passes must survive bit for bit.
COMPRESSIONS = ("zip", "zips", "piz", "rle", "none")


def _compression(name: str):
    import OpenEXR

    table = {"zip": OpenEXR.ZIP_COMPRESSION, "zips": OpenEXR.ZIPS_COMPRESSION,
             "piz": OpenEXR.PIZ_COMPRESSION, "rle": OpenEXR.RLE_COMPRESSION,
             "none": OpenEXR.NO_COMPRESSION}
    if name not in table:
        raise UsageError(f"unknown compression '{name}' (choose one of {', '.join(COMPRESSIONS)})")
    return table[name]


def write_gbuffer(gbuffer: GBuffer, path: str | Path, compression: str = "zip", inputs=(),
                  autocrop: bool = False) -> Path:
    """Write `gbuffer` as SPEC §2's EXR, atomically; returns the path. `autocrop` stores only
    the box of texels that differ from their channel's background (see the module doc)."""
    import OpenEXR

    world_to_camera, world_to_ndc = to_exr_matrices(gbuffer.world_to_camera, gbuffer.world_to_ndc)
    header = {
        "compression": _compression(compression),
        "type": OpenEXR.scanlineimage,
        "worldToCamera": _imath_matrix(world_to_camera),
        "worldToNDC": _imath_matrix(world_to_ndc),
        "npr_post/version": __version__,
        "npr_post/light": np.asarray(gbuffer.light, dtype=np.float32).reshape(3),
        "npr_post/depth": "planar",
        "npr_post/normalSpace": "camera",
        "npr_post/uvSource": gbuffer.uv_source,
        "npr_post/albedoSource": gbuffer.albedo_source,
        "npr_post/projection": "orthographic" if Frame.of(gbuffer).orthographic else "perspective",
    }
    channels = gbuffer.channels()
    if autocrop:
        width, height = gbuffer.size
        x0, y0, x1, y1 = _foreground_window(channels)
        header["displayWindow"] = (np.array([0, 0], dtype=np.int32), np.array([width - 1, height - 1], dtype=np.int32))
        header["dataWindow"] = (np.array([x0, y0], dtype=np.int32), np.array([x1, y1], dtype=np.int32))
        channels = {name: np.ascontiguousarray(array[y0:y1 + 1, x0:x1 + 1]) for name, array in channels.items()}
    path = Path(path)
    with atomic_output(path, inputs) as temp:
        try:
            OpenEXR.File(header, channels).write(str(temp))
        except (RuntimeError, ValueError) as exc:  # the binding reports write failures so
            raise UsageError(f"cannot write '{path}': {first_line(exc)}") from exc
    return path


def _foreground_window(channels: dict[str, np.ndarray]) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1), inclusive, rows top first: the smallest box outside which every
    channel holds its role's background bit for bit (−0 and NaN count as foreground); the
    top-left texel when there is none (EXR has no empty data window)."""
    background = {name: np.float32(ROLES[CHANNELS[name][0]][1]).view(np.uint32) for name in channels}
    extent = united(differing_extent(array.view(np.uint32), background[name]) for name, array in channels.items())
    return (0, 0, 0, 0) if extent is None else extent


def _imath_matrix(matrix: np.ndarray) -> np.ndarray:
    """Column-vector 4x4 → Imath's row-vector M44f (the transpose)."""
    return np.ascontiguousarray(np.asarray(matrix, dtype=np.float64).T, dtype=np.float32)


def read_gbuffer(path: str | Path, **options) -> GBuffer:
    """Read an EXR G-buffer: npr_post's own bit for bit, other tools' by channel name.

    Options (see npr_post.io.exr.load_gbuffer): view, mapping, depth_convention,
    normal_space, max_megapixels, assumptions (a list that receives what was assumed).
    """
    return load_gbuffer(path, **options)


def read_camera(path: str | Path, max_megapixels: float | None = None) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """The camera of a G-buffer EXR, ours or another tool's (`--camera-from`): its worldToCamera
    and worldToNDC (OpenEXR's meaning, camera.from_exr_matrices) in our OpenGL conventions and
    the size of its display window (first part). Header only; no pixels are decoded.

    UsageError (exit 2) for a path that is not an EXR file or a header without a usable camera
    (both matrices, finite, perspective or orthographic); InputError (exit 3) for a damaged
    header or a display window over `max_megapixels` (None: npr_post.io.exr's MAX_MEGAPIXELS).
    """
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"--camera-from '{path}' {not_a_file(path)}")
    if not is_exr_file(path):
        raise UsageError(f"--camera-from '{path}' is not an EXR file")
    part = read_header(path)[0]
    matrices = []
    for name in ("worldToCamera", "worldToNDC"):
        value = part.header.get(name)
        try:
            matrix = None if value is None else np.asarray(value, dtype=np.float64).reshape(4, 4).T
        except (TypeError, ValueError):
            matrix = None
        if matrix is None or not np.isfinite(matrix).all():
            state = "no" if value is None else "an unusable"
            raise UsageError(f"--camera-from '{path}' has {state} {name} header attribute: choose a G-buffer file "
                             "that carries its camera")
        matrices.append(matrix)
    world_to_camera, world_to_ndc = from_exr_matrices(*matrices)
    problem = camera_problem(world_to_camera, world_to_ndc)
    if problem is not None:
        raise UsageError(f"--camera-from '{path}': its worldToCamera/worldToNDC {problem}")
    x0, y0, x1, y1 = part.display_window
    width, height = x1 - x0 + 1, y1 - y0 + 1
    limit = MAX_MEGAPIXELS if max_megapixels is None else max_megapixels
    if width < 1 or height < 1 or width * height > limit * 1e6:
        raise InputError(f"--camera-from '{path}': display window {width}x{height} is empty or over the "
                         f"{limit:g}-megapixel limit")
    return world_to_camera, world_to_ndc, (int(width), int(height))
