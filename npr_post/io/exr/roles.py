"""Naming roles: which channels of an EXR hold SPEC §2's roles, by name, never by position.

    SPEC §2 / npr_post   A, Z, N.X/Y/Z, NdotL, UV.U/V, Pref.X/Y/Z, silhouette, id
    Blender multilayer   <layer>.Depth.Z, <layer>.Normal.X/Y/Z (world), <layer>.UV.U/V,
                         <layer>.IndexOB.X, <layer>.Combined.A (any view-layer name)
    Nuke                 depth.Z, bare Z, one layer per part (the part name is the layer)
    V-Ray                normals.X/Y/Z
    Arnold               Z, N.X/Y/Z or N.R/G/B, P.X/Y/Z or P.R/G/B (P stands in for Pref)
    plain                R, G, B, A, Z

Views are chosen here too: one view of a multi-view file is read.
"""

from __future__ import annotations

import re

from npr_post.core.errors import InputError, UsageError
from npr_post.core.gbuffer import CHANNELS, ROLES
from npr_post.io.exr.decode import ChannelInfo, Layout, PartInfo

# Other tools' names by role, most specific first (see _PATTERNS).
_OTHER_LAYOUTS: dict[str, list[tuple[str, tuple[str, ...]]]] = {
    "coverage": [(r"(.+)\.Combined\.A", ()), (r"(.+)\.Alpha\.A", ())],
    "depth": [(r"(.+)\.Depth\.Z", ()), (r"(?i)(.*depth)\.Z", ()), (r"(?i)(.*depth)\.R", ())],
    "normal": [(r"N\.R", ("N.G", "N.B")), (r"(.+)\.Normal\.X", ("{0}.Normal.Y", "{0}.Normal.Z")),
               (r"(?i)(normals?)\.X", ("{0}.Y", "{0}.Z")), (r"(?i)(normals?)\.R", ("{0}.G", "{0}.B"))],
    "uv": [(r"(.+)\.UV\.U", ("{0}.UV.V",)), (r"(.+)\.UV\.X", ("{0}.UV.Y",))],
    "pref": [(r"P\.X", ("P.Y", "P.Z")), (r"P\.R", ("P.G", "P.B"))],
    "id": [(r"(.+)\.IndexOB\.X", ()), (r"(.+)\.IndexOB\.R", ())],
    # Blender's diffuse colour pass, V-Ray's diffuse filter, Arnold's albedo AOVs.
    "albedo": [(r"(.+)\.DiffCol\.R", ("{0}.DiffCol.G", "{0}.DiffCol.B")),
               (r"(?i)(.*VRayDiffuseFilter)\.R", ("{0}.G", "{0}.B")),
               (r"(?i)(diffuse_albedo)\.R", ("{0}.G", "{0}.B")), (r"(?i)(diffuse)\.R", ("{0}.G", "{0}.B"))],
    "beauty": [(r"(.+)\.Combined\.R", ("{0}.Combined.G", "{0}.Combined.B", "{0}.Combined.A")),
               (r"(?i)(rgba)\.R", ("{0}.G", "{0}.B", "{0}.A")), (r"R", ("G", "B", "A"))],
}


def _spec_names(role: str) -> tuple[str, tuple[str, ...]]:
    """SPEC §2's own channel names for a role (gbuffer.CHANNELS), as a candidate."""
    names = [name for name, (r, _) in sorted(CHANNELS.items(), key=lambda item: item[1][1] or 0)
             if r == role]
    return re.escape(names[0]), tuple(names[1:])


# Role → candidates, SPEC names first: a regular expression for the first channel's
# layer-qualified name, and the other components' names with {0} for its layer.
_PATTERNS = {role: [*([_spec_names(role)] if any(r == role for r, _ in CHANNELS.values()) else []),
                    *_OTHER_LAYOUTS.get(role, [])] for role in ROLES}


def views_of(parts: list[PartInfo]) -> list[str]:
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


def qualify(layout: Layout) -> None:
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


def find_roles(layout: Layout, mapping: dict[str, str]) -> None:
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


def check_usable(layout: Layout, relight: bool = False) -> None:
    """Refuse a layout with ambiguous roles, or with neither depth nor normals — unless it has a
    coverage (alpha), which then stylises as a flat card facing the camera; re-lighting such a
    card (`relight`, --light) is refused, as there is nothing to light."""
    if layout.problems:
        raise InputError(f"'{layout.path}': " + "; ".join(layout.problems))
    if "depth" not in layout.roles and "normal" not in layout.roles and "coverage" in layout.roles and relight:
        raise InputError(f"'{layout.path}' has neither depth nor normals to re-light with --light (channels: "
                         f"{', '.join(c.qualified for p in layout.parts for c in p.channels)[:160]}); drop --light "
                         "or name them with --map")
    if "depth" not in layout.roles and "normal" not in layout.roles and "coverage" not in layout.roles:
        raise InputError(f"'{layout.path}' has neither depth nor normals that npr_post recognises (channels: "
                         f"{', '.join(c.qualified for p in layout.parts for c in p.channels)[:200]}); "
                         "name them with --map depth=NAME or --map normal=X,Y,Z")
