"""Distance-triggered camera as ``AP_Camera_Backend`` does it.

``update()`` runs every simulation step (ArduPilot runs it at 50 Hz): with
``trigg_dist > 0``, a 3-D GPS fix, an allowed mode (``CAM_AUTO_ONLY``), roll
within ``CAM_MAX_ROLL`` and at least ``trigg_dist`` metres moved since the
last picture, it takes a picture. ``take_picture()`` honours
``CAMn_INTRVAL_MIN`` and reports a :class:`Shot` (the vehicle turns it into a
CAMERA_FEEDBACK to every link and, optionally, an image).
"""

from __future__ import annotations

import dataclasses
import logging

from sitl.autopilot.geo import distance_m
from sitl.autopilot.params import ParamTable

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Shot:
    """One picture: running index and the time it was taken (simulated s since boot)."""

    img_idx: int
    time_boot_s: float


class TriggerCamera:
    """Camera instance 1 (``CAM1_*``); present only if ``CAM1_TYPE`` was non-zero at boot."""

    def __init__(self, params: ParamTable, *, present: bool) -> None:
        self.params = params
        self.present = present
        self.image_index = 0
        self.last_location: tuple[float, float] | None = None
        self.last_photo_time_s: float | None = None

    def set_trigger_distance(self, distance_m_: float) -> None:
        """DO_SET_CAM_TRIGG_DIST param1: sets ``CAM1_TRIGG_DIST`` (not saved)."""
        if self.present:
            self.params.set_internal("CAM1_TRIGG_DIST", max(0.0, distance_m_))

    def take_picture(self, now_s: float, lat_lon: tuple[float, float] | None) -> Shot | None:
        """Trigger now (``AP_Camera_Backend::take_picture``); ``None`` if too soon or absent."""
        if not self.present:
            return None
        interval_min = self.params.get("CAM1_INTRVAL_MIN")
        if self.last_photo_time_s is not None and now_s - self.last_photo_time_s < interval_min:
            return None
        self.image_index += 1
        self.last_photo_time_s = now_s
        if lat_lon is not None:
            self.last_location = lat_lon
        return Shot(self.image_index, now_s)

    def update(self, now_s: float, *, gps_fix: int, mode_is_auto: bool, roll_deg: float,
               lat_lon: tuple[float, float] | None) -> Shot | None:
        """Distance-trigger check; returns a :class:`Shot` when a picture is taken."""
        if not self.present:
            return None
        trigg_dist = self.params.get("CAM1_TRIGG_DIST")
        if trigg_dist <= 0:
            self.last_location = None
            return None
        if gps_fix < 3:
            return None
        if self.params.get("CAM_AUTO_ONLY") != 0 and not mode_is_auto:
            return None
        max_roll = self.params.get("CAM_MAX_ROLL")
        if max_roll > 0 and abs(roll_deg) > max_roll:
            return None
        if lat_lon is None:
            return None
        if self.last_location is None:
            self.last_location = lat_lon
            return None
        if self.last_location == lat_lon:
            return None
        if distance_m(*self.last_location, *lat_lon) < trigg_dist:
            return None
        return self.take_picture(now_s, lat_lon)
