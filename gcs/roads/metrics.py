"""Accuracy measures and deterministic seed choice for labelled road masks."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["Scores", "score_masks", "seed_from_mask"]


@dataclasses.dataclass(frozen=True)
class Scores:
    """IoU, precision and recall of a predicted mask against truth."""

    iou: float
    precision: float
    recall: float

    @staticmethod
    def mean(scores: list[Scores]) -> Scores:
        """Unweighted mean over images."""
        if not scores:
            return Scores(float("nan"), float("nan"), float("nan"))
        return Scores(*(float(np.mean([getattr(s, f) for s in scores])) for f in ("iou", "precision", "recall")))


def score_masks(pred: npt.ArrayLike, truth: npt.ArrayLike, valid: npt.ArrayLike | None = None) -> Scores:
    """Scores of ``pred`` vs ``truth`` (bool arrays), optionally only where ``valid``.

    Empty prediction and empty truth give IoU 1; an empty prediction has precision 0
    (1 when the truth is empty too).

    Examples
    --------
    >>> t = np.zeros((4, 4), bool); t[:2] = True
    >>> p = np.zeros((4, 4), bool); p[:1] = True
    >>> score_masks(p, t)
    Scores(iou=0.5, precision=1.0, recall=0.5)
    """
    p = np.asarray(pred, bool)
    t = np.asarray(truth, bool)
    if p.shape != t.shape:
        raise ValueError(f"pred shape {p.shape} != truth shape {t.shape}")
    if valid is not None:
        v = np.asarray(valid, bool)
        p, t = p[v], t[v]
    inter = float(np.count_nonzero(p & t))
    union = float(np.count_nonzero(p | t))
    np_, nt = float(np.count_nonzero(p)), float(np.count_nonzero(t))
    iou = 1.0 if union == 0 else inter / union
    precision = (1.0 if nt == 0 else 0.0) if np_ == 0 else inter / np_
    recall = 1.0 if nt == 0 else inter / nt
    return Scores(iou, precision, recall)


def seed_from_mask(mask: npt.ArrayLike) -> tuple[int, int] | None:
    """The road pixel farthest from the road's edge (max of the distance transform), as (x, y).

    Ties go to the first pixel in row-major order, so the choice is deterministic.
    ``None`` for an empty mask.
    """
    m = np.asarray(mask, bool)
    if not m.any():
        return None
    dt = cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, 5)
    y, x = np.unravel_index(int(np.argmax(dt)), dt.shape)
    return int(x), int(y)
