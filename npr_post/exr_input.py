"""Reading EXR G-buffers from any tool: safely, by channel name, with stated assumptions.

Every file is untrusted. The header is read first (the binding's header-only mode)
and checked — image size against a megapixel limit, deep and sub-sampled data
refused — before any pixel is decoded; the binding's own warnings are captured
instead of reaching the terminal, and every channel the header promised must
arrive whole. Roles (SPEC §2) are found by name, never by position:

    SPEC §2 / npr_post   A, Z, N.X/Y/Z, NdotL, UV.U/V, Pref.X/Y/Z, silhouette, id
    Blender multilayer   <layer>.Depth.Z, <layer>.Normal.X/Y/Z (world), <layer>.UV.U/V,
                         <layer>.IndexOB.X, <layer>.Combined.A (any view-layer name)
    Nuke                 depth.Z, bare Z, one layer per part (the part name is the layer)
    V-Ray                normals.X/Y/Z
    Arnold               Z, N.X/Y/Z or N.R/G/B, P.X/Y/Z or P.R/G/B (P stands in for Pref)
    plain                R, G, B, A, Z

Conventions (depth planar/Euclidean/NDC/inverse, normals camera/world/packed) come
from npr_post's own attributes when present, else from the layout and a heuristic
that says what it assumed; each can be overridden.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import from_exr_matrices
from .errors import InputError, UsageError, first_line
from .gbuffer import BACKGROUND_DEPTH, CHANNELS, ROLES, GBuffer

MAX_MEGAPIXELS = 268.0  # 16384²; per file, over all the parts that are read
DEPTH_CONVENTIONS = ("planar", "euclidean", "ndc", "inverse")
NORMAL_SPACES = ("camera", "world")

# Other tools' names by role, most specific first (see _PATTERNS).
_OTHER_LAYOUTS: dict[str, list[tuple[str, tuple[str, ...]]]] = {
    "coverage": [(r"(.+)\.Combined\.A", ()), (r"(.+)\.Alpha\.A", ())],
    "depth": [(r"(.+)\.Depth\.Z", ()), (r"(?i)(.*depth)\.Z", ()), (r"(?i)(.*depth)\.R", ())],
    "normal": [(r"N\.R", ("N.G", "N.B")), (r"(.+)\.Normal\.X", ("{0}.Normal.Y", "{0}.Normal.Z")),
               (r"(?i)(normals?)\.X", ("{0}.Y", "{0}.Z")), (r"(?i)(normals?)\.R", ("{0}.G", "{0}.B"))],
    "uv": [(r"(.+)\.UV\.U", ("{0}.UV.V",)), (r"(.+)\.UV\.X", ("{0}.UV.Y",))],
    "pref": [(r"P\.X", ("P.Y", "P.Z")), (r"P\.R", ("P.G", "P.B"))],
    "id": [(r"(.+)\.IndexOB\.X", ()), (r"(.+)\.IndexOB\.R", ())],
}


def _spec_names(role: str) -> tuple[str, tuple[str, ...]]:
    """SPEC §2's own channel names for a role (gbuffer.CHANNELS), as a candidate."""
    names = [name for name, (r, _) in sorted(CHANNELS.items(), key=lambda item: item[1][1] or 0)
             if r == role]
    return re.escape(names[0]), tuple(names[1:])


# Role → candidates, SPEC names first: a regular expression for the first channel's
# layer-qualified name, and the other components' names with {0} for its layer.
_PATTERNS = {role: [_spec_names(role), *_OTHER_LAYOUTS.get(role, [])] for role in ROLES}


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

    def describe(self) -> dict:
        return {
            "file": str(self.path),
            "parts": [{"index": p.index, "name": p.name, "view": p.view, "type": p.type,
                       "data_window": list(p.data_window), "display_window": list(p.display_window),
                       "channels": [{"name": c.name, "type": c.type, "sampling": list(c.sampling)}
                                    for c in p.channels]} for p in self.parts],
            "views": self.views, "view": self.view,
            "roles": {role: [f"{self.parts[c.part].name or c.part}:{c.name}" if len(self.parts) > 1 else c.name
                             for c in chans] for role, chans in self.roles.items()},
            "assumptions": self.assumptions, "problems": self.problems,
        }


@contextlib.contextmanager
def captured_output():
    """Collect what the binding prints (its warnings go to stdout and stderr, from C++ and
    Python alike) into a list of lines instead of the terminal."""
    import sys

    lines: list[str] = []
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as sink:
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
                break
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


