"""Reading EXR G-buffers from any tool: safely, by channel name, with stated assumptions.

Three seams, one module each: `decode` (untrusted bytes → checked headers and
pixels), `roles` (which channels hold which SPEC §2 role) and `conventions`
(depth, normal and matrix conventions → npr_post's G-buffer).

    >>> layout = read_layout("shot.exr")        # header only: parts, views, roles
    >>> gbuffer = load_gbuffer("shot.exr")      # decoded, in npr_post's conventions
"""

from __future__ import annotations

from pathlib import Path

from npr_post.core.errors import InputError, UsageError
from npr_post.core.gbuffer import GBuffer
from npr_post.io.exr.conventions import DEPTH_CONVENTIONS, NORMAL_SPACES, gbuffer_from
from npr_post.io.exr.decode import (MAX_MEGAPIXELS, Layout, check_limits, is_exr_file, read_header,
                                    read_pixels)
from npr_post.io.exr.roles import check_usable, find_roles, qualify, views_of

EXTRA_ROLES = ("silhouette", "silhouette_proximity", "beauty", "albedo")  # what no G-buffer needs; every other role the nodes' defaults use

__all__ = ["DEPTH_CONVENTIONS", "MAX_MEGAPIXELS", "NORMAL_SPACES", "Layout", "check_usable", "gbuffer_from",
           "is_exr_file", "load_gbuffer", "read_layout", "read_pixels"]


def read_layout(path: str | Path, view: str | None = None, mapping: dict[str, str] | None = None,
                max_megapixels: float = MAX_MEGAPIXELS) -> Layout:
    """Read and check the header, choose the view, find the roles. No pixels are decoded."""
    path = Path(path)
    parts = read_header(path)
    views = views_of(parts)
    chosen = view if view is not None else (views[0] if views else None)
    if view is not None and view not in views:
        raise UsageError(f"'{path}' has no view '{view}' (views: {', '.join(views) or 'none'})")
    layout = Layout(path, parts, views, chosen)
    if len(views) > 1 and view is None:
        layout.assumptions.append(f"view '{chosen}' of {', '.join(views)} (choose another with --view)")
    qualify(layout)
    find_roles(layout, mapping or {})
    check_limits(layout, max_megapixels)
    return layout


def _keep_roles(layout: Layout, roles: set[str] | None) -> None:
    """Drop from the layout the extra roles (EXTRA_ROLES) that `roles` does not name; None
    keeps them all."""
    if roles is not None:
        layout.roles = {name: chans for name, chans in layout.roles.items()
                        if name not in EXTRA_ROLES or name in roles}


def load_gbuffer(path: str | Path, view: str | None = None, mapping: dict[str, str] | None = None,
                 depth_convention: str | None = None, normal_space: str | None = None,
                 max_megapixels: float = MAX_MEGAPIXELS, assumptions: list[str] | None = None,
                 relight: bool = False, roles: set[str] | None = None, on_layout=None) -> GBuffer:
    """Any EXR G-buffer → GBuffer in npr_post's conventions; what was assumed goes to `assumptions`.
    relight: the caller will recompute N·L (--light), so a file must have depth or normals.
    roles: the roles a pipeline reads; the extra ones it does not (silhouette, beauty, albedo)
    are then neither copied nor stacked (None: all that the file has).
    on_layout: called with the checked Layout before any pixel is decoded (a caller on another
    thread learns the size and the roles early: npr_post.tools.inputs.load_input)."""
    layout = read_layout(path, view, mapping, max_megapixels)
    _keep_roles(layout, roles)
    try:
        check_usable(layout, relight)
    except InputError:
        # No depth or normals found: a damaged file whose parts the binding dropped says so here
        # (naming the channel that did not arrive), rather than as missing roles.
        read_pixels(layout, every_channel=True)
        raise
    if on_layout is not None:
        on_layout(layout)
    return gbuffer_from(layout, read_pixels(layout), depth_convention, normal_space, assumptions)
