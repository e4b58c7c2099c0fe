"""Safe decoding of untrusted EXR files: headers first, limits before pixels, the
binding's own warnings captured, every promised channel checked on arrival.

The header is read first (the binding's header-only mode) and checked against the
raw header bytes; image size (and a deep part's sample data, summed from its chunk
headers) against a megapixel limit; sub-sampled data refused, before any pixel is
decoded. `read_pixels` then decodes, flattens deep parts (`flatten_deep`) and places
each channel in the display window.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import OpenEXR

from npr_post.core.bbox import outside
from npr_post.core.budget import require
from npr_post.core.console import CONSOLE, flush_held
from npr_post.core.errors import InputError, first_line, not_a_file

# OpenEXR decodes a file's chunks on its global thread pool, which has no threads unless asked:
# one per core halves a 1080p zip G-buffer's decode on two cores (150 → 80 ms).
OpenEXR.set_global_thread_count(min(len(os.sched_getaffinity(0)), 16))

MAX_MEGAPIXELS = 268.0  # 16384²; per file, over all the parts that are read


@dataclass
class ChannelInfo:
    part: int
    name: str  # as stored
    qualified: str  # with the part's layer and without the view, what roles match
    type: str
    sampling: tuple[int, int]


@dataclass
class PartInfo:
    index: int
    name: str
    view: str | None
    type: str
    data_window: tuple[int, int, int, int]  # x0, y0, x1, y1 (inclusive)
    display_window: tuple[int, int, int, int]
    channels: list[ChannelInfo]
    header: dict
    stored_channels: int = 0  # channels in the file, before choosing a view
    deep_bytes: int = 0  # a deep part's unpacked sample data, from its chunk headers (before decoding)
    samples: dict | None = None  # a deep part's decoded sample counts: total, max, empty pixels


@dataclass
class Layout:
    """What a file holds and how npr_post reads it."""

    path: Path
    parts: list[PartInfo]
    views: list[str]
    view: str | None
    roles: dict[str, list[ChannelInfo]] = field(default_factory=dict)
    assumptions: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)  # roles with two candidates, …

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the G-buffer it makes: the first part's display window."""
        x0, y0, x1, y1 = self.parts[0].display_window
        return x1 - x0 + 1, y1 - y0 + 1

    def describe(self) -> dict:
        return {
            "file": str(self.path),
            "parts": [{"index": p.index, "name": p.name, "view": p.view, "type": p.type,
                       "data_window": list(p.data_window), "display_window": list(p.display_window),
                       "channels": [{"name": c.name, "type": c.type, "sampling": list(c.sampling)}
                                    for c in p.channels],
                       **({"samples": p.samples} if p.samples is not None else {})} for p in self.parts],
            "views": self.views, "view": self.view,
            "roles": {role: [f"{self.parts[c.part].name or c.part}:{c.name}" if len(self.parts) > 1 else c.name
                             for c in chans] for role, chans in self.roles.items()},
            "assumptions": self.assumptions, "problems": self.problems,
        }


