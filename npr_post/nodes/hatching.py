"""hatching: pencil strokes that stick to the surface, at a constant density on screen.

Strokes are the level lines of a stroke coordinate A = F·D on the surface: F is the UVs
(direction 0), the rest position Pref (1: object space, triplanar) or Pref again with D taken
from the light (2), and D a direction per tone layer.

    direction 0, uv:      F = (u, v, 0),  D = (cos a, sin a, 0)
    direction 1, object:  F = Pref, three projections: D in the plane across each axis at angle a,
                          blended by w_j = |n_j|⁴ / Σ|n|⁴, n = dPref/dx × dPref/dy (object space,
                          from the G-buffer alone): no UV seams, no visible seam between axes;
                          w_j < MIN_WEIGHT is dropped and the rest renormalised
    direction 2, light:   F = Pref, D_1 = L, D_2 = normalize(L + e), D_3 = normalize(L − L × e)
                          (e ⟂ L, turned by `angle` about L; `cross_angle` unused): strokes are
                          the surface's slices across the light, iso-tone lines on round forms;
                          each family's rings sit where N ∥ D, in light its tone leaves blank
                          (N·L = 1 and 0.71)
    angles a: layer 1 `angle`, layer 2 angle + cross_angle, layer 3 angle + cross_angle / 2

Screen-space derivatives are differences of F between neighbouring pixels (a pass of its own,
not the 2×2 quads of fwidth, so the picture does not depend on where the image sits on screen):
central where both one-sided differences are within a factor 2 of each other, else the shorter
(the other crosses an occlusion); a neighbour off the image or off the surface is not used.
With g = (dF/dx·D, dF/dy·D) the strokes per pixel at unit spacing:

    P      = max(spacing · H / 480, 1.5) pixels         target stroke spacing, image-height units
                                                       (strokes closer than 0.75 px would slip
                                                       between the three filtered below)
    λ      = log2(P·|g|),  n = floor(λ),  t = λ − n      level: spacing 2ⁿ in F, P/2 … P pixels
    W      = noise_amount · 2^λ · noise(Pref · noise_scale)   wobble, in target spacings
    s_m    = (A + W) / 2^m  for m = n, n + 1           two nested octaves: s_{n+1} = s_n / 2, so the
                                                       coarse strokes are every other fine one
    ink    = (1 − t) · ink_n + t · ink_{n+1}           odd strokes fade out as a surface recedes
                                                       (tonal-art-map mip blending, Praun et al. 2001)

Each stroke k = round(s) (and k ± 1) is box-filtered over the pixel's footprint f = (|g_x| + |g_y|)/2^m:

    coverage = Σ_k δ · |[k − h_k, k + h_k] ∩ [s − f/2, s + f/2]| / f,   h_k = width_k / 2
    width_k  = w_i · τ(u) · (1 + pressure · ν)          pressure ν, a surface noise: where the pencil
    δ        = 1 − pressure · (1 − ν) / 2                presses, strokes are wider and darker
    u        = B · (P / L_px) / 2^m + φ_k,  B = F·E, E ⟂ D    along the stroke, in stroke lengths:
                                                       L_px = stroke_length · H / 480; a level's
                                                       strokes are L/P times their spacing long in
                                                       F, so L/2 … L pixels on screen at level n
                                                       and L … 2L at n + 1 where F is as dense
                                                       along E as across (foreshortened with the
                                                       surface where not); the breaks change only
                                                       where the levels blend
    τ(u)     = smoothstep over `taper` at both ends of [0, 1 − stroke_gap] in fract(u): tapered
               strokes with gaps; φ_k a hash of the stroke, the same at every level (k reduced to
               its odd part and the level raised to match, so a stroke keeps its breaks as it fades)

Tone layers, x = clamp(N·L, 0, 1):  w_i = stroke_width · clamp((tone_i − x) / tone_i, 0, 1) with
tone_1 = single_tone, tone_2 = cross_tone, tone_3 = third_tone; under the darkest, graphite
`shade` · clamp((third_tone − x) / third_tone, 0, 1)² fills between strokes, so the darkest tone
is dense strokes on grey, never solid ink with holes.

    ink = 1 − (1 − shade_x) · Π_i (1 − ink_i),   color = mix(paper_color, ink_color, ink)

GPU: shaders/hatching.glsl, one pass (it reads its neighbours' F).
"""

