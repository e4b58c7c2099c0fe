"""paper: a seeded procedural sheet under the drawing, at a scale set in image-height units.

    q        = (pixel centre) · 480 / H                 position in image-height units: the same
                                                        sheet at any resolution
    grain    = clamp(0.5 + 0.35 · (n(q / g) + ½ n(2q / g)), 0, 1)      two octaves of gradient
                                                        noise, g = grain_size; 1 on the ridges
    fibre_j  = (1 − |n(R_j q ⊙ (0.2, 1) / f)|)¹²         thin streaks: the zero lines of noise
                                                        stretched 5× along R_j, f = fibre_size,
                                                        R_j turned by 17° + 60°·j, j = 0, 1, 2
    sheet    = paper_color · (1 − grain_amount · (1 − grain) − fibres · max_j fibre_j)
    k        = clamp(1 − (drawing.rgb + 1 − drawing.a), 0, 1)   what the drawing takes away from
                                                        white (premultiplied drawing over white)
    catch    = 1 − tooth · (1 − grain)                  pencil and ink catch on the ridges and
                                                        skip the valleys
    color    = (sheet · (1 − k · catch), 1)             the drawing multiplied onto the sheet: opaque
    without the sheet (`sheet` off, to composite over a plate), s = min(coverage, a) the share
    of the pixel the surface covers (white paper lies under the surface, the plate beside it):
    alpha    = s + (a − s) · catch                      ink beside the surface skips to the plate
    color    = (alpha − catch · (a − rgb), alpha)       on the surface it skips to white; over a
                                                        white plate: 1 − catch · (a − rgb), the
                                                        sheet's formula on a white, flat sheet

The sheet stays where it is when the drawing moves (as a real one does): it depends on the pixel,
not on the G-buffer. GPU: shaders/paper.glsl.
"""

from __future__ import annotations

import numpy as np

from npr_post.core.units import REFERENCE_HEIGHT
from npr_post.graph.node_types import NodeType, Param, Socket, Tolerance
from npr_post.nodes._math import F32, clamp, finite
from npr_post.nodes._sockets import COVERAGE_INPUT
from npr_post.nodes.noise import gradient_noise_2d

FIBRE_STRETCH = 0.2  # along-fibre scale: fibres 5× longer than wide
FIBRE_SHARPNESS = 12.0  # exponent that narrows the noise's zero lines to streaks
FIBRE_TURN, FIBRE_STEP = 17.0, 60.0  # fibre directions, degrees
# Each noise layer reads its own plane of the 2D noise.
GRAIN_PLANES = (0, 1)
FIBRE_PLANE = 2  # and 3, 4


def sheet_position(height: int, width: int) -> np.ndarray:
    """(H, W, 2) pixel centres × 480 / H: x right, y down, in image-height units."""
    rows, cols = np.mgrid[0:height, 0:width].astype(F32)
    scale = F32(REFERENCE_HEIGHT) / F32(height)
    return np.stack([(cols + F32(0.5)) * scale, (rows + F32(0.5)) * scale], axis=-1).astype(F32)


def paper_layers(q: np.ndarray, params) -> tuple[np.ndarray, np.ndarray]:
    """(grain, fibre), each (H, W), for sheet positions q."""
    seed = int(params["seed"])
    g = F32(max(params["grain_size"], 1e-3))
    grain = clamp(F32(0.5) + F32(0.35) * (gradient_noise_2d(q / g, GRAIN_PLANES[0], seed)
                                          + F32(0.5) * gradient_noise_2d(F32(2) * q / g, GRAIN_PLANES[1], seed)), 0.0, 1.0)
    f = F32(max(params["fibre_size"], 1e-3))
    fibre = np.zeros_like(grain)
    for j in range(3):
        a = np.radians(F32(FIBRE_TURN + FIBRE_STEP * j)).astype(F32)
        c, s = np.cos(a).astype(F32), np.sin(a).astype(F32)
        r = np.stack([(c * q[..., 0] + s * q[..., 1]) * F32(FIBRE_STRETCH), -s * q[..., 0] + c * q[..., 1]],
                     axis=-1).astype(F32) / f
        streak = (F32(1) - np.abs(gradient_noise_2d(r, FIBRE_PLANE + j, seed))).astype(F32)
        fibre = np.maximum(fibre, np.power(np.maximum(streak, F32(0)), F32(FIBRE_SHARPNESS)))
    return grain.astype(F32), fibre.astype(F32)


