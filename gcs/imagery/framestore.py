"""The mosaic's per-frame records: the input :class:`Frame`, its :class:`FrameResult`, the stored :class:`PlacedFrame`."""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from gcs.imagery.camera import Camera
from gcs.imagery.exif import GeoTag
from gcs.imagery.nadir import apply_h
from gcs.imagery.window import footprint_bbox

__all__ = ["Frame", "FrameResult", "Link", "PlacedFrame"]

Mat = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class Frame:
    """One decoded frame with its geotag and intrinsics (``camera`` matches the image size)."""

    name: str
    image_bgr: npt.NDArray[np.uint8]
    tag: GeoTag
    camera: Camera


@dataclasses.dataclass(frozen=True)
class FrameResult:
    """Where a frame went.

    ``H_img_to_global`` maps the *nadir-corrected* frame's pixels to global px
    (INTERFACES.md §5); ``H_raw_to_global = H_img_to_global @ H_nadir`` maps the
    file's own pixels. ``centre_global_px`` is the nadir point (principal point
    of the nadir image). ``status`` is ``"registered"`` (placed by features, or
    linked by features to other frames in the global adjustment) or
    ``"geotag"`` (placed from GPS alone; ``error`` says why). ``method`` is how
    the features were matched: ``"guided"`` (around the metadata prediction) or
    ``"ungated"`` (rotation- and scale-tolerant, on the GPS-nearest frames).
    After a global adjustment ``adjusted`` is true, ``gps_residual_m`` is the
    distance between the frame's GPS fix and the adjusted image track at the
    fix's time (its nadir point; the track that far back when the adjustment found
    a GPS lag, :attr:`~gcs.imagery.adjust.AdjustResult.gps_lag_s`),
    ``pair_rms_px`` the RMS of the frame's feature residuals against its linked
    frames (``links`` of them) and ``tilt_deg`` the adjusted camera
    ``(roll, pitch)``.
    """

    name: str
    status: str
    H_img_to_global: Mat
    H_nadir: Mat
    inliers: int
    n_matches: int
    error: str | None
    centre_global_px: tuple[float, float]
    predicted_centre_px: tuple[float, float]
    neighbours: tuple[str, ...]
    attitude_known: bool
    yaw_source: str = "exif"
    method: str = ""
    agl_m: float | None = None
    agl_source: str = ""
    adjusted: bool = False
    gps_residual_m: float | None = None
    pair_rms_px: float | None = None
    links: int = 0
    tilt_deg: tuple[float, float] | None = None

    @property
    def H_raw_to_global(self) -> Mat:
        """File pixels -> global px."""
        return self.H_img_to_global @ self.H_nadir


@dataclasses.dataclass(frozen=True)
class Link:
    """Feature correspondences between a frame and an earlier one (indices into their features)."""

    other: int
    q_idx: npt.NDArray[np.intp]
    t_idx: npt.NDArray[np.intp]


@dataclasses.dataclass(eq=False)
class PlacedFrame:
    """A placed frame's stored state: transform, footprint, features (raw, nadir and global px)."""

    result: FrameResult
    tag: GeoTag
    camera: Camera
    en_m: tuple[float, float]
    size_px: tuple[int, int]
    raw_pts: Mat
    nadir_pts: Mat
    desc: npt.NDArray[np.uint8]
    yaw_deg: float
    agl_trusted: bool = False
    links: list[Link] = dataclasses.field(default_factory=list)
    params: npt.NDArray[np.float64] | None = None
    pos: Mat = dataclasses.field(init=False)
    bbox: tuple[float, float, float, float] = dataclasses.field(init=False)
    _tree: cKDTree | None = dataclasses.field(init=False, default=None)

    def __post_init__(self) -> None:
        self._update_geometry()

    def _update_geometry(self) -> None:
        r = self.result
        self.pos = apply_h(r.H_img_to_global, self.nadir_pts) if len(self.nadir_pts) else np.zeros((0, 2))
        self.bbox = footprint_bbox(r.H_raw_to_global, *self.size_px)
        self._tree = None

    @property
    def name(self) -> str:
        """The frame's file name."""
        return self.result.name

    @property
    def tree(self) -> cKDTree | None:
        """KD-tree over the features' global positions (built on first use)."""
        if self._tree is None and len(self.pos):
            self._tree = cKDTree(self.pos)
        return self._tree

    def set_result(self, result: FrameResult) -> None:
        """Replace the result (a new transform moves the features and the footprint)."""
        moved = not np.array_equal(result.H_img_to_global, self.result.H_img_to_global)
        self.result = result
        if moved:
            self._update_geometry()
