"""`npr-post inspect`: describe an EXR file — parts, views, channels, windows, the roles
found and what was assumed — decoding every channel once, so that damage is found too.

    >>> report, failure = inspect_file("shot.exr")
    >>> print("\\n".join(report_lines(report)))
"""

from __future__ import annotations

from pathlib import Path

from npr_post.core.errors import InputError
from npr_post.io.exr import check_usable, gbuffer_from, read_layout, read_pixels
from npr_post.tools.inputs import ExrOptions


def inspect_file(path: str | Path, options: ExrOptions = ExrOptions()) -> tuple[dict, InputError | None]:
    """(report, failure): everything that could be read, and what made the file unusable
    (damage, ambiguous roles, a failed conversion), or None. A header that cannot be read
    at all raises."""
    layout = read_layout(path, options.view, options.mapping, options.max_megapixels)
    report = layout.describe()
    try:
        planes = read_pixels(layout, every_channel=True)  # decodes everything once: finds damage
    except InputError as exc:
        return report, exc
    report["parts"] = layout.describe()["parts"]  # with deep parts' sample counts, now decoded
    if layout.problems:
        return report, InputError(f"'{path}': " + "; ".join(layout.problems))
    if not {"depth", "normal", "coverage"} & set(layout.roles):
        report["assumptions"].append("no depth, normals or alpha found: not a G-buffer npr_post can stylise")
        return report, None
    notes: list[str] = []
    try:
        check_usable(layout)
        gbuffer_from(layout, planes, options.depth_convention, options.normal_space, notes)
    except InputError as exc:
        return report, exc
    finally:
        report["assumptions"] = notes or report["assumptions"]
    return report, None


def report_lines(report: dict) -> list[str]:
    """The report as the lines `npr-post inspect` prints."""
    lines = [f"{report['file']}: {len(report['parts'])} part(s)"
             + (f", views {', '.join(report['views'])} (reading '{report['view']}')" if report["views"] else "")]
    for part in report["parts"]:
        lines.append(f"  part {part['index']} '{part['name']}' {part['type']}"
                     + (f" view {part['view']}" if part["view"] else "")
                     + f"  data window {part['data_window']}  display window {part['display_window']}")
        if "samples" in part:
            samples = part["samples"]
            lines.append(f"    deep samples: {samples['total']} (at most {samples['max_per_pixel']} a pixel, "
                         f"{samples['empty_pixels']} pixels empty)")
        for channel in part["channels"]:
            sampling = "" if channel["sampling"] == [1, 1] else f" sampled {channel['sampling']}"
            lines.append(f"    {channel['name']:<28} {channel['type']}{sampling}")
    for role, channels in report["roles"].items():
        lines.append(f"  role {role:<10} <- {', '.join(channels)}")
    for note in report["assumptions"]:
        lines.append(f"  assumed: {note}")
    return lines
