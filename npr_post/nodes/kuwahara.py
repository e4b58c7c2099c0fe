"""kuwahara: the generalised Kuwahara filter (Papari, Petkov and Campisi 2007; the smooth sector
weights of Kyprianidis, Kang and Döllner 2009) on a premultiplied colour: a painterly, flat-patched
look that keeps edges sharp.

Each pixel's disk of radius R pixels is split into N = 8 overlapping sectors with smooth weights;
each sector's mean and spread is taken, and the output leans toward the sectors whose spread is
smallest (those that do not straddle an edge):

    K_i(o)  = g(|o|) · a_i(θ(o)) / Σ_o g · a_i          sector i's weights at offset o = (x, y) pixels
    g(ρ)    = exp(−ρ² / (2 (R/2)²)) for ρ ≤ R, else 0    Kyprianidis' radial Gaussian, σ_r = R/2
    a_i(θ)  = cos²(N/4 · φ) for |φ| < 2π/N, else 0,  φ = θ − 2πi/N wrapped to (−π, π]
              (a closed form for their sector indicator smoothed by a Gaussian: the lobes overlap
              their neighbours and Σ_i a_i = 1 everywhere, a partition of the disk; the centre
              pixel gives 1/N to each); weights below 1e-9 of the largest are set to 0
    m_i     = Σ_o K_i(o) · c(p + o)                       the sector's mean, c the RGBA colour
    s_i²    = Σ_o K_i(o) · c(p + o)² − m_i²               per channel (the GPU sums (c − c(p))², the
                                                           same value with less cancellation)
    σ_i     = sqrt(max(Σ_channels s_i², 0))               R, G, B and alpha: a sector across the
                                                           silhouette has a large alpha spread
    α_i     = ((1 + 255 σ_min) / (1 + 255 σ_i))^q        = (1 + 255 σ_i)^−q normalised by its largest
                                                           (σ in 8-bit steps, as Kyprianidis et al.)
    color   = Σ_i α_i m_i / Σ_i α_i

The colour is filtered premultiplied, so a sector that reaches past the rim averages transparent
black without darkening the straight colour, and its alpha spread keeps it from winning: the rim
stays where it was, with no dark or light halo. Input components are kept finite, colour in
[0, 65504] and alpha in [0, 1], so squares cannot overflow.

R = radius · H / 480 pixels (image-height units, like line widths), at most MAX_RADIUS = 12 px:
beyond that (radius above 5.3 at 1080p with one sample, 2.7 at the default 2×2 samples, whose
G-buffer is 2160 high) the disk stops growing. The kernel depends on R only; it is
computed once per R (sector_kernels) and given to both sides: the CPU twin takes the sector sums
with cv2.filter2D (BORDER_REPLICATE, GL's clamp-to-edge) in float64, the GPU gets the non-zero
weights as compile-time constants (specialize: one program per R in pixels), so both compute the
same discrete sum.

The anisotropic form (sectors on an ellipse along the local edge direction, a kernel that
changes per pixel) is a node of its own: anisotropic_kuwahara.
"""

from __future__ import annotations

import functools

import numpy as np

from npr_post.core.units import REFERENCE_HEIGHT
from npr_post.graph.node_types import NodeType, Param, Socket, Tolerance
from npr_post.nodes._math import F32, finite, opencv

SECTORS = 8
MAX_RADIUS = 12  # pixels
COLOR_MAX = 65504.0
CUTOFF = 1e-9  # weights below this share of the largest are 0 (and left out of the shader)


def radius_pixels(params, height: int) -> float:
    return min(float(params["radius"]) * height / REFERENCE_HEIGHT, float(MAX_RADIUS))


@functools.lru_cache(maxsize=16)
def sector_kernels(radius: float) -> np.ndarray:
    """(N, 2K + 1, 2K + 1) float64, K = ceil(R): K_i at row K + y, column K + x (y down, as image rows)."""
    reach = int(np.ceil(radius - 1e-9))
    y, x = np.mgrid[-reach:reach + 1, -reach:reach + 1].astype(np.float64)
    rho = np.hypot(x, y)
    sigma = max(radius / 2.0, 1e-6)
    radial = np.where(rho <= radius + 1e-9, np.exp(-rho * rho / (2.0 * sigma * sigma)), 0.0)
    theta = np.arctan2(y, x)
    kernels = []
    for i in range(SECTORS):
        phi = np.angle(np.exp(1j * (theta - 2.0 * np.pi * i / SECTORS)))  # wrapped to (−π, π]
        lobe = np.where(np.abs(phi) < 2.0 * np.pi / SECTORS, np.cos(SECTORS / 4.0 * phi) ** 2, 0.0)
        lobe[reach, reach] = 1.0 / SECTORS
        k = radial * lobe
        k[k < CUTOFF * k.max()] = 0.0
        kernels.append(k / k.sum())
    return np.stack(kernels)


