"""Fit the GPS mesh: mosaic pixel -> projected CRS from image centres and their geotags.

The thesis (§5.2) scaled image-centre pixel distances by GPS distances to mesh
the whole mosaic. Here every registered frame gives one correspondence (its
nadir point in mosaic px, its geotag in UTM metres) and one robust model is
fitted to all of them: least squares with iterative rejection of points
further than ``k_sigma`` robust sigmas (MAD), giving a similarity (default),
an affine or a homography, and the residual RMS in metres.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import numpy.typing as npt

from gcs.geo.georef import GeoReference

__all__ = ["GeorefFit", "GeorefFitParams", "fit_georeference"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class GeorefFitParams:
    """Robust-fit knobs."""

    model: str = "similarity"
    k_sigma: float = 3.0
    min_sigma_m: float = 1.0
    max_rounds: int = 5

    def __post_init__(self) -> None:
        if self.model not in ("similarity", "affine", "homography"):
            raise ValueError(f"GeorefFitParams.model must be similarity|affine|homography, got {self.model!r}")


@dataclasses.dataclass(frozen=True)
class GeorefFit:
    """A fitted georeference and its per-point residuals (metres, ``nan`` if not used)."""

    georef: GeoReference
    residuals_m: npt.NDArray[np.float64]
    inliers: npt.NDArray[np.bool_]


def _design_similarity(px: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], int]:
    x, y = px[:, 0], px[:, 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    # raster rows grow southwards, so the similarity includes a reflection:
    # E = a x + b y + c ; N = b x - a y + d
    rows_e = np.stack([x, y, one, zero], 1)
    rows_n = np.stack([-y, x, zero, one], 1)
    return np.vstack([rows_e, rows_n]), 2


def _solve(px: npt.NDArray[np.float64], en: npt.NDArray[np.float64], model: str) -> npt.NDArray[np.float64]:
    n = len(px)
    if model == "similarity":
        a, _ = _design_similarity(px)
        sol, *_ = np.linalg.lstsq(a, np.concatenate([en[:, 0], en[:, 1]]), rcond=None)
        a_, b_, c, d = sol
        return np.array([[a_, b_, c], [b_, -a_, d], [0.0, 0.0, 1.0]])
    if model == "affine":
        a = np.column_stack([px, np.ones(n)])
        sol, *_ = np.linalg.lstsq(a, en, rcond=None)
        return np.vstack([sol.T, [0.0, 0.0, 1.0]])
    return _dlt(px, en)


def _dlt(px: npt.NDArray[np.float64], en: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    mp, sp = px.mean(0), px.std() or 1.0
    me, se = en.mean(0), en.std() or 1.0
    tp = np.array([[1 / sp, 0, -mp[0] / sp], [0, 1 / sp, -mp[1] / sp], [0, 0, 1]])
    te = np.array([[1 / se, 0, -me[0] / se], [0, 1 / se, -me[1] / se], [0, 0, 1]])
    a_rows = []
    for (x, y), (u, v) in zip((px - mp) / sp, (en - me) / se):
        a_rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        a_rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    _, _, vt = np.linalg.svd(np.asarray(a_rows))
    h = np.linalg.inv(te) @ vt[-1].reshape(3, 3) @ tp
    return h / h[2, 2]


def _residuals(h: npt.NDArray[np.float64], px: npt.NDArray[np.float64], en: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    q = np.column_stack([px, np.ones(len(px))]) @ h.T
    return np.linalg.norm(q[:, :2] / q[:, 2:3] - en, axis=1)


_MIN_POINTS = {"similarity": 2, "affine": 3, "homography": 4}


def fit_georeference(
    px: npt.ArrayLike,
    en_m: npt.ArrayLike,
    *,
    epsg: int,
    width: int = 0,
    height: int = 0,
    params: GeorefFitParams = GeorefFitParams(),
) -> GeorefFit:
    """Robustly fit mosaic px -> (E, N) metres from point pairs.

    Parameters
    ----------
    px : (N, 2) array
        Image-centre positions in mosaic pixels (col, row).
    en_m : (N, 2) array
        Their geotags in ``epsg`` (easting, northing) metres.
    epsg : int
        The projected CRS.
    width, height : int
        Raster size recorded in the GeoReference.
    params : GeorefFitParams

    Returns
    -------
    GeorefFit
        ``georef.residual_rms_m`` is the RMS over the inliers.

    Raises
    ------
    ValueError
        Fewer points than the model needs (2 similarity, 3 affine, 4 homography).

    Examples
    --------
    >>> px = np.array([[0, 0], [100, 0], [0, 100], [100, 100]], float)
    >>> en = np.array([[500000, 5e6], [500010, 5e6], [500000, 5e6 - 10], [500010, 5e6 - 10]])
    >>> f = fit_georeference(px, en, epsg=32615)
    >>> [round(float(v), 3) for v in f.georef.pixel_to_crs(50, 50)], round(f.georef.residual_rms_m, 6)
    ([500005.0, 4999995.0], 0.0)
    """
    p = np.asarray(px, float).reshape(-1, 2)
    e = np.asarray(en_m, float).reshape(-1, 2)
    model = params.model
    need = _MIN_POINTS[model]
    if len(p) < need or len(p) != len(e):
        raise ValueError(f"fit_georeference: {model} needs at least {need} matching points, got {len(p)} px / {len(e)} en")
    inl = np.ones(len(p), bool)
    h = _solve(p, e, model)
    for _ in range(params.max_rounds):
        r = _residuals(h, p, e)
        sigma = max(params.min_sigma_m, 1.4826 * float(np.median(r[inl])))
        new = r <= params.k_sigma * sigma
        if new.sum() < need or np.array_equal(new, inl):
            break
        inl = new
        h = _solve(p[inl], e[inl], model)
    r = _residuals(h, p, e)
    rms = float(np.sqrt(np.mean(r[inl] ** 2)))
    g = GeoReference.from_matrix(epsg, h, width=width, height=height, residual_rms_m=rms,
                                 n_points=int(inl.sum()), model=model)
    logger.info("georef: %s fit on %d/%d points, residual RMS %.2f m", model, inl.sum(), len(p), rms)
    return GeorefFit(g, r, inl)