@contextlib.contextmanager
def binding_path(path: Path):
    """A name the OpenEXR binding can open: the path itself, or — for a file name that is not
    valid UTF-8, which the binding cannot pass on — the /proc name of an open descriptor."""
    text = str(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        fd = os.open(path, os.O_RDONLY)
        try:
            yield f"/proc/self/fd/{fd}"
        finally:
            os.close(fd)
        return
    yield text


@contextlib.contextmanager
def captured_output():
    """Collect what the binding prints (its warnings go to stdout and stderr, from C++ and
    Python alike) into a list of lines instead of the terminal. The redirection is the whole
    process's: it holds CONSOLE, which our other writers wait for (npr_post.core.console)."""
    lines: list[str] = []
    with CONSOLE, tempfile.TemporaryFile(mode="w+b") as sink:  # no other thread of ours writes meanwhile
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        saved = [os.dup(1), os.dup(2)]
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            with contextlib.redirect_stdout(io.StringIO()) as python_out, \
                    contextlib.redirect_stderr(io.StringIO()) as python_err:
                yield lines
        finally:
            for stream in (sys.stdout, sys.stderr):
                stream.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            text = sink.read(64 * 1024).decode("utf-8", "replace") + python_out.getvalue() + python_err.getvalue()
            lines.extend(text.splitlines())
            flush_held()  # what our writers held back meanwhile (still holding CONSOLE)


def _box(value) -> tuple[int, int, int, int]:
    (x0, y0), (x1, y1) = (np.asarray(v).reshape(2) for v in value)
    return int(x0), int(y0), int(x1), int(y1)


_PIXEL_TYPES = {0: "UINT", 1: "HALF", 2: "FLOAT"}


@dataclass
class RawHeader:
    """What the raw header bytes say, next to what the binding reports."""

    flags: int
    part_types: list[str | None]  # each part's `type` attribute, if any
    channel_types: list[dict[str, str]]  # each part's {channel: UINT/HALF/FLOAT}
    end: int | None = None  # where the headers end and the offset tables begin, if parsed


def raw_header(path: Path, limit: int = 1 << 22) -> RawHeader:
    """Parse the attribute lists of the headers (bounded by `limit` bytes).

    The binding's header-only channels carry no pixel type, and it accepts some
    headers that contradict themselves. This reads only names, types and the
    `type` and `channels` attributes, and stops quietly on anything odd: it
    describes, the binding validates.
    """
    with open(path, "rb") as handle:
        data = handle.read(limit)
    raw = RawHeader(int.from_bytes(data[4:8], "little") if len(data) >= 8 else 0, [], [])
    multipart = bool(raw.flags & 0x1000)
    offset = 8
    try:
        while offset < len(data) and data[offset] != 0:  # an empty header ends a multi-part list
            types: dict[str, str] = {}
            part_type = None
            while data[offset] != 0:
                name_end = data.index(b"\0", offset)
                kind_end = data.index(b"\0", name_end + 1)
                size = int.from_bytes(data[kind_end + 1:kind_end + 5], "little", signed=True)
                start = kind_end + 5
                name, offset = data[offset:name_end], start + size
                if size < 0 or offset > len(data):
                    return raw
                if name == b"type":
                    part_type = data[start:offset].rstrip(b"\0").decode("latin-1")
                if data[name_end + 1:kind_end] == b"chlist":
                    position = start
                    while position < offset and data[position] != 0:
                        end = data.index(b"\0", position)
                        code = int.from_bytes(data[end + 1:end + 5], "little")
                        types[data[position:end].decode("utf-8", "replace")] = _PIXEL_TYPES.get(code, "UNKNOWN")
                        position = end + 17
            raw.part_types.append(part_type)
            raw.channel_types.append(types)
            offset += 1
            if not multipart:
                raw.end = offset
                break
        else:
            if multipart and offset < len(data):
                raw.end = offset + 1  # the empty header that ends the list
    except (ValueError, IndexError):
        pass
    return raw


def _check_consistent(path: Path, raw: RawHeader) -> None:
    """Refuse single-part headers whose `type` contradicts the version flags."""
    if raw.flags & 0x1000 or not raw.part_types or raw.part_types[0] is None:
        return
    declared = raw.part_types[0]
    tiled, deep = bool(raw.flags & 0x200), bool(raw.flags & 0x800)
    expected = ("deeptile" if tiled else "deepscanline") if deep else ("tiledimage" if tiled else "scanlineimage")
    if declared != expected:
        raise InputError(f"'{path}' has a contradictory header: its type attribute says {declared} but its "
                         f"version flags say {expected}")


EXR_MAGIC = b"\x76\x2f\x31\x01"


def is_exr_file(path: Path) -> bool:
    """Whether the file starts with the EXR magic number (whatever its name)."""
    try:
        with open(path, "rb") as handle:
            return handle.read(4) == EXR_MAGIC
    except OSError:
        return False


def read_header(path: str | Path) -> list[PartInfo]:
    """Every part's header, checked against the raw bytes. No pixels are decoded."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"EXR file '{path}' {not_a_file(path)}")
    if not is_exr_file(path):
        raise InputError(f"'{path}' is not an EXR file (no EXR magic number)")
    try:
        with captured_output() as said:
            with binding_path(path) as name:
                exr = OpenEXR.File(name, separate_channels=True, header_only=True)
            raw_parts = list(exr.parts)
    except Exception as exc:  # RuntimeError, UnicodeDecodeError, MemoryError, …
        raise InputError(f"'{path}' has a damaged header: {_reason(exc, said)}") from None
    raw = raw_header(path)
    _check_consistent(path, raw)
    types = raw.channel_types
    parts = []
    for index, part in enumerate(raw_parts):
        try:
            header = part.header
            header = header() if callable(header) else header
            name = part.name() if callable(getattr(part, "name", None)) else str(getattr(part, "name", ""))
            kinds = types[index] if index < len(types) else {}
            channels = [ChannelInfo(index, c.name, c.name, kinds.get(c.name, "UNKNOWN"),
                                    (int(c.xSampling), int(c.ySampling))) for c in header["channels"]]
            kind = str(header.get("type", "scanlineimage")).split(".")[-1]
            info = PartInfo(index, name or "", header.get("view"), kind,
                            _box(header["dataWindow"]), _box(header["displayWindow"]), channels, header)
        except Exception as exc:
            raise InputError(f"'{path}': part {index} has a damaged header: {first_line(exc)}") from None
        info.stored_channels = len(channels)
        parts.append(info)
    if not parts:
        raise InputError(f"'{path}' has no parts")
    if any("deep" in p.type.lower() for p in parts):
        _deep_sizes(path, parts, raw)

    return parts


MAX_CHUNKS = 1 << 24


def _deep_sizes(path: Path, parts: list[PartInfo], raw: RawHeader) -> None:
    """Each deep part's unpacked sample bytes, summed from its chunks' headers, so that the
    limits hold before the binding decodes (and allocates) anything. The offset tables follow
    the headers; each deep chunk starts with [part number,] its y (or 4 tile numbers) and three
    64-bit sizes, the last the unpacked sample data's."""
    if raw.end is None:
        raise InputError(f"'{path}' has a damaged header: its end was not found")
    multipart = bool(raw.flags & 0x1000)
    size = path.stat().st_size
    with open(path, "rb") as handle:
        table = raw.end
        for part in parts:
            count = part.header.get("chunkCount")
            x0, y0, x1, y1 = part.data_window
            if count is None:  # required of deep files; else from the scanlines a chunk holds
                if "tile" in part.type.lower():
                    raise InputError(f"'{path}' has a damaged header: part {part.index} has no chunkCount")
                lines = {3: 16, 4: 32, 5: 16, 6: 32, 7: 256, 8: 256, 9: 32, 10: 256}.get(
                    int(getattr(part.header.get("compression"), "value", part.header.get("compression") or 0)), 1)
                count = -(-(y1 - y0 + 1) // lines)
            count = int(count)
            if count < 0 or count > MAX_CHUNKS or table + 8 * count > size:
                raise InputError(f"'{path}' has a damaged header: part {part.index}'s chunk count {count} "
                                 "does not fit the file")
            handle.seek(table)
            offsets = np.frombuffer(handle.read(8 * count), dtype="<u8")
            table += 8 * count
            if "deep" not in part.type.lower():
                continue
            prefix = (4 if multipart else 0) + (16 if "tile" in part.type.lower() else 4) + 24
            total = 0
            for offset in offsets.tolist():
                if offset + prefix > size:
                    raise InputError(f"'{path}' is damaged: part {part.index}'s deep chunk offset {offset} "
                                     "lies outside the file")
                handle.seek(offset + prefix - 8)
                unpacked = int.from_bytes(handle.read(8), "little")
                if unpacked > 1 << 50:
                    raise InputError(f"'{path}' is damaged: part {part.index} declares a deep chunk of "
                                     f"{unpacked} bytes")
                total += unpacked
            part.deep_bytes = total


def _reason(exc: BaseException, said: list[str]) -> str:
    detail = next((line.split(") ", 1)[-1] for line in said if "EXR_ERR" in line), None)
    return f"{first_line(exc)}" + (f" ({detail})" if detail else "")


def check_limits(layout: Layout, max_megapixels: float) -> None:
    # The binding decodes every part, whichever are used: all count toward the limit.
    used_parts = sorted({c.part for chans in layout.roles.values() for c in chans}
                        | {p.index for p in layout.parts if p.channels})
    pixels = 0
    deep_pixels = 0
    for part in layout.parts:
        x0, y0, x1, y1 = part.data_window
        pixels += max(0, x1 - x0 + 1) * max(0, y1 - y0 + 1) * part.stored_channels
        if "deep" in part.type.lower():
            # Deep samples count like flat ones (2 bytes a HALF sample counts as a whole one:
            # over-counting is safe), and the binding makes one array a pixel and channel.
            pixels += part.deep_bytes // 2
            deep_pixels += max(0, x1 - x0 + 1) * max(0, y1 - y0 + 1) * part.stored_channels
    for index in used_parts:
        part = layout.parts[index]
        x0, y0, x1, y1 = part.data_window
        width, height = x1 - x0 + 1, y1 - y0 + 1
        if width < 1 or height < 1:
            raise InputError(f"'{layout.path}': part {index} has an empty data window {width}x{height}")
        dx0, dy0, dx1, dy1 = part.display_window
        if (dx1 - dx0 + 1) * (dy1 - dy0 + 1) > max_megapixels * 1e6:
            raise InputError(f"'{layout.path}': display window {dx1 - dx0 + 1}x{dy1 - dy0 + 1} is over the "
                             f"{max_megapixels:g}-megapixel limit (raise it with --max-megapixels)")
    if pixels > max_megapixels * 1e6 * 4:
        raise InputError(f"'{layout.path}': its parts hold {pixels / 1e6:.0f} million samples, over "
                         f"4 x the {max_megapixels:g}-megapixel limit (raise it with --max-megapixels)")
    for role, chans in layout.roles.items():
        for channel in chans:
            if channel.sampling != (1, 1):
                raise InputError(f"'{layout.path}': channel '{channel.name}' ({role}) is sub-sampled "
                                 f"{channel.sampling[0]}x{channel.sampling[1]}; npr_post reads full-resolution "
                                 "data channels only")
    # Memory: the binding decodes every part (4 bytes a stored sample); each channel read is
    # placed in the display window (4 bytes a pixel); the G-buffer's roles and the float64
    # temporaries of the conventions take about 16 floats and 3 doubles a pixel more.
    dx0, dy0, dx1, dy1 = layout.parts[0].display_window
    display = max(0, dx1 - dx0 + 1) * max(0, dy1 - dy0 + 1)
    channels = sum(len(p.channels) for p in layout.parts)
    deep_bytes = sum(p.deep_bytes for p in layout.parts)
    require(pixels * 4 + display * (channels * 4 + 16 * 4 + 3 * 8) + deep_pixels * 128 + deep_bytes * 8,
            f"'{layout.path}' ({dx1 - dx0 + 1}x{dy1 - dy0 + 1}, {channels} channels)",
            "raise --max-memory, or read fewer channels (--map) of a smaller file", InputError)


class DisplayChannels(Mapping):
    """read_pixels' result: {qualified name: float32 (H, W) in the display window, NaN outside
    the channel's data window}, each placed when first asked for. `window` gives a channel's
    stored pixels and where they go without placing them: our own windowed files are packed
    straight from those (npr_post.io.exr.conventions)."""

    def __init__(self, display, windows: dict[str, tuple[np.ndarray, tuple]]):
        self.display = display
        self._windows = windows  # name → (pixels, data window)
        self._placed: dict[str, np.ndarray] = {}

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._placed:
            pixels, data = self._windows[name]
            self._placed[name] = _to_display(pixels, data, self.display)
        return self._placed[name]

    def __iter__(self):
        return iter(self._windows)

    def __len__(self) -> int:
        return len(self._windows)

    def window(self, name: str) -> tuple[np.ndarray, tuple[slice, slice] | None]:
        """(the channel's stored pixels that fall in the display window, the (rows, columns)
        of the display-window array they fill; None when none do)."""
        pixels, data = self._windows[name]
        return _stored_in_display(pixels, data, self.display)


def read_pixels(layout: Layout, every_channel: bool = False) -> DisplayChannels:
    """Decode the file and return {qualified name: float32 (H, W) in the display window}
    (a DisplayChannels).

    The role channels are kept (every channel of the view with `every_channel`, which
    `inspect` uses to find damage); each must have arrived whole.
    """
    chosen = [c for p in layout.parts for c in p.channels] if every_channel else \
        [c for chans in layout.roles.values() for c in chans]
    wanted = {(c.part, c.name): c for c in chosen}
    deep = {c.part for c in chosen if "deep" in layout.parts[c.part].type.lower()}
    try:
        with captured_output() as said:
            with binding_path(layout.path) as name:
                exr = OpenEXR.File(name, separate_channels=True)
            arrived = {}
            deep_arrived: dict[int, dict] = {index: {} for index in deep}
            for index, part in enumerate(exr.parts):
                channels = part.channels
                for name, channel in (channels.items() if isinstance(channels, dict) else []):
                    if index in deep:
                        deep_arrived[index][name] = channel.pixels  # every channel: A and Z composite the rest
                    elif (index, name) in wanted:
                        arrived[(index, name)] = channel.pixels
            for index, channels in deep_arrived.items():
                arrived.update({(index, name): pixels for name, pixels in flatten_deep(layout, index, channels).items()})
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"'{layout.path}' is damaged: {_reason(exc, said)}") from None
    out = {}
    for key, channel in wanted.items():
        pixels = arrived.get(key)
        part = layout.parts[channel.part]
        x0, y0, x1, y1 = part.data_window
        shape = (y1 - y0 + 1, x1 - x0 + 1)
        if pixels is None or not isinstance(pixels, np.ndarray) or pixels.shape != shape or pixels.dtype == object:
            detail = next((line for line in said if "Exception" in line or "EXR_ERR" in line), "")
            raise InputError(f"'{layout.path}' is damaged: channel '{channel.name}' of part {channel.part} did not "
                             f"arrive in full" + (f" ({detail.strip()[:160]})" if detail else ""))
        out[channel.qualified] = (pixels.astype(np.float32, copy=False), part.data_window)
    return DisplayChannels(layout.parts[0].display_window, out)


def flatten_deep(layout: Layout, index: int, channels: dict) -> dict[str, np.ndarray]:
    """A deep part's per-pixel samples → one float32 value a pixel and channel.

    OpenEXR's deep compositing, front to back: each pixel's samples sorted by Z (then ZBack),
    composited "over" on their premultiplied values (out += (1 − out.A) · sample), A included.
    Z (and ZBack) is not composited: it is the depth of the sample at which the composited
    alpha first reaches 0.5, else of the front sample; empty pixels are background (NaN, as
    outside the data window). Without an A channel every sample is opaque. Overlapping volume
    samples are not split. The note goes to `layout.assumptions`, the counts to `part.samples`.
    """
    part = layout.parts[index]
    x0, y0, x1, y1 = part.data_window
    shape = (y1 - y0 + 1, x1 - x0 + 1)
    pixels_n = shape[0] * shape[1]
    counts = None
    flat: dict[str, np.ndarray] = {}
    for name, pixels in channels.items():
        if not isinstance(pixels, np.ndarray) or pixels.shape != shape or pixels.dtype != object:
            raise InputError(f"'{layout.path}' is damaged: deep channel '{name}' of part {index} did not "
                             "arrive in full")
        cells = pixels.ravel()
        lengths = np.fromiter((0 if a is None else int(np.size(a)) for a in cells), dtype=np.int64, count=pixels_n)
        if counts is None:
            counts = lengths
        elif not np.array_equal(counts, lengths):
            raise InputError(f"'{layout.path}' is damaged: deep channel '{name}' of part {index} has other "
                             "sample counts than the part's other channels")
        present = [np.asarray(a, dtype=np.float32).ravel() for a in cells if a is not None and np.size(a)]
        flat[name] = np.concatenate(present) if present else np.zeros(0, np.float32)
    if counts is None:
        return {}
    total = int(counts.sum())
    part.samples = {"total": total, "max_per_pixel": int(counts.max(initial=0)),
                    "empty_pixels": int((counts == 0).sum())}
    pixel = np.repeat(np.arange(pixels_n), counts)
    names = {n.rsplit(".", 1)[-1]: n for n in flat}  # A, Z, ZBack of the part's (one) layer
    z_name, back_name, a_name = names.get("Z"), names.get("ZBack"), names.get("A")
    z = flat[z_name].astype(np.float64) if z_name else np.zeros(total)
    back = flat[back_name].astype(np.float64) if back_name else z
    order = np.lexsort((np.nan_to_num(back, nan=np.inf), np.nan_to_num(z, nan=np.inf), pixel))
    pixel = pixel[order]
    alpha = np.clip(np.nan_to_num(flat[a_name][order].astype(np.float64), nan=0.0), 0, 1) if a_name \
        else np.ones(total)
    # Transmittance in front of each sample: the segmented exclusive product of (1 − alpha), in logs.
    logs = np.log(np.maximum(1.0 - alpha, 1e-30))
    running = np.cumsum(logs)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    safe = np.minimum(starts, max(total - 1, 0))  # empty pixels repeat nothing
    before = np.repeat(running[safe] - logs[safe], counts) if total else np.zeros(0)  # the sum up to each pixel's first sample
    transmittance = np.exp(running - logs - before)
    out: dict[str, np.ndarray] = {}
    for name, values in flat.items():
        if name in (z_name, back_name):
            continue
        composited = np.bincount(pixel, weights=np.nan_to_num(values[order].astype(np.float64)) * transmittance,
                                 minlength=pixels_n)
        out[name] = np.where(counts > 0, composited, np.nan).astype(np.float32).reshape(shape)
    # The depth: the first sample at which the composited alpha reaches 0.5, else the front one.
    reached = (1.0 - transmittance * (1.0 - alpha)) >= 0.5
    rank = np.arange(total) - np.repeat(starts, counts)
    first_reached = np.full(pixels_n, np.iinfo(np.int64).max)
    np.minimum.at(first_reached, pixel[reached], rank[reached])
    chosen_rank = np.where(first_reached == np.iinfo(np.int64).max, 0, first_reached)
    chosen = np.where(counts > 0, starts + np.minimum(chosen_rank, np.maximum(counts - 1, 0)), 0)
    for name, values in ((z_name, z), (back_name, back)):
        if name is None:
            continue
        value = values[order][chosen] if total else np.zeros(pixels_n)
        out[name] = np.where(counts > 0, value, np.nan).astype(np.float32).reshape(shape)
    note = (f"deep part {index}{f' ({part.name})' if part.name else ''} flattened: {total} samples "
            f"(at most {part.samples['max_per_pixel']} a pixel) sorted by Z and composited front to back "
            "(over, premultiplied); Z is the depth where the composited alpha first reaches 0.5, else the "
            "front sample's")
    if note not in layout.assumptions:
        layout.assumptions.append(note)
    return out


def _to_display(pixels: np.ndarray, data, display) -> np.ndarray:
    """Place data-window pixels in the display window; uncovered pixels are NaN (background)."""
    if tuple(data) == tuple(display):
        return pixels
    dx0, dy0, dx1, dy1 = display
    out = np.empty((dy1 - dy0 + 1, dx1 - dx0 + 1), dtype=np.float32)
    stored, inside = _stored_in_display(pixels, data, display)
    for rows, columns in _around(inside, out.shape):
        out[rows, columns] = np.nan  # (each texel written once: a full NaN fill first cost as much again)
    if inside is not None:
        out[inside] = stored
    return out


def _stored_in_display(pixels: np.ndarray, data, display) -> tuple[np.ndarray, tuple[slice, slice] | None]:
    """(the pixels of data window `data` that fall in the display window, the (rows, columns)
    of the display-window array they fill; None when none do)."""
    sx0, sy0 = max(data[0], display[0]), max(data[1], display[1])
    sx1, sy1 = min(data[2], display[2]), min(data[3], display[3])
    if sx0 > sx1 or sy0 > sy1:
        return pixels[:0, :0], None
    inside = slice(sy0 - display[1], sy1 - display[1] + 1), slice(sx0 - display[0], sx1 - display[0] + 1)
    return pixels[sy0 - data[1]:sy1 - data[1] + 1, sx0 - data[0]:sx1 - data[0] + 1], inside


def _around(inside: tuple[slice, slice] | None, shape) -> list[tuple[slice, slice]]:
    """(rows, columns) of an array of `shape` outside its part (rows, columns) `inside`: the
    strips of core.bbox.outside (rows as texel y, as everywhere in npr_post's arrays)."""
    height, width = shape
    if inside is None:
        return [(slice(0, height), slice(0, width))]
    rows, columns = inside
    box = (columns.start, rows.start, columns.stop - columns.start, rows.stop - rows.start)
    return [(slice(y, y + h), slice(x, x + w)) for x, y, w, h in outside(box, (width, height))]