def paper_cpu(inputs, params, frame):
    drawing = finite(inputs["drawing"])
    grain, fibre = paper_layers(sheet_position(frame.height, frame.width), params)
    tone = F32(1) - F32(params["grain_amount"]) * (F32(1) - grain) - F32(params["fibres"]) * fibre
    sheet = np.asarray(params["paper_color"], F32) * tone[..., None]
    alpha = clamp(drawing[..., 3:], 0.0, 1.0)
    taken = clamp(F32(1) - (clamp(drawing[..., :3], -1e30, 1e30) + (F32(1) - alpha)), 0.0, 1.0)
    catch = (F32(1) - F32(params["tooth"]) * (F32(1) - grain))[..., None]
    if not params["sheet"]:
        surface = np.minimum(clamp(finite(inputs["coverage"]), 0.0, 1.0)[..., None], alpha)
        kept = surface + (alpha - surface) * catch
        rgb = kept - catch * (alpha - clamp(drawing[..., :3], -1e30, 1e30))
        return {"color": np.concatenate([rgb, kept], axis=-1).astype(F32)}
    rgb = sheet * (F32(1) - taken * catch)
    return {"color": np.concatenate([rgb, np.ones_like(alpha)], axis=-1).astype(F32)}


PAPER = NodeType(
    name="paper",
    doc="A seeded procedural paper sheet (grain and fibres, sized in image-height units) under the drawing; "
        "pencil and ink catch on its ridges.",
    inputs=(Socket("drawing", "vec4", "premultiplied colour drawn on the sheet (over white)"),
            Socket(COVERAGE_INPUT.name, "float", "surface coverage: without the sheet, where the ink lies on "
                   "white paper (unconnected: gbuffer.coverage)", optional=True, default=COVERAGE_INPUT.default)),
    outputs=(Socket("color", "vec4", "the sheet with the drawing, opaque (without the sheet: the drawing, "
                    "premultiplied, its ink broken by the tooth)", color=True),),
    params=(
        Param("paper_color", "color", [0.95, 0.95, 0.95], "paper colour"),
        Param("grain_size", "float", 4.0, "grain size, × image height / 480 pixels", 0.01, 1000.0),
        Param("grain_amount", "float", 0.08, "how much the grain darkens the valleys", 0.0, 1.0),
        Param("fibre_size", "float", 16.0, "fibre scale, × image height / 480 pixels", 0.01, 10000.0),
        Param("fibres", "float", 0.035, "how dark the fibres are", 0.0, 1.0),
        Param("tooth", "float", 0.45, "how much pencil and ink skip the grain's valleys (0: not at all)", 0.0, 1.0),
        Param("seed", "int", 7, "paper seed", 0, 2**31 - 1),
        Param("sheet", "bool", True, "draw the sheet (off: the drawing alone with its alpha, the tooth still "
              "breaking its strokes, to composite over a plate)"),
    ),
    cpu=paper_cpu,
    defines={"NPR_PAPER_FIBRE_STRETCH": FIBRE_STRETCH, "NPR_PAPER_FIBRE_SHARPNESS": FIBRE_SHARPNESS,
             "NPR_PAPER_FIBRE_TURN": FIBRE_TURN, "NPR_PAPER_FIBRE_STEP": FIBRE_STEP,
             "NPR_PAPER_GRAIN_PLANE_0": GRAIN_PLANES[0], "NPR_PAPER_GRAIN_PLANE_1": GRAIN_PLANES[1],
             "NPR_PAPER_FIBRE_PLANE": FIBRE_PLANE},
    tolerance={"color": Tolerance(2e-5, 0.0, 0.0, "llvmpipe, seeds 0-3: 1.8e-6 (the noise and pow)")},
    example={"drawing": "gbuffer.beauty", "coverage": "gbuffer.coverage"},
)
