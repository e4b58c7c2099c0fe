"""xdog: ink-wash shading from the extended difference of Gaussians (Winnemöller, Kyprianidis and
Olsen 2012, "XDoG: An eXtended difference-of-Gaussians compendium"), on the luminance of a colour.

    Y, A   = Rec. 709 luminance of the premultiplied colour (0.2126 R + 0.7152 G + 0.0722 B,
             i.e. a·Y of the straight colour) and its alpha; each finite, Y in [0, 1e30],
             A in [0, 1]
    G_s    = Gaussian of standard deviation s pixels, truncated at |offset| ≤ R and normalised
             over the (2R + 1) taps per axis, separable: along x, then along y; clamped borders
    T_s    = the tone seen by G_s: with `outline` the colour over white paper, G_s(Y) + (1 − G_s(A))
             (a surface darker than the paper gets an ink outline inside its silhouette); without,
             the surface's own tone, G_s(Y) / G_s(A) (normalised by the coverage; 1 where
             G_s(A) ≤ 1e-6): un-premultiplied, so a fractional rim is not darker than its surface
    D      = (1 + τ)·T_σ − τ·T_kσ              a sharpened tone: (1+τ)·G_σ − τ·G_kσ of a flat
                                               tone is the tone itself
    ink    = 0 where D ≥ ε, else tanh(φ·(ε − D))   (1 − Winnemöller's T_ε,φ(D) = 1 + tanh(φ(D − ε)))
    color  = mix(paper_color, ink_color, ink), premultiplied by the coverage
    wash   = ink (data, not multiplied by the coverage: as composite's `lines` it also draws the
             half of an outline that lies off the surface)

σ is in image-height units like line widths, σ_px = sigma · H / 480, so a look keeps its
proportions at any resolution; R = min(ceil(3·k·σ_px), MAX_RADIUS). R and the weights are
compile-time constants (specialize): the loops unroll and no pixel evaluates an exp (that halved
the node's time at 1080p), at the price of one program per (sigma, k, height). At the cap (k·σ_px
above 32/3 ≈ 10.7 px, e.g. sigma 3 at 1080p with one sample and k 1.6, sigma 1.5 at the default
2×2 samples, whose G-buffer is 2160 high) the wider Gaussian is truncated at 32 px and
renormalised, so its reach stops growing. The tanh argument is capped at 10 (tanh(10) is 1 in
float32), so Inf tones never make NaN.

Defaults (sigma 1.2, k 1.6, τ 10, ε 0.75, φ 4; chosen by eye on spot's toon and N·L shading at
256² to 512², composited over white) give a grey wash that deepens with the shading, a dark seam on
the dark side of each band edge and a light one on its bright side, and an outline inside the
silhouette about 2·sigma·H/480 px wide; φ 50 or more gives hard black-and-white ink, a larger τ
stronger seams, a larger ε ink on lighter tones. Ink and paper are black and white: neutral.

CPU twin: cv2.GaussianBlur with the same kernel size and σ, BORDER_REPLICATE (GL's clamp-to-edge);
GPU: shaders/xdog.glsl (two passes).
"""

from __future__ import annotations

import math

import numpy as np

from npr_post.core.units import REFERENCE_HEIGHT
from npr_post.graph.node_types import NodeType, Param, Socket, Stage, Tolerance
from npr_post.nodes._math import F32, clamp, finite, opencv, premultiply
from npr_post.nodes._sockets import COVERAGE_INPUT

MAX_RADIUS = 32  # Gaussian reach cap, pixels
LUMA = (0.2126, 0.7152, 0.0722)  # Rec. 709
TANH_CAP = 10.0
EMPTY = 1e-6  # normalised tone: below this blurred coverage there is no surface to average


def sigma_pixels(params, height: int) -> float:
    return float(params["sigma"]) * height / REFERENCE_HEIGHT


def reach(params, height: int) -> int:
    """R: ceil(3·k·σ_px) taps each side, at most MAX_RADIUS."""
    return min(int(math.ceil(3.0 * float(params["k"]) * sigma_pixels(params, height) - 1e-6)), MAX_RADIUS)


def kernel(params, height: int) -> np.ndarray:
    """(R + 1, 2) float64: the normalised 1D weights of G_σ and G_kσ at offsets 0…R, the closed
    form cv2.getGaussianKernel computes, exp(−i²/2s²) / Σ_{|j|≤R} exp(−j²/2s²). The shader gets
    them as constants (specialize), so no fragment evaluates an exp."""
    r = reach(params, height)
    offsets = np.arange(-r, r + 1, dtype=np.float64)
    columns = []
    for s in (sigma_pixels(params, height), sigma_pixels(params, height) * float(params["k"])):
        w = np.exp(-offsets * offsets / (2.0 * s * s))
        columns.append((w / w.sum())[r:])
    return np.stack(columns, axis=-1)


def glsl_kernel(params, height: int) -> str:
    return "vec2[](" + ", ".join(f"vec2({a:.9e}, {b:.9e})" for a, b in kernel(params, height)) + ")"


