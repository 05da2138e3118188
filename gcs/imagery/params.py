"""Knobs of the incremental mosaic (:class:`MosaicParams`), shared by the registration, the adjustment and the mosaic."""

from __future__ import annotations

import dataclasses

from gcs.imagery.features import FeatureParams

__all__ = ["AdjustParams", "MosaicParams"]


@dataclasses.dataclass(frozen=True)
class AdjustParams:
    """Global adjustment knobs (metres, degrees, global px).

    ``gps_sigma_m``: GPS position noise; ``match_sigma_px``: feature position
    noise; ``tilt_sigma_deg`` / ``tagged_tilt_sigma_deg``: prior spread of the
    camera roll/pitch without / with an attitude tag; ``agl_sigma``: relative
    spread of a trusted height (log scale); ``loss_scale``: Huber threshold in
    sigmas; ``link_points``: correspondences kept per linked pair (spread over
    the overlap); ``max_link_rms_px``: links worse than this after a solve are
    dropped and the solve repeated; ``every_frames`` / ``growth``: the live
    schedule (adjust after ``max(every_frames, growth * n)`` new frames; at
    2, 3, 5, 7, 10 frames while ``n < sync_until``, in the caller's thread, later
    in a background thread joined ``max(lag_frames, n // 16)`` frames later); ``max_nfev``:
    solver iterations per run; ``estimate_sigmas``: re-estimate the match and
    GPS noise from the residuals between rounds (the sigmas above are the start);
    ``gps_lag``: estimate a time offset between the GPS fixes and the exposures
    between rounds (:mod:`gcs.imagery.gps_lag`: within ``max_gps_lag_s``, taken
    when it lowers the robust GPS cost by ``gps_lag_min_gain``, sum of squared
    normalised residuals; 9 = three sigmas for one parameter).
    """

    enabled: bool = True
    gps_sigma_m: float = 2.0
    match_sigma_px: float = 1.0
    tilt_sigma_deg: float = 10.0
    tagged_tilt_sigma_deg: float = 1.0
    agl_sigma: float = 0.1
    loss_scale: float = 2.0
    link_points: int = 24
    max_link_rms_px: float = 6.0
    every_frames: int = 16
    growth: float = 0.25
    sync_until: int = 12
    lag_frames: int = 4
    max_nfev: int = 30
    background: bool = True
    #: The background solves run in a worker process instead of a thread (the daemon: its own threads
    #: share one interpreter lock with registration, road detection and MAVLink).
    background_process: bool = False
    estimate_sigmas: bool = True
    gps_lag: bool = True
    max_gps_lag_s: float = 8.0
    gps_lag_min_gain: float = 9.0


@dataclasses.dataclass(frozen=True)
class MosaicParams:
    """Knobs of the incremental mosaic (metres, pixels of the global grid).

    The ``ungated_*`` knobs are the fallback when the match around the
    metadata prediction fails: the strongest ``ungated_features`` against every
    feature of the ``ungated_neighbours`` GPS-nearest placed frames, ratio test,
    MAGSAC homography, at least ``ungated_min_inliers``; scale within
    ``ungated_max_scale_ratio`` of the neighbour's. ``untagged_shape_dev`` is
    the perspective allowed (shape misfit against a similarity) for a frame
    without attitude, whose tilt the homography takes up. A frame those limits
    reject is still accepted when a camera tilt of at most
    ``untagged_max_tilt_deg`` (a banked turn) leaves a similarity within
    ``max_shape_dev`` that passes them at the ground under the camera (0:
    never); from a frame so tilted by ``untagged_banked_deg`` or more, the
    running GPS offset and the learnt height take that nadir point and scale. After a frame is
    registered, up to ``max_extra_links`` overlapping frames (at least
    ``min_link_overlap`` of its footprint) it was not linked to are matched
    within ``link_gate_m`` of its placement (loop closure across flight lines).
    """

    res_m_px: float | None = None
    window_px: tuple[int, int] = (1920, 1080)
    features: FeatureParams = dataclasses.field(default_factory=FeatureParams)
    max_neighbours: int = 5
    coarse_features: int = 300
    gate_m: float = 15.0
    coarse_ratio: float = 0.8
    coarse_thresh_px: float = 5.0
    guided_radius_px: float = 5.0
    fine_thresh_px: float = 2.0
    min_inliers: int = 20
    model: str = "similarity"
    max_shift_m: float = 30.0
    max_scale_dev: float = 0.25
    max_rot_dev_deg: float = 20.0
    max_shape_dev: float = 0.06
    untagged_shape_dev: float = 0.15
    untagged_max_tilt_deg: float = 40.0
    untagged_banked_deg: float = 20.0
    ungated: bool = True
    ungated_neighbours: int = 3
    ungated_features: int = 1500
    ungated_ratio: float = 0.8
    ungated_thresh_px: float = 4.0
    ungated_min_inliers: int = 25
    ungated_max_scale_ratio: float = 2.5
    max_extra_links: int = 2
    min_link_overlap: float = 0.15
    link_gate_m: float = 30.0
    bias_alpha: float = 0.3
    default_agl_m: float = 60.0
    ground_msl_m: float | None = None
    feather_px: int = 24
    keep_window: bool = True
    adjust: AdjustParams = dataclasses.field(default_factory=AdjustParams)

    def __post_init__(self) -> None:
        if self.model not in ("homography", "affine", "similarity"):
            raise ValueError(f"MosaicParams.model must be 'homography', 'affine' or 'similarity', got {self.model!r}")
        if self.res_m_px is not None and not self.res_m_px > 0:
            raise ValueError(f"MosaicParams.res_m_px must be positive, got {self.res_m_px}")