def read_layout(path: str | Path, view: str | None = None, mapping: dict[str, str] | None = None,
                max_megapixels: float = MAX_MEGAPIXELS) -> Layout:
    """Read and check the header, choose the view, find the roles. No pixels are decoded."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise InputError(f"EXR file '{path}' does not exist")
    with open(path, "rb") as handle:
        if handle.read(4) != b"\x76\x2f\x31\x01":
            raise InputError(f"'{path}' is not an EXR file (no EXR magic number)")
    try:
        with captured_output() as said:
            exr = OpenEXR.File(str(path), separate_channels=True, header_only=True)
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

    views = _views(parts)
    chosen = view if view is not None else (views[0] if views else None)
    if view is not None and view not in views:
        raise UsageError(f"'{path}' has no view '{view}' (views: {', '.join(views) or 'none'})")
    layout = Layout(path, parts, views, chosen)
    if len(views) > 1 and view is None:
        layout.assumptions.append(f"view '{chosen}' of {', '.join(views)} (choose another with --view)")
    _qualify(layout)
    _find_roles(layout, mapping or {})
    _check_limits(layout, max_megapixels)
    return layout


def _reason(exc: BaseException, said: list[str]) -> str:
    detail = next((line.split(") ", 1)[-1] for line in said if "EXR_ERR" in line), None)
    return f"{first_line(exc)}" + (f" ({detail})" if detail else "")


def _views(parts: list[PartInfo]) -> list[str]:
    views: list[str] = []
    for part in parts:
        multi = part.header.get("multiView")
        if multi is not None:
            for item in (multi if isinstance(multi, (list, tuple)) else [multi]):
                if str(item) not in views:
                    views.append(str(item))
        if part.view and part.view not in views:
            views.append(str(part.view))
    return views


def _qualify(layout: Layout) -> None:
    """Give every channel of the chosen view its layer-qualified, view-free name."""
    others = [v for v in layout.views if v != layout.view]
    for part in layout.parts:
        if part.view is not None and part.view != layout.view:
            part.channels = []  # another view's part: not read
            continue
        layer = part.name
        for suffix in [f".{layout.view}"] + [f".{v}" for v in others] if layout.view else []:
            if layer.endswith(suffix):
                layer = layer[: -len(suffix)]
        layer = re.sub(r"[_.](main|left|right)$", "", layer)
        multi = part.header.get("multiView")
        multi = [str(v) for v in multi] if isinstance(multi, (list, tuple)) else []
        kept = []
        for channel in part.channels:
            pieces = channel.name.split(".")
            if any(piece in others for piece in pieces[:-1]):
                continue  # another view's channel in a multi-view part
            if multi and layout.view != multi[0] and not any(piece == layout.view for piece in pieces[:-1]):
                continue  # an unprefixed channel belongs to the default (first) view
            pieces = [p for p in pieces if p != layout.view or len(pieces) == 1]
            name = ".".join(pieces)
            if layer and layer.lower() not in ("rgba", "") and "." not in name and len(layout.parts) > 1:
                name = f"{layer}.{name}"
            channel.qualified = name
            kept.append(channel)
        part.channels = kept


def _find_roles(layout: Layout, mapping: dict[str, str]) -> None:
    channels = [c for p in layout.parts for c in p.channels]
    by_name: dict[str, list[ChannelInfo]] = {}
    for channel in channels:
        by_name.setdefault(channel.qualified, []).append(channel)
        by_name.setdefault(f"{layout.parts[channel.part].name}:{channel.name}", []).append(channel)
    for role, patterns in _PATTERNS.items():
        if role in mapping:
            names = [n.strip() for n in mapping[role].split(",")]
            components = ROLES[role][0]
            if len(names) != components:
                raise UsageError(f"--map {role}={mapping[role]}: {role} takes {components} channel"
                                 f"{'s' if components > 1 else ''}, got {len(names)}")
            found = []
            for name in names:
                match = by_name.get(name)
                if not match:
                    raise UsageError(f"--map {role}={mapping[role]}: '{layout.path}' has no channel '{name}'")
                found.append(match[0])
            layout.roles[role] = found
            continue
        candidates = []
        for first, others in patterns:
            for channel in channels:
                match = re.fullmatch(first, channel.qualified)
                if not match:
                    continue
                layer = match.group(1) if match.groups() else ""
                found = [channel] + [next((c for c in channels if c.part == channel.part
                                           and c.qualified == other.format(layer)), None) for other in others]
                if all(found):
                    candidates.append(found)
            if candidates:
                break  # earlier layouts win: SPEC names before the others
        if len(candidates) > 1:
            listed = " and ".join("+".join(c.qualified for c in cand) + _where(layout, cand[0]) for cand in candidates)
            layout.problems.append(f"two candidates for {role}: {listed}; choose one with --map {role}=NAME")
        elif candidates:
            layout.roles[role] = candidates[0]


def _where(layout: Layout, channel: ChannelInfo) -> str:
    return f" (part {channel.part} '{layout.parts[channel.part].name}')" if len(layout.parts) > 1 else ""


def _check_limits(layout: Layout, max_megapixels: float) -> None:
    # The binding decodes every part, whichever are used: all count toward the limit.
    used_parts = sorted({c.part for chans in layout.roles.values() for c in chans}
                        | {p.index for p in layout.parts if p.channels})
    pixels = 0
    for part in layout.parts:
        x0, y0, x1, y1 = part.data_window
        pixels += max(0, x1 - x0 + 1) * max(0, y1 - y0 + 1) * part.stored_channels
    for index in used_parts:
        part = layout.parts[index]
        x0, y0, x1, y1 = part.data_window
        width, height = x1 - x0 + 1, y1 - y0 + 1
        if width < 1 or height < 1:
            raise InputError(f"'{layout.path}': part {index} has an empty data window {width}x{height}")
        if "deep" in part.type.lower():
            raise InputError(f"'{layout.path}': part {index} holds deep data, which npr_post does not read "
                             "(flatten it first, e.g. with oiiotool --flatten)")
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


def read_pixels(layout: Layout, every_channel: bool = False) -> dict[str, np.ndarray]:
    """Decode the file and return {qualified name: float32 (H, W) in the display window}.

    The role channels are kept (every channel of the view with `every_channel`, which
    `inspect` uses to find damage); each must have arrived whole.
    """
    import OpenEXR

    chosen = [c for p in layout.parts for c in p.channels] if every_channel else \
        [c for chans in layout.roles.values() for c in chans]
    wanted = {(c.part, c.name): c for c in chosen if "deep" not in layout.parts[c.part].type.lower()}
    try:
        with captured_output() as said:
            exr = OpenEXR.File(str(layout.path), separate_channels=True)
            arrived = {}
            for index, part in enumerate(exr.parts):
                channels = part.channels
                for name, channel in (channels.items() if isinstance(channels, dict) else []):
                    if (index, name) in wanted:
                        arrived[(index, name)] = channel.pixels
    except Exception as exc:
        raise InputError(f"'{layout.path}' is damaged: {_reason(exc, said)}") from None
    display = layout.parts[0].display_window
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
        out[channel.qualified] = _to_display(pixels.astype(np.float32, copy=False), part.data_window, display)
    return out


def _to_display(pixels: np.ndarray, data, display) -> np.ndarray:
    """Place data-window pixels in the display window; uncovered pixels are NaN (background)."""
    if tuple(data) == tuple(display):
        return pixels
    dx0, dy0, dx1, dy1 = display
    out = np.full((dy1 - dy0 + 1, dx1 - dx0 + 1), np.nan, dtype=np.float32)
    x0, y0, x1, y1 = data
    sx0, sy0 = max(x0, dx0), max(y0, dy0)
    sx1, sy1 = min(x1, dx1), min(y1, dy1)
    if sx0 <= sx1 and sy0 <= sy1:
        out[sy0 - dy0:sy1 - dy0 + 1, sx0 - dx0:sx1 - dx0 + 1] = pixels[sy0 - y0:sy1 - y0 + 1, sx0 - x0:sx1 - x0 + 1]
    return out


def load_gbuffer(path: str | Path, view: str | None = None, mapping: dict[str, str] | None = None,
                 depth_convention: str | None = None, normal_space: str | None = None,
                 max_megapixels: float = MAX_MEGAPIXELS, assumptions: list[str] | None = None) -> GBuffer:
    """Any EXR G-buffer → GBuffer in npr_post's conventions; what was assumed goes to `assumptions`."""
    layout = read_layout(path, view, mapping, max_megapixels)
    check_usable(layout)
    return gbuffer_from(layout, read_pixels(layout), depth_convention, normal_space, assumptions)