from __future__ import annotations

import numpy as np

from npr_post.core.units import REFERENCE_HEIGHT
from npr_post.graph.node_types import NodeType, Param, Socket, Tolerance
from npr_post.nodes._math import F32, clamp, finite, premultiply, smoothstep
from npr_post.nodes._sockets import COVERAGE_INPUT
from npr_post.nodes.noise import gradient_noise, hash3

DIRECTIONS = {"uv": 0, "object": 1, "light": 2}
LEVEL_RANGE = 16.0  # |λ| cap: a degenerate (constant) F gives finite, arbitrary strokes
STROKE_RANGE = 2.0 ** 23  # |s| cap, where float32 still holds whole numbers
MIN_SPACING = 1.5  # pixels: P's floor
TOP_LEVEL = 64  # the level of stroke 0, which is every level's stroke
MIN_WEIGHT = 0.02  # triplanar projections lighter than this are dropped, the rest renormalised
TAPER = 0.2  # share of a stroke's length over which each end tapers
PRESSURE_SCALE = 2.3  # pressure noise, relative to the wobble's noise_scale
SEED_PRESSURE = 1  # added to `seed` for the pressure noise


def field_derivatives(field: np.ndarray, valid: np.ndarray):
    """(dF/dx, dF/dy) by the rule of the module docstring; field (H, W, 3), valid (H, W) bool."""
    derivatives = []
    for axis in (1, 0):
        ahead = np.roll(field, -1, axis=axis) - field
        behind = field - np.roll(field, 1, axis=axis)
        ok_ahead, ok_behind = np.roll(valid, -1, axis=axis), np.roll(valid, 1, axis=axis)
        last = [slice(None)] * 2
        last[axis] = -1
        ok_ahead[tuple(last)] = False
        last[axis] = 0
        ok_behind[tuple(last)] = False
        a = np.linalg.norm(ahead, axis=-1).astype(F32)
        b = np.linalg.norm(behind, axis=-1).astype(F32)
        central = (F32(0.5) * (ahead + behind)).astype(F32)
        one_sided = np.where((ok_ahead & (~ok_behind | (a < b)))[..., None], ahead, behind)
        both_close = ok_ahead & ok_behind & (a <= F32(2) * b) & (b <= F32(2) * a)
        d = np.where(both_close[..., None], central, one_sided)
        d = np.where((ok_ahead | ok_behind)[..., None], d, F32(0))
        derivatives.append(d.astype(F32))
    return derivatives


