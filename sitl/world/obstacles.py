"""What a ground rover cannot drive through in the synthetic world, as a class raster.

The painter (:mod:`sitl.world.paint_objects`) marks each object here as it draws it, so the
layer is exact and costs no randomness (the world looks the same with or without it).
``generate_world`` writes it as ``obstacles.png`` (uint8 class codes, north-up, same extent
as the ortho, ``OBST_GSD_M`` per cell; ``world.json``: ``obstacles_gsd_m``, ``obstacle_classes``).

Classes (what a real rover of ~1 m could not cross):

* ``building``: every house footprint, standing or collapsed (the rubble of a collapsed
  house covers its footprint);
* ``trees``: forest stands (a wood: each forest tree blocks 0.6 x its canopy radius, i.e. the
  trunk, undergrowth and low branches), and the trunks (``TRUNK_M`` radius) of street and yard
  trees, whose canopies may overhang the road without blocking it; never on a passable road
  (a wood ends at the road's edge);
* ``water``: flood blockages (the only water in the world);
* ``debris`` and ``fallen_trees``: the other blockages, their whole polygons.

Not obstacles: lawns, yards, grass, dry grass, soil, driveways and sidewalks (a rover crosses
them, slowly off the road), canopy shadows, and cars (parked at the kerb or in a main-road
lane, where the road truth still counts the carriageway as passable).
"""

from __future__ import annotations

import pathlib

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["CLASSES", "OBST_GSD_M", "TRUNK_M", "WOOD_FRACTION", "clear_trees_on_roads", "mark_disc",
           "mark_polygon", "new_layer", "write_layer"]

OBST_GSD_M = 0.25
TRUNK_M = 0.3
WOOD_FRACTION = 0.6
FREE, BUILDING, TREES, WATER, DEBRIS, FALLEN_TREES = 0, 1, 2, 3, 4, 5
CLASSES = {BUILDING: "building", TREES: "trees", WATER: "water", DEBRIS: "debris",
           FALLEN_TREES: "fallen_trees"}
BLOCKAGE_CLASS = {"flood": WATER, "debris": DEBRIS, "trees": FALLEN_TREES}
_SHIFT = 4
_ONE = 1 << _SHIFT


def new_layer(size_m: tuple[float, float]) -> npt.NDArray[np.uint8]:
    """An empty layer covering ``size_m`` (W, H) metres."""
    return np.zeros((int(np.ceil(size_m[1] / OBST_GSD_M)), int(np.ceil(size_m[0] / OBST_GSD_M))), np.uint8)


def _px(pts_m: npt.ArrayLike) -> npt.NDArray[np.int32]:
    p = np.asarray(pts_m, float).reshape(-1, 2)
    return np.round((p / OBST_GSD_M - 0.5) * _ONE).astype(np.int32).reshape(-1, 1, 2)


def mark_polygon(layer: npt.NDArray[np.uint8] | None, poly_m: npt.ArrayLike, cls: int) -> None:
    """Mark a polygon given in raster metres (x east, y south, from the north-west corner)."""
    if layer is not None:
        cv2.fillPoly(layer, [_px(poly_m)], int(cls), cv2.LINE_8, _SHIFT)


def mark_disc(layer: npt.NDArray[np.uint8] | None, c_m: npt.ArrayLike, radius_m: float, cls: int) -> None:
    """Mark a disc (centre in raster metres)."""
    if layer is None:
        return
    c = _px(c_m).reshape(2)
    cv2.circle(layer, (int(c[0]), int(c[1])), max(1, int(round(radius_m / OBST_GSD_M * _ONE))), int(cls),
               -1, cv2.LINE_8, _SHIFT)


def clear_trees_on_roads(layer: npt.NDArray[np.uint8], truth: npt.NDArray[np.uint8]) -> None:
    """A wood's edge stops at the road: no ``trees`` where the passable-road truth is set
    (``truth`` at any resolution over the same extent)."""
    road = cv2.resize(truth, (layer.shape[1], layer.shape[0]), interpolation=cv2.INTER_NEAREST) > 127
    layer[road & (layer == TREES)] = FREE


def write_layer(path: pathlib.Path, layer: npt.NDArray[np.uint8]) -> None:
    """Write the layer as a PNG of class codes."""
    if not cv2.imwrite(str(path), layer, [cv2.IMWRITE_PNG_COMPRESSION, 3]):
        raise OSError(f"could not write {path}")
