"""The G-buffer EXR file that npr_post writes and reads back (SPEC §2).

One scanline part, every channel FLOAT, lossless compression (ZIP by default).
Matrices are stored as OpenEXR's M44f in Imath's row-vector convention,
p' = p · M, so the file holds the transpose of our column-vector matrices.
Reading files from other renderers (role detection by channel name) is not
implemented yet; `read_gbuffer` reads npr_post's own layout and treats the file
as untrusted: header first, size limit, every promised channel checked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError, UsageError, first_line
from .files import atomic_output
from .gbuffer import CHANNELS, ROLES, GBuffer

# Lossless codecs only: data passes must survive bit for bit.
COMPRESSIONS = ("zip", "zips", "piz", "rle", "none")
# Largest image read_gbuffer accepts, in megapixels (guards against hostile headers).
MAX_MEGAPIXELS = 268.0  # 16384 x 16384

_OPTIONAL_CHANNELS = {"silhouette"}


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

    header = {
        "compression": _compression(compression),
        "type": OpenEXR.scanlineimage,
        "worldToCamera": _imath_matrix(gbuffer.world_to_camera),
        "worldToNDC": _imath_matrix(gbuffer.world_to_ndc),
        "npr_post/version": __version__,
        "npr_post/light": np.asarray(gbuffer.light, dtype=np.float32).reshape(3),
        "npr_post/depth": "planar",
        "npr_post/normalSpace": "camera",
        "npr_post/uvSource": gbuffer.uv_source,
    }
    path = Path(path)
    with atomic_output(path, inputs) as temp:
        OpenEXR.File(header, gbuffer.channels()).write(str(temp))
    return path


def _imath_matrix(matrix: np.ndarray) -> np.ndarray:
    """Column-vector 4x4 → Imath's row-vector M44f (the transpose)."""
    return np.ascontiguousarray(np.asarray(matrix, dtype=np.float64).T, dtype=np.float32)


def read_gbuffer(path: str | Path, max_megapixels: float = MAX_MEGAPIXELS) -> GBuffer:
    """Read an EXR written by `write_gbuffer` back into a GBuffer, bit for bit."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise InputError(f"EXR file '{path}' does not exist")
    try:
        header = OpenEXR.File(str(path), separate_channels=True, header_only=True).header()
    except Exception as exc:  # the binding raises RuntimeError, UnicodeDecodeError, …
        raise InputError(f"'{path}' is not a readable EXR file: {first_line(exc)}") from None

    if header.get("npr_post/depth") != "planar" or header.get("npr_post/normalSpace") != "camera":
        raise InputError(f"'{path}' is not an npr_post G-buffer (no npr_post/depth = planar and "
                         "npr_post/normalSpace = camera attributes); other renderers' layouts are not supported yet")
    (x0, y0), (x1, y1) = (np.asarray(v) for v in header["dataWindow"])
    width, height = int(x1) - int(x0) + 1, int(y1) - int(y0) + 1
    if width < 1 or height < 1:
        raise InputError(f"'{path}': empty data window {width}x{height}")
    if width * height > max_megapixels * 1e6:
        raise InputError(f"'{path}': {width}x{height} is over the {max_megapixels:g}-megapixel limit")
    declared = {channel.name: channel for channel in header["channels"]}
    required = [name for name in CHANNELS if name not in _OPTIONAL_CHANNELS]
    missing = [name for name in required if name not in declared]
    if missing:
        raise InputError(f"'{path}' lacks the G-buffer channels {', '.join(missing)}")
    for name in CHANNELS:
        channel = declared.get(name)
        if channel is not None and (channel.xSampling != 1 or channel.ySampling != 1):
            raise InputError(f"'{path}': channel '{name}' is sub-sampled")

    try:
        exr = OpenEXR.File(str(path), separate_channels=True)
        channels = exr.channels()
    except Exception as exc:
        raise InputError(f"'{path}' is damaged: {first_line(exc)}") from None
    planes = {}
    for name in CHANNELS:
        if name not in declared:
            continue
        channel = channels.get(name)
        pixels = None if channel is None else channel.pixels
        if pixels is None or pixels.shape != (height, width):
            raise InputError(f"'{path}' is damaged: channel '{name}' did not arrive in full")
        if pixels.dtype != np.float32:
            raise InputError(f"'{path}': channel '{name}' is {pixels.dtype}, not 32-bit float")
        planes[name] = pixels

    def role(name: str) -> np.ndarray | None:
        parts = [(component, channel) for channel, (r, component) in CHANNELS.items() if r == name]
        if ROLES[name][0] == 1:
            return planes.get(parts[0][1])
        return np.ascontiguousarray(np.stack([planes[c] for _, c in sorted(parts)], axis=-1))

    attributes = {k: v for k, v in header.items() if k.startswith("npr_post/")}
    return GBuffer(
        coverage=role("coverage"), depth=role("depth"), normal=role("normal"), ndotl=role("ndotl"),
        uv=role("uv"), pref=role("pref"), id=role("id"), silhouette=role("silhouette"),
        world_to_camera=_matrix(header, "worldToCamera", path),
        world_to_ndc=_matrix(header, "worldToNDC", path),
        light=np.asarray(header.get("npr_post/light", (0.0, 0.0, 1.0)), dtype=np.float64).reshape(3),
        uv_source=str(header.get("npr_post/uvSource", "mesh")),
        attributes=attributes,
    )


def _matrix(header: dict, name: str, path: Path) -> np.ndarray:
    value = header.get(name)
    array = None if value is None else np.asarray(value, dtype=np.float64)
    if array is None or array.shape != (4, 4) or not np.isfinite(array).all():
        raise InputError(f"'{path}': header attribute {name} is missing or not a finite 4x4 matrix")
    return array.T

