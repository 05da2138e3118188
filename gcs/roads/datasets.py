"""Readers of the shared labelled road datasets (I/O helpers for tests, bench and training).

``roads_eth_cil``: ``images/satImage_NNN.png`` + ``groundtruth/satImage_NNN.png`` (binarise at 128).
``roads_deepglobe``: ``pairs/<id>_sat.jpg`` + ``pairs/<id>_mask.png``.
``roads_train``: ``<source>/images/<stem>.<ext>`` + ``<source>/masks/<stem>.png``, listed in ``pairs.csv``.

The ETH CIL split is fixed here so training and reporting never overlap:
every third tile in sorted order (indices 0, 3, 6, ...) is held out. The ``roads_train``
split is by source and location (:data:`ROADS_TRAIN_HOLDOUT`), never by crops of one tile:
whole Dubai tiles, Ottawa areas and Massachusetts tiles are held out, and SpaceNet entirely.
"""

from __future__ import annotations

import dataclasses
import pathlib

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["DEEPGLOBE_HOLDOUT", "ROADS_TRAIN_HOLDOUT", "SOURCE_GSD_M", "LabelledImage", "RealPair", "deepglobe_ids", "eth_cil_ids",
           "eth_cil_split", "load_deepglobe", "load_eth_cil", "load_roads_train", "roads_train_pairs",
           "roads_train_split"]

#: Held-out ``roads_train`` pairs, by source: a stem is held out when it starts with one of the
#: prefixes (a Dubai tile, an Ottawa area, a Massachusetts tile: each a place of its own).
ROADS_TRAIN_HOLDOUT: dict[str, tuple[str, ...]] = {
    "dubai_hitl": ("tile3_", "tile6_"),
    "roadnet_ottawa": ("16-", "17-", "18-"),
    "massachusetts": ("24478825_15", "cskanani_14"),
    "spacenet": ("",),  # one tile: a source never trained on
    "deepglobe": ("6383",),
}

#: Nominal GSD (m/px) of each source (Dubai's is not stated: judged from its road widths; "world": sitl worlds).
SOURCE_GSD_M: dict[str, float] = {"dubai_hitl": 0.5, "roadnet_ottawa": 0.21, "massachusetts": 1.0, "spacenet": 0.3,
                                  "deepglobe": 0.5, "eth": 0.3, "world": 0.1}

#: Held-out ``roads_deepglobe`` pair ids (the other one is for training).
DEEPGLOBE_HOLDOUT: tuple[str, ...] = ("343",)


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


@dataclasses.dataclass(frozen=True)
class RealPair:
    """One ``roads_train`` pair: its source folder and stem."""

    source: str
    stem: str

    @property
    def held_out(self) -> bool:
        """Whether :data:`ROADS_TRAIN_HOLDOUT` keeps this pair out of training."""
        return any(self.stem.startswith(p) for p in ROADS_TRAIN_HOLDOUT.get(self.source, ()))


def roads_train_pairs(root: str | pathlib.Path) -> list[RealPair]:
    """Every pair ``pairs.csv`` lists under a ``roads_train`` folder.

    Raises
    ------
    ValueError
        ``pairs.csv`` is missing or has no ``source``/``stem`` columns.
    """
    import csv

    path = pathlib.Path(root, "pairs.csv")
    try:
        with path.open(newline="") as f:
            return [RealPair(row["source"], row["stem"]) for row in csv.DictReader(f)]
    except (OSError, KeyError) as exc:
        raise ValueError(f"{path}: cannot list the pairs ({exc})") from exc


def roads_train_split(pairs: list[RealPair]) -> tuple[list[RealPair], list[RealPair]]:
    """``(train, holdout)`` by :data:`ROADS_TRAIN_HOLDOUT`.

    Examples
    --------
    >>> tr, ho = roads_train_split([RealPair("dubai_hitl", "tile1_001"), RealPair("dubai_hitl", "tile3_002"),
    ...                             RealPair("spacenet", "AOI_2_Vegas_img33")])
    >>> [p.stem for p in tr], [p.stem for p in ho]
    (['tile1_001'], ['tile3_002', 'AOI_2_Vegas_img33'])
    """
    return [p for p in pairs if not p.held_out], [p for p in pairs if p.held_out]


def load_roads_train(root: str | pathlib.Path, pairs: list[RealPair]) -> list[LabelledImage]:
    """Load ``roads_train`` pairs (named ``<source>/<stem>``); the image is whatever extension is there."""
    root = pathlib.Path(root)
    out = []
    for p in pairs:
        found = sorted(pathlib.Path(root, p.source, "images").glob(f"{p.stem}.*"))
        if not found:
            raise ValueError(f"{root / p.source / 'images'}: no image for {p.stem}")
        img = _read(found[0], cv2.IMREAD_COLOR)
        gt = _read(root / p.source / "masks" / f"{p.stem}.png", cv2.IMREAD_GRAYSCALE)
        if gt.shape != img.shape[:2]:
            raise ValueError(f"{root / p.source}: {p.stem} image {img.shape[:2]} and mask {gt.shape} differ in size")
        out.append(LabelledImage(f"{p.source}/{p.stem}", img, gt >= 128))
    return out
