"""Hand-drawn synthetic road scenes whose truth is known by construction (no detector code)."""

from __future__ import annotations

import cv2
import numpy as np


def road_scene(w: int = 640, h: int = 480, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Grass-green noisy background, grey asphalt roads (a cross and a diagonal), a few red roofs.

    Returns ``(image_bgr uint8, truth bool)``.
    """
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.float32)
    img[:] = (60, 130, 70)  # BGR grass
    img += rng.normal(0, 12, img.shape)
    truth = np.zeros((h, w), np.uint8)
    cv2.line(truth, (0, h // 2), (w - 1, h // 2 + 20), 1, thickness=36)
    cv2.line(truth, (w // 3, 0), (w // 3 + 30, h - 1), 1, thickness=30)
    cv2.line(truth, (w // 3, h // 2), (w - 1, 0), 1, thickness=24)
    road = truth.astype(bool)
    img[road] = (105, 108, 110) + rng.normal(0, 6, (int(road.sum()), 3))
    for _ in range(6):  # roofs away from the roads
        x, y = int(rng.integers(20, w - 80)), int(rng.integers(20, h - 80))
        if truth[y : y + 50, x : x + 60].any():
            continue
        img[y : y + 50, x : x + 60] = (50, 60, 170)
    return np.clip(img, 0, 255).astype(np.uint8), road
