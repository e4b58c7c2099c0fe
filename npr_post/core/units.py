"""Line widths in image-height units (Freestyle's convention).

A width `W` means W × height / 480 pixels, so a look keeps its proportions at any
resolution; `Npx` is an absolute width in pixels.
"""

from __future__ import annotations

import math

from npr_post.core.errors import UsageError

REFERENCE_HEIGHT = 480.0
DEFAULT_LINE_WIDTH = "2"  # 2 × height / 480 pixels: 2.1 px at 512², 4.5 px at 1080p


def line_width_pixels(spec, height: int) -> float:
    """'2' → 2·height/480 pixels (Freestyle's relative width); '3px' → 3 pixels."""
    text = str(spec).strip().lower()
    absolute = text.endswith("px")
    try:
        value = float(text[:-2] if absolute else text)
    except ValueError:
        raise UsageError(f"line width '{spec}' is not a number (use e.g. 2 for 2×height/480, or 3px)") from None
    if not (value >= 0 and math.isfinite(value)):
        raise UsageError(f"line width must be zero or more, got '{spec}'")
    return value if absolute else value * height / REFERENCE_HEIGHT