def check_usable(layout: Layout) -> None:
    """Refuse a layout with ambiguous roles, or without depth or normals to stylise."""
    if layout.problems:
        raise InputError(f"'{layout.path}': " + "; ".join(layout.problems))
    if "depth" not in layout.roles and "normal" not in layout.roles:
        raise InputError(f"'{layout.path}' has neither depth nor normals that npr_post recognises (channels: "
                         f"{', '.join(c.qualified for p in layout.parts for c in p.channels)[:200]}); "
                         "name them with --map depth=NAME or --map normal=X,Y,Z")


def gbuffer_from(layout: Layout, planes: dict[str, np.ndarray], depth_convention: str | None = None,
                 normal_space: str | None = None, assumptions: list[str] | None = None) -> GBuffer:
    """The GBuffer of a checked layout from its decoded channels (read_pixels)."""
    header = layout.parts[min(c.part for chans in layout.roles.values() for c in chans)].header
    notes = layout.assumptions

    def role(name):
        chans = layout.roles.get(name)
        if not chans:
            return None
        arrays = [planes[c.qualified] for c in chans]
        return arrays[0] if len(arrays) == 1 else np.stack(arrays, axis=-1)

    world_to_camera, world_to_ndc = _matrices(header, notes)
    attributes = {k: v for k, v in header.items() if str(k).startswith("npr_post/")}
    light = header.get("npr_post/light")
    light = np.asarray(light if light is not None else (1.0, 1.0, 1.0), dtype=np.float64).reshape(3)
    light = light / max(float(np.linalg.norm(light)), 1e-30)
    required = [r for r in ("coverage", "depth", "normal", "ndotl", "uv", "pref", "id")]
    if (header.get("npr_post/depth") == "planar" and header.get("npr_post/normalSpace") == "camera"
            and all(r in layout.roles for r in required) and depth_convention in (None, "planar")
            and normal_space in (None, "camera")):
        # npr_post's own file: the arrays as stored, bit for bit.
        if assumptions is not None:
            assumptions.extend(notes)
        return GBuffer(**{r: role(r) for r in required}, silhouette=role("silhouette"),
                       world_to_camera=world_to_camera if world_to_camera is not None else np.eye(4),
                       world_to_ndc=world_to_ndc if world_to_ndc is not None else np.zeros((4, 4)),
                       light=light, uv_source=str(header.get("npr_post/uvSource", "mesh")), attributes=attributes)

    height, width = next(iter(planes.values())).shape
    depth = role("depth")
    coverage = role("coverage")
    if coverage is not None:
        coverage = (np.nan_to_num(coverage, nan=0.0) > 0.5).astype(np.float32)
        notes.append("coverage from alpha (> 0.5)")
    elif depth is not None:
        coverage = (np.isfinite(depth) & (depth > 0) & (depth < 1e9)).astype(np.float32)
        notes.append("coverage from depth: background where Z is 0, at least 1e9, Inf or NaN")
    else:
        normal = np.nan_to_num(role("normal"), nan=0.0)
        coverage = (np.abs(normal).sum(-1) > 0).astype(np.float32)
        notes.append("coverage from normals: background where N is 0")
    covered = coverage > 0

    if depth is not None:
        depth = _depth(depth, covered, depth_convention, world_to_camera, world_to_ndc, notes)
    else:
        depth = np.where(covered, np.float32(1.0), np.float32(BACKGROUND_DEPTH)).astype(np.float32)
        notes.append("no depth: a constant 1 on the surface (depth lines will not fire)")
    normal = role("normal")
    if normal is not None:
        normal = _normals(normal, covered, header, normal_space, world_to_camera, layout, notes)
    else:
        normal = np.zeros((height, width, 3), np.float32)
        normal[..., 2] = covered
        notes.append("no normals: facing the camera everywhere (flat shading)")
    ndotl = role("ndotl")
    if ndotl is None:
        ndotl = (normal.astype(np.float64) @ light).astype(np.float32)
        notes.append("N·L computed from the normals and the light (1,1,1 unless --light)")

    def surface(array, components):
        """Finite on the surface, 0 off it (SPEC §2's background)."""
        if array is None:
            return np.zeros((height, width) + ((components,) if components > 1 else ()), np.float32)
        mask = covered if array.ndim == 2 else covered[..., None]
        return np.where(mask & np.isfinite(array), array, 0).astype(np.float32)

    pref = role("pref")
    if pref is not None and layout.roles["pref"][0].qualified.startswith("P."):
        notes.append("Pref from P (world position): strokes stick to the surface only while it does not move")
    silhouette = role("silhouette")
    if assumptions is not None:
        assumptions.extend(notes)
    return GBuffer(
        coverage=coverage, depth=depth, normal=normal, ndotl=surface(ndotl, 1), uv=surface(role("uv"), 2),
        pref=surface(pref, 3), id=surface(role("id"), 1),
        world_to_camera=world_to_camera if world_to_camera is not None else np.eye(4),
        world_to_ndc=world_to_ndc if world_to_ndc is not None else np.zeros((4, 4)),
        light=light, uv_source="mesh" if role("uv") is not None else "none",
        silhouette=None if silhouette is None else np.nan_to_num(silhouette, nan=0.0).astype(np.float32),
        attributes=attributes,
    )


