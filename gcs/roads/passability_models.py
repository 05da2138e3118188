"""The stretch classifiers of :mod:`gcs.roads.passability`: the packaged MLPs and their ensemble.

A model file (``passability_v*.npz``, :class:`gcs.roads.classifier.RoadModel`) names the features
it reads; :class:`ModelEnsemble` scores a view with the mean logit of several, each on its own
columns of :data:`gcs.roads.stretches.FEATURE_NAMES`.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import pathlib
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from gcs.roads.classifier import RoadModel, load_model
from gcs.roads.stretches import FEATURE_NAMES

logger = logging.getLogger(__name__)

__all__ = ["PASSABILITY_MODEL_PATH", "PASSABILITY_MODEL_PATHS", "ModelEnsemble", "load_passability_model"]

#: The packaged stretch classifiers; the default model is their ensemble (:class:`ModelEnsemble`).
PASSABILITY_MODEL_PATHS: tuple[pathlib.Path, ...] = (pathlib.Path(__file__).with_name("passability_v3.npz"),
                                                    pathlib.Path(__file__).with_name("passability_v4.npz"),
                                                    pathlib.Path(__file__).with_name("passability_v5.npz"))
PASSABILITY_MODEL_PATH = PASSABILITY_MODEL_PATHS[-1]


@dataclasses.dataclass(frozen=True)
class ModelEnsemble:
    """Several stretch classifiers as one: the mean of their logits.

    Each member reads its own named columns; ``feature_names`` is their union, in the order of
    :data:`gcs.roads.stretches.FEATURE_NAMES`, so :meth:`PassabilityMap.view_probability` feeds the
    ensemble as it feeds one model.
    """

    members: tuple[RoadModel, ...]

    @functools.cached_property
    def feature_names(self) -> tuple[str, ...]:
        used = {n for m in self.members for n in m.feature_names}
        return tuple(n for n in FEATURE_NAMES if n in used)

    @functools.cached_property
    def _member_columns(self) -> tuple[list[int], ...]:
        return tuple([self.feature_names.index(n) for n in m.feature_names] for m in self.members)

    @property
    def version(self) -> str:
        return "+".join(m.version for m in self.members)

    def logits(self, feats: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Mean logit over the members for (N, len(feature_names)) features."""
        z = np.zeros(len(feats), np.float64)
        for m, cols in zip(self.members, self._member_columns):
            z += m.logits(np.ascontiguousarray(feats[:, cols]))
        return (z / len(self.members)).astype(np.float32)


def load_passability_model(path: str | pathlib.Path | Sequence[str | pathlib.Path] | None = None
                           ) -> RoadModel | ModelEnsemble:
    """The stretch classifier: one model file, or an ensemble of several (default: the ensemble of
    :data:`PASSABILITY_MODEL_PATHS`).

    Raises
    ------
    ValueError
        The file names features that :mod:`gcs.roads.stretches` does not compute (a model uses
        the named columns of :data:`gcs.roads.stretches.FEATURE_NAMES`, in its own order).
    """
    if path is None:
        path = PASSABILITY_MODEL_PATHS
    if not isinstance(path, (str, pathlib.Path)):
        paths = list(path)
        if len(paths) == 1:
            return load_passability_model(paths[0])
        return ModelEnsemble(tuple(_load_one(pathlib.Path(p)) for p in paths))
    return _load_one(pathlib.Path(path))


def _load_one(path: pathlib.Path) -> RoadModel:
    z = np.load(path, allow_pickle=False) if path.is_file() else None
    names = tuple(str(n) for n in z["feature_names"]) if z is not None and "feature_names" in z else FEATURE_NAMES
    unknown = [n for n in names if n not in FEATURE_NAMES]
    if unknown:
        raise ValueError(f"{path}: features {unknown} are not computed by gcs.roads.stretches")
    return load_model(path, feature_names=names)


@functools.lru_cache(maxsize=1)
def _default_model() -> RoadModel | ModelEnsemble | None:
    try:
        return load_passability_model()
    except (OSError, ValueError, KeyError) as exc:
        logger.warning("passability model unavailable (%s): stretches stay unknown", exc)
        return None
