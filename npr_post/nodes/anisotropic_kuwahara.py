"""anisotropic_kuwahara: the anisotropic Kuwahara filter (Kyprianidis, Kang and Döllner 2009) on a
premultiplied colour: kuwahara's 8 smooth sectors on an ellipse stretched along the local edge
direction, so strokes follow the shapes instead of forming round blobs.

    g_x, g_y = Sobel (3×3, clamped borders) of each of R, G, B, A (colour in [0, 65504], alpha in
               [0, 1], NaN → 0)
    (E, F, G) = Σ_channels (g_x², g_x g_y, g_y²), smoothed by a Gaussian of σ_t = tensor_sigma·H/480
               px (weights exp(−i²/2σ_t²) over |i| ≤ T = ceil(3σ_t), normalised; x, then y)
    A        = sqrt((E − G)² + 4F²) / (E + G)      anisotropy (λ1 − λ2)/(λ1 + λ2)
    ψ        = atan2(2F, E − G)/2 + π/2             the edge direction, across the gradient; from the
                                                    angle, not from an eigenvector λ1 − E, which cancels
               where E + G ≤ 1e-12 (flat): A = 0, ψ = π/2
    p(o)     = (u_x · α/(α + A), u_y · (α + A)/α),  u = o rotated by −ψ: offset o in the ellipse of
               semi-axes R(α + A)/α along the edge and Rα/(α + A) across it, mapped onto the disk of
               radius R (area R²π either way)
    w_i(o)   = g(|p|) · a_i(θ(p))                   a_i: kuwahara's cos² lobes (sector i centred
                                                    at iπ/4, Σ a_i = 1; the centre gives 1/8 each),
               computed without an angle: a_i = (1 + (−1)^i cos 4θ)/2 where z·(cos iπ/4, sin iπ/4) >
               cos(π/4), z = p/|p|, cos 4θ = Re(z⁴)
    g(ρ)     = exp(−ρ²/2(R/2)²) − exp(−2) for ρ < R, else 0: kuwahara's radial Gaussian lowered to
               reach 0 at R, so that a tap crossing the ellipse's edge as the ellipse turns carries no
               weight (the weights stay continuous in ψ and A)
    m_i, s_i² = Σ w_i c / Σ w_i,  Σ w_i c² / Σ w_i − m_i²  (the GPU sums c − c(p) for less
               cancellation), σ_i = sqrt(Σ_rgba s_i²)
    α_i      = ((1 + 255 σ_min) / (1 + 255 σ_i))^q,   color = Σ α_i m_i / Σ α_i

α (alpha, default 1 as in the paper) sets how far the ellipse stretches: semi-axes up to 2R and R/2
at A = 1; a large alpha gives kuwahara's disk. R = radius·H/480 px, at most MAX_RADIUS = 8 px, and
the taps are those of the square of half-size K = ceil(R(α + 1)/α) ≤ MAX_REACH = 16 px (the
largest semi-axis; specialize makes K and the tensor weights compile-time constants); the GPU
walks only each pixel's ellipse, row by row along its chords, which hold every tap of non-zero
weight (half the taps of its bounding box at 45°: 1.9 s instead of 3.6 s at 1080p here). It skips
even that where the square of half-size K + 1 holds no colour but 0 (off the surface, beyond the
filter's reach): the tensor passes carry the square's largest component in their w channel, and
the last pass returns 0 at once there. watercolor's last pass on spot at 1080p: 1585 → 377 ms
(hand-timed, the executor's per-pass timings), the same bytes.

The weights change per pixel, so no OpenCV filter forms the sector sums: the CPU twin computes
the tensor with cv2.Sobel and cv2.GaussianBlur (BORDER_REPLICATE, GL's clamp-to-edge) and the
sums tap by tap over edge-padded shifts, in float64; GPU: shaders/anisotropic_kuwahara.glsl.
"""

from __future__ import annotations

import math

import numpy as np

from npr_post.core.units import REFERENCE_HEIGHT
from npr_post.graph.node_types import NodeType, Param, Socket, Stage, Tolerance
from npr_post.nodes._math import F32, opencv
from npr_post.nodes.kuwahara import COLOR_MAX, SECTORS, clamped, sector_mix

MAX_RADIUS = 8.0  # pixels
MAX_REACH = 16  # pixels: the largest semi-axis
MAX_TENSOR_REACH = 16
# A tensor trace E + G at or below this (a gradient of 1e-6 a pixel) is flat: a disk, unturned. Far
# from every edge the smoothed tensor holds only the Gaussian's tails, rounded differently in
# float32 and float64, whose orientation would be noise.
FLAT = 1e-12
HALF_WIDTH = math.cos(math.pi / 4)  # a lobe reaches π/4 either side of its centre
CENTRES = [(math.cos(i * math.pi / 4), math.sin(i * math.pi / 4)) for i in range(SECTORS)]