def _matrices(header: dict, notes: list[str]):
    """The header's worldToCamera and worldToNDC in our OpenGL conventions, or None each.

    Imath's row-vector M44f is transposed into column-vector form, then OpenEXR's meaning
    (camera.from_exr_matrices) is turned into ours. A matrix that is not a finite, invertible
    4x4 (worldToCamera: with a rotation part) is dropped, and that is said.
    """
    found = []
    for name in ("worldToCamera", "worldToNDC"):
        value = header.get(name)
        array = None if value is None else np.asarray(value, dtype=np.float64)
        if array is not None and (array.shape != (4, 4) or not np.isfinite(array).all()):
            notes.append(f"ignored {name}: not a finite 4x4 matrix")
            array = None
        found.append(None if array is None else array.T)
    world_to_camera, world_to_ndc = found
    if world_to_camera is not None:
        singular = abs(np.linalg.det(world_to_camera[:3, :3])) < 1e-12 or abs(np.linalg.det(world_to_camera)) < 1e-12
        if singular:
            notes.append("ignored worldToCamera: not invertible")
            world_to_camera = world_to_ndc = None
    if world_to_camera is None and world_to_ndc is not None:
        notes.append("ignored worldToNDC: it is only usable with worldToCamera")
        world_to_ndc = None
    return from_exr_matrices(world_to_camera, world_to_ndc)