def glsl_taps(radius: float) -> str:
    """The kernel as one line of GLSL macro calls: NPR_KT(x, y) fetches the tap at offset (x, y),
    NPR_KS(i, w) adds it to sector i with weight w; zero weights are left out."""
    kernels = sector_kernels(radius)
    reach = kernels.shape[1] // 2
    calls = []
    for row in range(kernels.shape[1]):
        for col in range(kernels.shape[2]):
            weights = kernels[:, row, col]
            if not weights.any():
                continue
            calls.append(f"NPR_KT({col - reach}, {row - reach})")
            calls += [f"NPR_KS({i}, {w:.9e})" for i, w in enumerate(weights) if w > 0]
    return " ".join(calls)


def clamped(color: np.ndarray) -> np.ndarray:
    """The colour kept finite, float64: colour in [0, COLOR_MAX], alpha in [0, 1]."""
    c = finite(color).astype(np.float64)
    c[..., :3] = np.clip(c[..., :3], 0.0, COLOR_MAX)
    c[..., 3] = np.clip(c[..., 3], 0.0, 1.0)
    return c


def sector_mix(means: np.ndarray, spreads: np.ndarray, q: float) -> np.ndarray:
    """Σ α_i m_i / Σ α_i with α_i = ((1 + 255 σ_min) / (1 + 255 σ_i))^q: sector means (S, H, W, 4)
    and spreads σ_i (S, H, W), float64 (npr_kuwahara_sector_mix in shaders/kuwahara_sectors.glsl)."""
    alpha = ((1.0 + 255.0 * spreads.min(axis=0)) / (1.0 + 255.0 * spreads)) ** float(q)
    return (alpha[..., None] * means).sum(axis=0) / alpha.sum(axis=0)[..., None]


def kuwahara_cpu(inputs, params, frame):
    cv2 = opencv()
    c = clamped(inputs["color"])
    squares = c * c
    means, spreads = [], []
    for k in sector_kernels(radius_pixels(params, frame.height)):
        m = cv2.filter2D(c, cv2.CV_64F, k, borderType=cv2.BORDER_REPLICATE)
        s2 = cv2.filter2D(squares, cv2.CV_64F, k, borderType=cv2.BORDER_REPLICATE) - m * m
        means.append(m)
        spreads.append(np.sqrt(np.maximum(s2.sum(axis=-1), 0.0)))
    return {"color": sector_mix(np.stack(means), np.stack(spreads), params["q"]).astype(F32)}


def _specialize(params, height, objects):
    return {"NPR_KUWAHARA_TAPS": glsl_taps(radius_pixels(params, height))}


KUWAHARA = NodeType(
    name="kuwahara",
    doc="Generalised Kuwahara filter (8 smooth sectors): each pixel takes the mean of its least varied "
        "sectors, a painterly look with sharp edges; premultiplied, so the rim neither darkens nor halos.",
    inputs=(Socket("color", "vec4", "premultiplied linear colour (toon.color, gbuffer.beauty, ...)", sampled=True),),
    outputs=(Socket("color", "vec4", "the filtered colour, premultiplied", color=True),),
    params=(
        Param("radius", "float", 2.5, f"sector radius: radius x height / 480 pixels (at most {MAX_RADIUS} px)",
              0.0, 100.0),
        Param("q", "float", 8.0, "sharpness: how strongly the least varied sectors win (0: the mean of the "
              "sector means, about a Gaussian blur of the disk; 8: Kyprianidis et al.'s choice)", 0.0, 32.0),
    ),
    cpu=kuwahara_cpu,
    # float32 sums on the GPU against the twin's float64 filter2D; the weights α_i amplify a
    # rounding of σ_i by q·255/(1 + 255σ_i), most where a sector is nearly flat.
    tolerance={"color": Tolerance(2e-4, 0.0, 0.0, "llvmpipe, seeds 0-3, smooth and stepped inputs, R 2-12 px: "
                                                 "8e-5 at most (R 12 px, q 8), 1e-6 at R 4 px")},
    example={"color": "gbuffer.beauty"},
    defines={"NPR_KUWAHARA_SECTORS": SECTORS, "NPR_KUWAHARA_COLOR_MAX": f"{COLOR_MAX:.1f}"},
    specialize=_specialize,
    reach=lambda params, height: int(np.ceil(radius_pixels(params, height) - 1e-9)),  # sector_kernels' K
)
