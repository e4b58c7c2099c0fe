"""The G-buffer EXR file that npr_post writes and reads back (SPEC §2).

One scanline part, every channel FLOAT, lossless compression (ZIP by default).
Matrices are stored with OpenEXR's meaning (camera.to_exr_matrices: RenderMan's
left-handed +z-forward camera, NDC (0, 0) upper left to (1, 1) lower right) as M44f
in Imath's row-vector convention, p' = p · M: the transposes of column-vector matrices.
Reading (ours and other tools' files, safely) is npr_post/io/exr.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from npr_post.core.version import __version__
from npr_post.core.errors import UsageError, first_line
from npr_post.core.camera import to_exr_matrices
from npr_post.io.atomic import atomic_output
from npr_post.core.gbuffer import GBuffer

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


def write_gbuffer(gbuffer: GBuffer, path: str | Path, compression: str = "zip", inputs=()) -> Path:
    """Write `gbuffer` as SPEC §2's EXR, atomically; returns the path."""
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
    }
    path = Path(path)
    with atomic_output(path, inputs) as temp:
        try:
            OpenEXR.File(header, gbuffer.channels()).write(str(temp))
        except (RuntimeError, ValueError) as exc:  # the binding reports write failures so
            raise UsageError(f"cannot write '{path}': {first_line(exc)}") from exc
    return path


def _imath_matrix(matrix: np.ndarray) -> np.ndarray:
    """Column-vector 4x4 → Imath's row-vector M44f (the transpose)."""
    return np.ascontiguousarray(np.asarray(matrix, dtype=np.float64).T, dtype=np.float32)


def read_gbuffer(path: str | Path, **options) -> GBuffer:
    """Read an EXR G-buffer: npr_post's own bit for bit, other tools' by channel name.

    Options (see npr_post.io.exr.load_gbuffer): view, mapping, depth_convention,
    normal_space, max_megapixels, assumptions (a list that receives what was assumed).
    """
    from npr_post.io.exr import load_gbuffer

    return load_gbuffer(path, **options)