def _depth(depth, covered, convention, world_to_camera, world_to_ndc, notes):
    if convention is None:
        convention = "planar"
        notes.append("planar depth (override with --depth-convention)")
    z = np.nan_to_num(depth.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    if convention == "inverse":
        z = np.where(z > 0, 1.0 / np.maximum(z, 1e-30), 0)
    elif convention in ("euclidean", "ndc"):
        if world_to_ndc is None or world_to_camera is None:
            raise InputError(f"{convention} depth needs the worldToCamera and worldToNDC matrices to convert")
        projection = world_to_ndc @ np.linalg.inv(world_to_camera)
        height, width = z.shape
        if convention == "ndc":
            # window depth d → z_ndc = 2d − 1; GL's perspective gives −z = P23 / (z_ndc + P22)
            denominator = 2 * z - 1 + projection[2, 2]
            z = projection[2, 3] / np.where(np.abs(denominator) > 1e-12, denominator, 1e-12)
        else:
            cols, rows = np.meshgrid((np.arange(width) + 0.5) / width, (np.arange(height) + 0.5) / height)
            rx = (cols * 2 - 1 + projection[0, 2]) / projection[0, 0]
            ry = (1 - rows * 2 + projection[1, 2]) / projection[1, 1]
            z = z / np.sqrt(rx * rx + ry * ry + 1)  # distance along the pixel's ray → planar depth
        notes.append(f"{convention} depth converted to planar")
    return np.where(covered & (z > 0), z, BACKGROUND_DEPTH).astype(np.float32)


def _normals(normal, covered, header, space, world_to_camera, layout, notes):
    n = np.nan_to_num(normal.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    on = n[covered]
    if on.size and on.min() >= 0 and np.abs(np.linalg.norm(2 * on - 1, axis=-1) - 1).mean() < 0.1:
        n = 2 * n - 1
        notes.append("packed [0, 1] normals unpacked (2n − 1)")
        on = n[covered]
    if space is None:
        if header.get("npr_post/normalSpace") in NORMAL_SPACES:
            space = header["npr_post/normalSpace"]
        elif any(".Normal." in c.qualified for c in layout.roles["normal"]):
            space = "world"
            notes.append("Blender normals are world space")
        else:
            facing = float((on[:, 2] > 0).mean()) if on.size else 1.0
            space = "camera" if facing > 0.6 else "world"
            notes.append(f"{space}-space normals ({facing:.0%} of them face +Z; override with --normal-space)")
    if space == "world":
        if world_to_camera is not None:
            n = n @ world_to_camera[:3, :3].T
            notes.append("world-space normals turned into camera space with worldToCamera")
        else:
            notes.append("world-space normals and no worldToCamera: the light is taken in the file's space")
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(length > 1e-12, n / np.maximum(length, 1e-12), 0)
    return np.where(covered[..., None], n, 0).astype(np.float32)
