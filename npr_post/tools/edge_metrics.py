"""Scoring one line map against another: precision, recall and F1 with a pixel tolerance.

A predicted line pixel counts as correct when a reference line pixel lies within
`tolerance` pixels (a disk), and a reference pixel counts as found when a predicted
one does — the usual boundary-matching relaxation (as in BSDS-style edge benchmarks,
without the one-to-one assignment). Maps are binarised at `threshold`.
"""

from __future__ import annotations

import math

from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass
class EdgeScores:
    precision: float
    recall: float
    f1: float
    predicted: int  # line pixels in the prediction
    reference: int  # line pixels in the reference

    def as_dict(self) -> dict:
        return asdict(self)


def _disk(radius: int) -> np.ndarray:
    size = 2 * radius + 1
    y, x = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    return (x * x + y * y <= radius * radius).astype(np.uint8).reshape(size, size)


def edge_scores(predicted: np.ndarray, reference: np.ndarray, tolerance: int = 1,
                threshold: float = 0.5, precision_tolerance: int | None = None) -> EdgeScores:
    """Scores of `predicted` against `reference`, both (H, W) line coverages: a predicted line
    pixel is right within `precision_tolerance` (default `tolerance`) of a reference one, a
    reference pixel found within `tolerance` of a predicted one."""
    pred = np.asarray(predicted) >= threshold
    ref = np.asarray(reference) >= threshold
    kernel = _disk(max(0, int(tolerance)))
    wide = kernel if precision_tolerance is None else _disk(max(0, int(precision_tolerance)))
    near_ref = cv2.dilate(ref.astype(np.uint8), wide, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
    near_pred = cv2.dilate(pred.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
    n_pred, n_ref = int(pred.sum()), int(ref.sum())
    # Empty against empty is perfect agreement; empty against lines finds nothing.
    precision = float((pred & near_ref).sum() / n_pred) if n_pred else (1.0 if n_ref == 0 else 0.0)
    recall = float((ref & near_pred).sum() / n_ref) if n_ref else (1.0 if n_pred == 0 else 0.0)
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return EdgeScores(precision, recall, f1, n_pred, n_ref)


def difference_clusters(a: np.ndarray, b: np.ndarray, tolerance: float = 0.05, limit: int = 5) -> dict:
    """Where two maps differ by more than `tolerance`: share, count and the largest clusters' boxes."""
    differ = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)) > tolerance
    count, labels, stats, _ = cv2.connectedComponentsWithStats(differ.astype(np.uint8), connectivity=8)
    clusters = sorted(({"pixels": int(s[cv2.CC_STAT_AREA]), "x": int(s[cv2.CC_STAT_LEFT]), "y": int(s[cv2.CC_STAT_TOP]),
                        "width": int(s[cv2.CC_STAT_WIDTH]), "height": int(s[cv2.CC_STAT_HEIGHT])}
                       for s in stats[1:]), key=lambda c: -c["pixels"])
    return {"share": float(differ.mean()), "pixels": int(differ.sum()), "clusters": count - 1,
            "largest": clusters[:limit]}


def line_threshold(node, height: int) -> float:
    """The coverage from which an edge node's pixel is a line, for scoring (edge_scores'
    threshold): half its thinnest line's core coverage, as the node declares its widths
    (NodeType.line_widths). A line narrower than 2 px marks the two pixels beside its edge
    with W/2 each, so it still counts; from 2 px up, and for nodes that say nothing, 0.5."""
    widths = _widths(node, height)
    shares = np.minimum(1.0, widths[widths > 0] / 2.0) if widths is not None else np.array([])
    return 0.5 * float(shares.min()) if shares.size else 0.5


def half_width(node, height: int) -> int:
    """Half the widest line an edge node draws, in whole pixels (ceil): how far a pixel of its
    line may lie from the line's centre. 1 for nodes that do not say."""
    widths = _widths(node, height)
    if widths is None or not widths.size:
        return 1
    return max(1, math.ceil(float(widths.max()) / 2 - 1e-6))


def _widths(node, height: int) -> np.ndarray | None:
    declared = node.type.line_widths
    return None if declared is None else np.asarray(declared(node.params, height), dtype=np.float64)