def layer_directions(direction: int, angle: float, cross_angle: float, light) -> list[list[tuple]]:
    """Per tone layer, its projections as (D, E, axis) with E the along-stroke direction; axis
    j picks the triplanar weight (None: weight 1)."""
    angles = [angle, angle + cross_angle, angle + 0.5 * cross_angle]
    layers = []
    if direction == 2:
        ell = np.asarray(light, dtype=np.float64)
        ell = ell / max(np.linalg.norm(ell), 1e-30)
        helper = np.eye(3)[int(np.argmin(np.abs(ell)))]
        e1 = np.cross(ell, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(ell, e1)
        c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        e = c * e1 + s * e2  # turned by `angle` about L
        f = np.cross(ell, e)
        plus, minus = ell + e, ell - f
        for d, along in ((ell, e), (plus / np.linalg.norm(plus), f), (minus / np.linalg.norm(minus), e)):
            layers.append([(tuple(d), tuple(along), None)])
        return layers
    for a in angles:
        c, s = float(np.cos(np.radians(a))), float(np.sin(np.radians(a)))
        if direction == 0:
            layers.append([((c, s, 0.0), (-s, c, 0.0), None)])
        else:
            projections = []
            for axis, (u, v) in enumerate(((1, 2), (2, 0), (0, 1))):
                d, along = np.zeros(3), np.zeros(3)
                d[u], d[v] = c, s
                along[u], along[v] = -s, c
                projections.append((tuple(d), tuple(along), axis))
            layers.append(projections)
    return layers


def stroke_phase(k: np.ndarray, level: np.ndarray, layer: int, seed: int) -> np.ndarray:
    """φ in [0, 1) of stroke k at level `level`, the same for the stroke at every level: k's odd
    part and the level it first appears at are hashed."""
    k = k.astype(np.int32)
    magnitude = np.abs(k)
    lowest = magnitude & -magnitude  # lowest set bit
    v = np.where(k == 0, 0, np.log2(np.maximum(lowest, 1)).astype(np.int32))
    odd = np.where(k == 0, 0, k >> v)
    top = np.where(k == 0, TOP_LEVEL, level + v)
    cell = np.stack([odd, top, np.full_like(odd, layer)], axis=-1)
    return ((hash3(cell, seed) >> np.uint32(8)).astype(F32) / F32(2 ** 24)).astype(F32)


def taper(u: np.ndarray, gap: float) -> np.ndarray:
    """τ: 1 inside a stroke, easing to 0 over TAPER of its length at each end, 0 in the gap."""
    f = (u - np.floor(u)).astype(F32)
    end = F32(1 - gap)
    return (smoothstep(0.0, TAPER, f) * smoothstep(0.0, TAPER, end - f)).astype(F32)


def layer_ink(field, dx, dy, d, along, layer, params, height, wobble, press, dark):
    """One tone layer's ink in one projection, before its width scale: returns a function of the
    layer width w (H, W) → ink (H, W)."""
    d, along = np.asarray(d, F32), np.asarray(along, F32)
    spacing = np.maximum(F32(params["spacing"]) * F32(height) / F32(REFERENCE_HEIGHT), F32(MIN_SPACING))
    length = np.maximum(F32(params["stroke_length"]) * F32(height) / F32(REFERENCE_HEIGHT), F32(1e-3))
    a = (field @ d).astype(F32)
    gx, gy = (dx @ d).astype(F32), (dy @ d).astype(F32)
    gradient = np.sqrt(gx * gx + gy * gy).astype(F32)
    lam = clamp(np.log2(np.maximum(spacing * gradient, F32(1e-30))), -LEVEL_RANGE, LEVEL_RANGE)
    n = np.floor(lam)
    t = (lam - n).astype(F32)
    b = (field @ along).astype(F32)
    along_per_stroke = (b * (spacing / length)).astype(F32)  # B in stroke lengths at level 0
    shifted = (a + F32(params["noise_amount"]) * np.exp2(lam).astype(F32) * wobble).astype(F32)
    footprint = (np.abs(gx) + np.abs(gy)).astype(F32)

    def ink(width):
        total = np.zeros_like(a)
        for level, weight in ((n, F32(1) - t), (n + 1, t)):
            scale = np.exp2(-level).astype(F32)
            s = clamp(shifted * scale, -STROKE_RANGE, STROKE_RANGE)
            f = np.maximum(footprint * scale, F32(1e-4))
            k0 = np.floor(s + F32(0.5))
            u = clamp(along_per_stroke * scale, -STROKE_RANGE, STROKE_RANGE)
            level_ink = np.zeros_like(a)
            for offset in (-1, 0, 1):
                k = k0 + F32(offset)
                phase = stroke_phase(k, level.astype(np.int32), layer, params["seed"])
                half = F32(0.5) * width * taper(u + phase, params["stroke_gap"]) * press
                overlap = np.minimum(k + half, s + F32(0.5) * f) - np.maximum(k - half, s - F32(0.5) * f)
                level_ink += np.maximum(overlap, F32(0)) / f
            total += weight * np.minimum(level_ink, F32(1)) * dark
        return total.astype(F32)

    return ink


def hatching_cpu(inputs, params, frame):
    height = frame.height
    coverage = finite(inputs["coverage"])
    x = clamp(finite(inputs["ndotl"]), 0.0, 1.0)
    pref = clamp(finite(inputs["pref"]), -1e6, 1e6)  # bounded, so Inf inputs stay finite
    direction = int(params["direction"])
    if direction == 0:
        uv = clamp(finite(inputs["uv"]), -1e6, 1e6)
        field = np.concatenate([uv, np.zeros_like(uv[..., :1])], axis=-1).astype(F32)
    else:
        field = pref
    dx, dy = field_derivatives(field, coverage > 0)
    seed = int(params["seed"])
    noise_at = (pref * F32(params["noise_scale"])).astype(F32)
    wobble = gradient_noise(noise_at, seed)
    pressure = F32(params["pressure"])
    push = gradient_noise(noise_at * F32(PRESSURE_SCALE), seed + SEED_PRESSURE)
    press = np.maximum(F32(1) + pressure * push, F32(0)).astype(F32)
    dark = clamp(F32(1) - pressure * F32(0.5) * (F32(1) - push), 0.0, 1.0)
    weights = None
    if direction == 1:
        normal = np.cross(dx, dy).astype(F32)
        length = np.linalg.norm(normal, axis=-1, keepdims=True).astype(F32)
        normal = np.where(length > 0, normal / np.maximum(length, F32(1e-38)), F32(0)).astype(F32)
        n4 = (normal * normal) ** 2
        weights = (n4 / np.maximum(n4.sum(axis=-1, keepdims=True), F32(1e-30))).astype(F32)
        weights = np.where((n4.sum(axis=-1) > 0)[..., None], weights, F32(1.0 / 3.0)).astype(F32)
        weights = np.where(weights >= F32(MIN_WEIGHT), weights, F32(0))
        weights = (weights / weights.sum(axis=-1, keepdims=True)).astype(F32)
    layers = layer_directions(direction, params["angle"], params["cross_angle"], frame.object_light)
    tones = (params["single_tone"], params["cross_tone"], params["third_tone"])
    blank = np.ones_like(x)
    for layer, (projections, tone) in enumerate(zip(layers, tones)):
        width = _layer_width(x, tone, params["stroke_width"])
        if not width.any():
            continue
        ink = np.zeros_like(x)
        for d, along, axis in projections:
            weight = F32(1) if axis is None else weights[..., axis]
            ink += weight * layer_ink(field, dx, dy, d, along, layer, params, height, wobble, press, dark)(width)
        blank *= F32(1) - clamp(ink, 0.0, 1.0)
    shade = F32(params["shade"]) * _layer_width(x, params["third_tone"], 1.0) ** 2
    ink = (F32(1) - (F32(1) - shade) * blank)[..., None]
    paper = np.asarray(params["paper_color"], dtype=F32)
    pencil = np.asarray(params["ink_color"], dtype=F32)
    return {"color": premultiply(paper * (F32(1) - ink) + pencil * ink, coverage)}


def _layer_width(x, tone, full):
    """full · clamp((tone − x) / tone, 0, 1): a layer's width, 0 at its tone, `full` at x = 0."""
    if tone <= 0:
        return np.zeros_like(x)
    return (F32(full) * clamp((F32(tone) - x) / F32(tone), 0.0, 1.0)).astype(F32)


HATCHING = NodeType(
    name="hatching",
    doc="Pencil hatching: strokes on the surface (UV, object-space or light-aligned) at a constant density "
        "on screen, with pressure, tapered ends and tone layers added as the surface darkens.",
    inputs=(
        Socket("uv", "vec2", "texture coordinates (direction 0)", sampled=True),
        Socket("ndotl", "float", "signed N·L: the tone"),
        Socket("pref", "vec3", "rest position: object-space strokes, where the noise sticks", sampled=True),
        Socket(COVERAGE_INPUT.name, "float", "coverage (gbuffer.coverage): alpha, and which neighbours are surface",
               optional=True, default=COVERAGE_INPUT.default, sampled=True),
    ),
    outputs=(Socket("color", "vec4", "linear RGB, premultiplied by the coverage", color=True),),
    params=(
        Param("direction", "int", 1, "stroke directions: 0 UVs, 1 object space (triplanar on Pref, "
              "no UV seams), 2 slices across the light (iso-tone lines)", 0, 2),
        Param("spacing", "float", 3.0, "stroke spacing on screen, × image height / 480 pixels (at least 1.5 px)",
              0.5, 100.0),
        Param("angle", "float", 45.0, "stroke direction, degrees (direction 2: the turn about the light)",
              -360.0, 360.0),
        Param("cross_angle", "float", 90.0, "angle from the first strokes to the crossing ones, degrees "
              "(the third layer lies halfway; direction 2 ignores it)", -180.0, 180.0),
        Param("stroke_width", "float", 0.65, "stroke width at full darkness, as a share of the spacing", 0.0, 1.0),
        Param("single_tone", "float", 0.9, "N·L below which the first strokes appear", 0.0, 1.0),
        Param("cross_tone", "float", 0.5, "N·L below which crossing strokes appear (0: never)", 0.0, 1.0),
        Param("third_tone", "float", 0.25, "N·L below which a third direction and graphite shade appear "
              "(0: never)", 0.0, 1.0),
        Param("shade", "float", 0.45, "graphite between the strokes in the darkest tone", 0.0, 1.0),
        Param("stroke_length", "float", 80.0, "stroke length on screen, × image height / 480 pixels (strokes "
              "are half to twice it as the levels blend)", 0.5, 10000.0),
        Param("stroke_gap", "float", 0.12, "break between strokes, as a share of their length", 0.0, 0.9),
        Param("pressure", "float", 0.35, "how much stroke width and darkness vary along a stroke", 0.0, 1.0),
        Param("noise_amount", "float", 0.25, "stroke wobble, in stroke spacings", 0.0, 100.0),
        Param("noise_scale", "float", 4.0, "noise frequency per unit of rest position", 0.0, 1.0e6),
        Param("seed", "int", 1, "noise seed", 0, 2**31 - 1),
        Param("ink_color", "color", [0.06, 0.06, 0.06], "pencil colour (neutral graphite)"),
        Param("paper_color", "color", [1.0, 1.0, 1.0], "paper colour"),
    ),
    cpu=hatching_cpu,
    specialize=lambda params, height, objects: {"NPR_HATCH_DIRECTION": int(params["direction"])},
    defines={"NPR_HATCH_LEVEL_RANGE": f"{LEVEL_RANGE:.1f}", "NPR_HATCH_STROKE_RANGE": f"{STROKE_RANGE:.1f}",
             "NPR_HATCH_MIN_SPACING": f"{MIN_SPACING:.1f}",
             "NPR_HATCH_TOP_LEVEL": TOP_LEVEL, "NPR_HATCH_MIN_WEIGHT": MIN_WEIGHT, "NPR_HATCH_TAPER": TAPER,
             "NPR_HATCH_PRESSURE_SCALE": PRESSURE_SCALE, "NPR_HATCH_SEED_PRESSURE": f"{SEED_PRESSURE}u"},
    tolerance={"color": Tolerance(2e-3, 0.0, 0.02, "llvmpipe, seeds 0-1, all three directions: measured below")},
    example={"uv": "gbuffer.uv", "ndotl": "gbuffer.ndotl", "pref": "gbuffer.pref", "coverage": "gbuffer.coverage"},
    reach=lambda params, height: 1,  # the derivatives' neighbours
    zero_where="coverage",  # (its colour is premultiplied by it)
)
