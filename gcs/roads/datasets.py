"""Readers of the shared labelled road datasets (I/O helpers for tests, bench and training).

``roads_eth_cil``: ``images/satImage_NNN.png`` + ``groundtruth/satImage_NNN.png`` (binarise at 128).
``roads_deepglobe``: ``pairs/<id>_sat.jpg`` + ``pairs/<id>_mask.png``.

The ETH CIL split is fixed here so training and reporting never overlap:
every third tile in sorted order (indices 0, 3, 6, ...) is held out.
"""

from __future__ import annotations

import dataclasses
import pathlib

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["LabelledImage", "deepglobe_ids", "eth_cil_ids", "eth_cil_split", "load_deepglobe", "load_eth_cil"]


@dataclasses.dataclass(frozen=True)
class LabelledImage:
    """An image (BGR uint8) with its road mask (bool)."""

    name: str
    image_bgr: npt.NDArray[np.uint8]
    mask: npt.NDArray[np.bool_]


def _read(path: pathlib.Path, flags: int) -> npt.NDArray[np.uint8]:
    img = cv2.imread(str(path), flags)
    if img is None:
        raise ValueError(f"{path}: cannot read image")
    return img


def eth_cil_ids(root: str | pathlib.Path) -> list[str]:
    """Sorted tile ids (``"001"``...) under an ``roads_eth_cil`` folder."""
    return sorted(p.stem.removeprefix("satImage_") for p in pathlib.Path(root, "groundtruth").glob("satImage_*.png"))


def eth_cil_split(ids: list[str]) -> tuple[list[str], list[str]]:
    """``(train_ids, holdout_ids)``: every third id in sorted order is held out."""
    ids = sorted(ids)
    hold = [i for j, i in enumerate(ids) if j % 3 == 0]
    train = [i for j, i in enumerate(ids) if j % 3 != 0]
    return train, hold


def load_eth_cil(root: str | pathlib.Path, ids: list[str]) -> list[LabelledImage]:
    """Load ETH CIL tiles by id."""
    root = pathlib.Path(root)
    out = []
    for i in ids:
        img = _read(root / "images" / f"satImage_{i}.png", cv2.IMREAD_COLOR)
        gt = _read(root / "groundtruth" / f"satImage_{i}.png", cv2.IMREAD_GRAYSCALE)
        out.append(LabelledImage(f"eth_{i}", img, gt >= 128))
    return out


def deepglobe_ids(root: str | pathlib.Path) -> list[str]:
    """Sorted ids of the labelled DeepGlobe pairs."""
    return sorted(p.name.removesuffix("_mask.png") for p in pathlib.Path(root, "pairs").glob("*_mask.png"))


def load_deepglobe(root: str | pathlib.Path, ids: list[str] | None = None) -> list[LabelledImage]:
    """Load the labelled DeepGlobe pairs."""
    root = pathlib.Path(root)
    out = []
    for i in ids if ids is not None else deepglobe_ids(root):
        img = _read(root / "pairs" / f"{i}_sat.jpg", cv2.IMREAD_COLOR)
        gt = _read(root / "pairs" / f"{i}_mask.png", cv2.IMREAD_GRAYSCALE)
        out.append(LabelledImage(f"deepglobe_{i}", img, gt >= 128))
    return out