def radius_pixels(params, height: int) -> float:
    return min(float(params["radius"]) * height / REFERENCE_HEIGHT, MAX_RADIUS)


def reach(params, height: int) -> int:
    """K: the largest semi-axis R(α + 1)/α in whole pixels, at most MAX_REACH."""
    alpha = float(params["alpha"])
    return min(int(math.ceil(radius_pixels(params, height) * (alpha + 1.0) / alpha - 1e-9)), MAX_REACH)


def tensor_sigma_pixels(params, height: int) -> float:
    return float(params["tensor_sigma"]) * height / REFERENCE_HEIGHT


def tensor_kernel(params, height: int) -> np.ndarray:
    """The normalised 1D Gaussian of the tensor smoothing at offsets 0…T (cv2.getGaussianKernel's
    closed form for ksize 2T + 1), float64."""
    s = tensor_sigma_pixels(params, height)
    t = min(int(math.ceil(3.0 * s - 1e-6)), MAX_TENSOR_REACH)
    offsets = np.arange(-t, t + 1, dtype=np.float64)
    w = np.exp(-offsets * offsets / (2.0 * s * s))
    return (w / w.sum())[t:]


def orientation(c: np.ndarray, params, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(ψ, A) per pixel from the smoothed structure tensor of the clamped colour c (H, W, 4)."""
    cv2 = opencv()
    gx = cv2.Sobel(c, cv2.CV_64F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(c, cv2.CV_64F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    tensor = np.stack([(gx * gx).sum(-1), (gx * gy).sum(-1), (gy * gy).sum(-1)], axis=-1)
    weights = tensor_kernel(params, height)
    t = len(weights) - 1
    tensor = cv2.GaussianBlur(tensor, (2 * t + 1, 2 * t + 1), sigmaX=tensor_sigma_pixels(params, height),
                              sigmaY=tensor_sigma_pixels(params, height), borderType=cv2.BORDER_REPLICATE)
    e, f, g = tensor[..., 0], tensor[..., 1], tensor[..., 2]
    total = e + g
    some = total > FLAT
    anisotropy = np.where(some, np.sqrt((e - g) ** 2 + 4 * f * f) / np.where(some, total, 1.0), 0.0)
    psi = np.where(some, 0.5 * np.arctan2(2 * f, e - g), 0.0) + np.pi / 2
    return psi, np.clip(anisotropy, 0.0, 1.0)


def anisotropic_kuwahara_cpu(inputs, params, frame):
    c = clamped(inputs["color"])
    height, width = c.shape[:2]
    psi, anisotropy = orientation(c, params, frame.height)
    r = radius_pixels(params, frame.height)
    k = reach(params, frame.height)
    alpha = float(params["alpha"])
    sx, sy = alpha / (alpha + anisotropy), (alpha + anisotropy) / alpha
    cos, sin = np.cos(psi), np.sin(psi)
    sigma = max(r / 2.0, 1e-6)
    floor_weight = math.exp(-r * r / (2.0 * sigma * sigma)) if r > 0 else 0.0
    padded = np.pad(c, ((k, k), (k, k), (0, 0)), mode="edge")  # BORDER_REPLICATE
    w_sum = np.zeros((SECTORS, height, width))
    m_sum = np.zeros((SECTORS, height, width, 4))
    s_sum = np.zeros((SECTORS, height, width, 4))
    for y in range(-k, k + 1):
        for x in range(-k, k + 1):
            d = padded[k + y:k + y + height, k + x:k + x + width] - c
            if x == 0 and y == 0:
                g = np.full((height, width), 1.0 - floor_weight if r > 0 else 1.0)
                lobes = [(i, np.full((height, width), 1.0 / SECTORS)) for i in range(SECTORS)]
            else:
                px = (cos * x + sin * y) * sx
                py = (-sin * x + cos * y) * sy
                rho2 = px * px + py * py
                g = np.where(rho2 < r * r, np.exp(-rho2 / (2.0 * sigma * sigma)) - floor_weight, 0.0)
                if not g.any():
                    continue
                # the lobes without an angle: z = p/|p|, cos 4θ = Re(z⁴), sector i's lobe
                # (1 + (−1)^i cos 4θ)/2 within π/4 of its centre (z·centre_i > cos π/4), as the GPU
                rho = np.sqrt(np.where(rho2 > 0, rho2, 1.0))
                zx, zy = px / rho, py / rho
                c4 = (zx * zx - zy * zy) ** 2 - (2 * zx * zy) ** 2
                lobes = [(i, np.where(zx * cx + zy * cy > HALF_WIDTH, 0.5 + (0.5 if i % 2 == 0 else -0.5) * c4, 0.0))
                         for i, (cx, cy) in enumerate(CENTRES)]
            for i, lobe in lobes:
                w = g * lobe
                w_sum[i] += w
                m_sum[i] += w[..., None] * d
                s_sum[i] += w[..., None] * d * d
    m = m_sum / w_sum[..., None]
    spread = np.sqrt(np.maximum((s_sum / w_sum[..., None] - m * m).sum(-1), 0.0))
    return {"color": sector_mix(m + c, spread, params["q"]).astype(F32)}


def _specialize(params, height, objects):
    weights = tensor_kernel(params, height)
    return {"NPR_AK_REACH": reach(params, height), "NPR_AK_TENSOR_REACH": len(weights) - 1,
            "NPR_AK_TENSOR_WEIGHTS": "float[](" + ", ".join(f"{w:.9e}" for w in weights) + ")"}


def _reach(params, height: int) -> int:
    """How far the tensor's smoothing and the filter read (Stage.reach): the larger of K and
    the tensor kernel's reach, the loop bounds specialize gives the shader."""
    return max(reach(params, height), len(tensor_kernel(params, height)) - 1)  # (the weights' text unformatted)


OUTPUTS = (Socket("color", "vec4", "the filtered colour, premultiplied", color=True),)

ANISOTROPIC_KUWAHARA = NodeType(
    name="anisotropic_kuwahara",
    doc="Anisotropic Kuwahara filter (Kyprianidis et al. 2009): kuwahara's 8 smooth sectors on an ellipse "
        "stretched along the local edge direction, so the paint strokes follow the shapes.",
    inputs=(Socket("color", "vec4", "premultiplied linear colour (toon.color, gbuffer.beauty, ...)", sampled=True),),
    outputs=OUTPUTS,
    params=(
        Param("radius", "float", 2.5, f"radius of the disk the ellipse maps onto: radius x height / 480 pixels (at "
              f"most {MAX_RADIUS:g} px)", 0.0, 100.0),
        Param("q", "float", 8.0, "sharpness: how strongly the least varied sectors win (as kuwahara)", 0.0, 32.0),
        Param("alpha", "float", 1.0, "how little the ellipse stretches: semi-axes R(alpha + A)/alpha and "
              "R alpha/(alpha + A) for anisotropy A in [0, 1] (1: up to 2R by R/2; large: a disk)", 0.1, 100.0),
        Param("tensor_sigma", "float", 1.0, "smoothing of the structure tensor: a Gaussian of tensor_sigma x "
              "height / 480 pixels (larger: steadier stroke directions)", 0.05, 50.0),
    ),
    cpu=anisotropic_kuwahara_cpu,
    # The orientation is ill-conditioned where the tensor is nearly isotropic (a corner, E ≈ G and
    # F ≈ 0): there float32 may turn the sectors differently from float64, hence a small budget.
    tolerance={"color": Tolerance(1e-4, 0.0, 0.001, "llvmpipe, seeds 0-3, smooth and stepped inputs, R 4-8 px, "
                                                    "sigma_t 1-2.7 px: 2e-5 at most; with sigma_t 0.1 px one "
                                                    "corner pixel in 3000 differed by 0.2")},
    example={"color": "gbuffer.beauty"},
    defines={"NPR_KUWAHARA_SECTORS": SECTORS, "NPR_KUWAHARA_COLOR_MAX": f"{COLOR_MAX:.1f}",
             "NPR_AK_FLAT": f"{FLAT:.1e}", "NPR_AK_MAX_RADIUS": f"{MAX_RADIUS:.1f}", "NPR_REFERENCE_HEIGHT": f"{REFERENCE_HEIGHT:.1f}"},
    specialize=_specialize,
    stages=(
        Stage("anisotropic_kuwahara_tensor", ("color",),
              (Socket("tensor", "vec4", "structure tensor (E, F, G) of the colour, from Sobel; w: the "
                      "3x3's largest colour component", sampled=True),),
              params=(), reach=lambda params, height: 1),
        # radius and alpha set the reach of the w channel (the shader's early return).
        Stage("anisotropic_kuwahara_tensor_x", ("tensor",),
              (Socket("tensor_x", "vec4", "the tensor smoothed along x; w: the largest of tensor.w within "
                      "K along x", sampled=True),),
              params=("radius", "alpha", "tensor_sigma"), reach=_reach),
        Stage("anisotropic_kuwahara", ("color", "tensor_x"), OUTPUTS, reach=_reach),
    ),
)
