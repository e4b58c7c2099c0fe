"""Writing pipeline outputs: PNG/JPEG as 8-bit sRGB, EXR as linear float (SPEC §1, §4).

Colour outputs (sockets declared `color`: premultiplied linear RGBA) go to PNG with straight
alpha and the sRGB transfer function (alpha linear), to JPEG flattened over white, and to EXR
as linear float R, G, B, A, premultiplied as EXR expects. Data outputs (edge maps, the edge-type map, G-buffer roles) are written as
they are: PNG as 8-bit clamp(x, 0, 1)·255 with no transfer function (float → grey,
vec2 → R, G, vec3 → RGB, vec4 → RGBA), EXR as float Y, (R, G), (R, G, B) or (R, G, B, A).
Every write is atomic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from npr_post.core.errors import UsageError
from npr_post.io.atomic import atomic_output

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".exr")


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1: 12.92·x below 0.0031308, else 1.055·x^(1/2.4) − 0.055; input clamped to [0, 1]."""
    x = np.clip(np.nan_to_num(linear, nan=0.0), 0.0, 1.0).astype(np.float64)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def to_8bit(values: np.ndarray) -> np.ndarray:
    return np.round(np.clip(values, 0.0, 1.0) * 255.0).astype(np.uint8)


def check_image_path(path: Path) -> None:
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise UsageError(f"cannot tell the image format of '{path}': use {', '.join(IMAGE_SUFFIXES)}")


def write_output(path: str | Path, array: np.ndarray, fmt: str, inputs=(), color: bool = False) -> Path:
    """Write one pipeline output. Colour (`color`, vec4) is premultiplied RGBA: EXR stores it
    so; PNG gets straight alpha; JPEG, which has no alpha, gets it flattened over white."""
    path = Path(path)
    check_image_path(path)
    array = np.asarray(array, dtype=np.float32)
    if color and fmt != "vec4":
        raise ValueError(f"colour outputs are premultiplied RGBA (vec4), got {fmt}")
    if path.suffix.lower() == ".exr":
        _write_exr(path, array, fmt, inputs)
    else:
        _write_8bit(path, array, fmt, color, inputs)
    return path


def unpremultiply(rgba: np.ndarray) -> np.ndarray:
    """Premultiplied → straight RGBA: colour divided by alpha, 0 where alpha is 0."""
    alpha = np.clip(np.nan_to_num(rgba[..., 3:4], nan=0.0), 0.0, 1.0).astype(np.float32)
    colour = np.nan_to_num(rgba[..., :3], nan=0.0).astype(np.float32)
    safe = np.where(alpha > 0, alpha, np.float32(1))
    return np.concatenate([np.where(alpha > 0, colour / safe, np.float32(0)), alpha], axis=-1)


def encode_srgb8(rgba: np.ndarray) -> np.ndarray:
    """(H, W, 4) premultiplied linear RGBA → (H, W, 4) uint8 straight sRGB colour, linear alpha:
    what a PNG stores. CPU twin of npr_encode_srgb8 (shaders/common.glsl), which GPU outputs use."""
    straight = unpremultiply(rgba)
    return np.concatenate([to_8bit(srgb_encode(straight[..., :3])), to_8bit(straight[..., 3:4])], axis=-1)


def flatten_over_white(rgba: np.ndarray) -> np.ndarray:
    """Premultiplied RGBA over an opaque white plate, for formats without alpha (JPEG)."""
    alpha = np.clip(np.nan_to_num(rgba[..., 3:4], nan=0.0), 0.0, 1.0)
    flat = np.nan_to_num(rgba[..., :3], nan=0.0) + (1.0 - alpha)
    return np.concatenate([flat, np.ones_like(alpha)], axis=-1).astype(np.float32)


def write_srgb8(path: str | Path, rgba8: np.ndarray, inputs=()) -> Path:
    """Write 8-bit sRGB RGBA (top row first) as PNG with alpha, or JPEG without."""
    path = Path(path)
    check_image_path(path)
    data = srgb8_bytes(rgba8, jpeg=path.suffix.lower() in (".jpg", ".jpeg"))
    with atomic_output(path, inputs) as temp:
        temp.write_bytes(data)
    return path


def srgb8_bytes(rgba8: np.ndarray, jpeg: bool = False) -> bytes:
    """The bytes write_srgb8 writes, in memory: a PNG with alpha (or a JPEG without) of 8-bit
    sRGB RGBA, top row first (`serve` sends these, so its image is the file `stylize` writes)."""
    import cv2

    pixels = cv2.cvtColor(np.ascontiguousarray(rgba8), cv2.COLOR_RGBA2BGR if jpeg else cv2.COLOR_RGBA2BGRA)
    return _encoded(pixels, jpeg, "the image")


def _write_8bit(path: Path, array: np.ndarray, fmt: str, color: bool, inputs) -> None:
    jpeg = path.suffix.lower() in (".jpg", ".jpeg")
    if color:
        write_srgb8(path, encode_srgb8(flatten_over_white(array) if jpeg else array), inputs)
        return
    if fmt == "float":
        pixels = to_8bit(array)
    else:
        channels = array if fmt != "vec2" else np.concatenate([array, np.zeros_like(array[..., :1])], axis=-1)
        rgb = to_8bit(channels[..., :3])[..., ::-1]  # BGR
        has_alpha = fmt == "vec4" and not jpeg
        pixels = np.concatenate([rgb, to_8bit(array[..., 3:4])], axis=-1) if has_alpha else rgb
    _encode(path, pixels, jpeg, inputs)


def _encode(path: Path, pixels: np.ndarray, jpeg: bool, inputs) -> None:
    data = _encoded(pixels, jpeg, f"'{path}'")
    with atomic_output(path, inputs) as temp:
        temp.write_bytes(data)


def _encoded(pixels: np.ndarray, jpeg: bool, what: str) -> bytes:
    import cv2

    ok, encoded = cv2.imencode(".jpg" if jpeg else ".png", np.ascontiguousarray(pixels))
    if not ok:
        raise UsageError(f"could not encode {what}")
    return encoded.tobytes()


def _write_exr(path: Path, array: np.ndarray, fmt: str, inputs) -> None:
    import OpenEXR

    names = {"float": ["Y"], "vec2": ["R", "G"], "vec3": ["R", "G", "B"], "vec4": ["R", "G", "B", "A"]}[fmt]
    planes = [array] if fmt == "float" else [array[..., i] for i in range(len(names))]
    channels = {name: np.ascontiguousarray(plane, dtype=np.float32) for name, plane in zip(names, planes)}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_output(path, inputs) as temp:
        OpenEXR.File(header, channels).write(str(temp))