def blurred_tones(color: np.ndarray, params, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(T_σ, T_kσ), each (H, W), float32."""
    cv2 = opencv()
    c = finite(color)
    rgb = clamp(c[..., :3], 0.0, 1e30)
    y = (rgb[..., 0] * F32(LUMA[0]) + rgb[..., 1] * F32(LUMA[1]) + rgb[..., 2] * F32(LUMA[2])).astype(F32)
    a = clamp(c[..., 3], 0.0, 1.0)
    planes = np.ascontiguousarray(np.stack([y, a], axis=-1), dtype=F32)
    r = reach(params, height)
    s = sigma_pixels(params, height)
    tones = []
    for sigma in (s, s * float(params["k"])):
        blurred = cv2.GaussianBlur(planes, (2 * r + 1, 2 * r + 1), sigmaX=sigma, sigmaY=sigma,
                                   borderType=cv2.BORDER_REPLICATE)
        by, ba = blurred[..., 0], blurred[..., 1]
        if params["outline"]:
            tone = by + (F32(1) - ba)
        else:
            tone = np.where(ba > F32(EMPTY), by / np.where(ba > F32(EMPTY), ba, F32(1)), F32(1))
        tones.append(tone.astype(F32))
    return tones[0], tones[1]


def ink_amount(t_sigma: np.ndarray, t_k_sigma: np.ndarray, params) -> np.ndarray:
    tau, eps, phi = F32(params["tau"]), F32(params["epsilon"]), F32(params["phi"])
    d = ((F32(1) + tau) * t_sigma - tau * t_k_sigma).astype(F32)
    x = np.minimum(phi * (eps - d), F32(TANH_CAP))
    return np.where(d >= eps, F32(0), np.tanh(x)).astype(F32)


def xdog_cpu(inputs, params, frame):
    ink = ink_amount(*blurred_tones(inputs["color"], params, frame.height), params)
    paper = np.asarray(params["paper_color"], dtype=F32)
    ink_color = np.asarray(params["ink_color"], dtype=F32)
    rgb = (paper * (F32(1) - ink[..., None]) + ink_color * ink[..., None]).astype(F32)
    return {"color": premultiply(rgb, inputs["coverage"]), "wash": ink}


OUTPUTS = (
    Socket("color", "vec4", "paper and ink, linear RGB premultiplied by the coverage", color=True),
    Socket("wash", "float", "the ink amount in [0, 1] (data; not multiplied by the coverage)"),
)

XDOG = NodeType(
    name="xdog",
    doc="Ink wash from the extended difference of Gaussians (Winnemöller et al. 2012) of a colour's "
        "luminance: paper where the sharpened tone is above epsilon, ink deepening below it.",
    inputs=(
        Socket("color", "vec4", "premultiplied linear colour whose Rec. 709 luminance is the tone "
               "(toon.color, gbuffer.beauty; the albedo: a toon node with ambient 1 and the albedo input)",
               sampled=True),
        COVERAGE_INPUT,
    ),
    outputs=OUTPUTS,
    params=(
        Param("sigma", "float", 1.2, "standard deviation of the narrow Gaussian: sigma x height / 480 pixels",
              0.01, 20.0),
        Param("k", "float", 1.6, "ratio of the wide Gaussian's deviation to the narrow one's (1.6: the DoG "
              "approximates the Laplacian of Gaussian)", 1.0, 10.0),
        Param("tau", "float", 10.0, "sharpening strength: D = (1 + tau) G_sigma - tau G_k.sigma; 0 is a plain blur, "
              "larger values darken the dark side of each tone edge", 0.0, 100.0),
        Param("epsilon", "float", 0.75, "tone threshold: at or above it, paper; below it, ink", 0.0, 1.5),
        Param("phi", "float", 4.0, "steepness of the ink below epsilon: ink = tanh(phi (epsilon - D)); small: "
              "a soft wash, 50 or more: hard ink", 0.0, 1000.0),
        Param("outline", "bool", True, "the blur sees white paper beside the surface, so a surface darker than "
              "the paper gets an outline inside its silhouette; off: the surface's own tone alone"),
        Param("ink_color", "color", [0.0, 0.0, 0.0], "colour of full ink"),
        Param("paper_color", "color", [1.0, 1.0, 1.0], "colour where there is no ink"),
    ),
    cpu=xdog_cpu,
    # The ink's slope in the tones is φ·(1 + 2τ) at most: float32 rounding of the blurred tones
    # (about 1.3e-7, the GPU and OpenCV sum in different orders) grows by that much.
    tolerance={output: Tolerance(5e-4, 0.0, 0.0, "llvmpipe, seeds 0-3, smooth and stepped inputs: 2.2e-4 at "
                                                 "phi 50, tau 20 (slope 2050); 2.1e-5 at the defaults (slope 84)")
               for output in ("color", "wash")},
    example={"color": "gbuffer.beauty", "coverage": "gbuffer.coverage"},
    defines={"NPR_XDOG_LUMA": f"vec3({LUMA[0]}, {LUMA[1]}, {LUMA[2]})", "NPR_XDOG_EMPTY": f"{EMPTY:.1e}",
             "NPR_XDOG_TANH_CAP": f"{TANH_CAP:.1f}"},
    specialize=lambda params, height, objects: {"NPR_XDOG_REACH": reach(params, height),
                                                "NPR_XDOG_WEIGHTS": glsl_kernel(params, height)},
    stages=(
        Stage("xdog_blur_x", ("color",),
              (Socket("partial", "vec4", "(Y, A) blurred along x by G_sigma, then by G_k.sigma", sampled=True),),
              params=("sigma", "k"), reach=reach),
        Stage("xdog", ("coverage", "partial"), OUTPUTS, reach=reach),
    ),
)
