"""Where a frame should land before its pixels are looked at: height above ground and heading.

Real survey cameras often tag only the GPS position and the altitude above sea
level: no attitude, no height above take-off (an ArduPilot CAM relay firing a
Canon or Sony). :class:`Prior` supplies what the tag lacks, and learns from the
frames already registered:

* **Height above ground** (:meth:`Prior.agl`), first source that applies:
  the tag's ``RelativeAltitude`` (DJI XMP, or CAMERA_FEEDBACK ``alt_rel``
  merged in); the tag's AMSL altitude minus a known ground altitude (home
  altitude given by the daemon, or learned from a tag carrying both); the AMSL
  altitude minus the ground altitude *estimated* from registered frames
  (their image scale gives their height, the mosaic's scale being pinned to GPS
  baselines by the global adjustment); the last registered frame's measured
  height; and last an assumed default.
* **Heading** (:meth:`Prior.headings`): the tag's yaw when it has attitude;
  otherwise the direction of motion (EXIF GPSImgDirection or GPSTrack when
  present, else the bearing from the previous frame's position) plus the
  learned offset between the image's measured orientation and the motion (the
  camera's mounting, or crab angle), with the 180 degree ambiguity as a second
  hypothesis. Until the offset is known the previous frame's measured image yaw
  is tried first.

All yaw angles here are *grid* angles (clockwise from the UTM grid's north),
the frame of :func:`gcs.imagery.nadir.nadir_to_global`.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
import numpy.typing as npt

from gcs.imagery.exif import GeoTag
from gcs.imagery.geometry import wrap_deg
from gcs.imagery.nadir import nadir_homography

__all__ = ["HeadingHyp", "Prediction", "Prior", "PriorParams", "banked_heading", "circular_median_deg"]

Mat = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class PriorParams:
    """Knobs of the height / heading prior."""

    default_agl_m: float = 60.0
    ground_msl_m: float | None = None
    min_track_baseline_m: float = 3.0
    max_track_gap_s: float = 30.0
    history: int = 15
    max_offset_spread_deg: float = 25.0
    min_bank_deg: float = 15.0


@dataclasses.dataclass(frozen=True)
class HeadingHyp:
    """One heading hypothesis: grid yaw and where it came from."""

    yaw_deg: float
    source: str


@dataclasses.dataclass(frozen=True)
class Prediction:
    """A frame's geotag placement.

    ``H_nadir`` removes the tagged roll/pitch (identity without attitude),
    ``H_pred_raw`` is the nadir image -> global px similarity from position,
    height and yaw, ``H_pred`` the same shifted by the running GPS-vs-mosaic
    offset. ``track_deg`` is the grid direction of motion when known.
    """

    H_nadir: Mat
    H_pred: Mat
    H_pred_raw: Mat
    en_m: tuple[float, float]
    yaw_deg: float
    attitude_known: bool
    yaw_source: str
    agl_m: float
    agl_source: str
    track_deg: float | None = None
    #: Raw image -> the nadir image of a tilt predicted without attitude (a turn's bank from the GPS
    #: track): the guided match gates and fits around ``H_pred @ H_tilt``; None: untilted.
    H_tilt: Mat | None = None


def circular_median_deg(values: list[float]) -> tuple[float, float]:
    """Circular median of angles (degrees) and the median absolute deviation around it.

    Examples
    --------
    >>> m, spread = circular_median_deg([350.0, 10.0, 0.0, 5.0])
    >>> round(m, 1), round(spread, 1)
    (2.5, 7.5)
    """
    a = np.radians(np.asarray(values, float))
    mean = math.atan2(float(np.sin(a).mean()), float(np.cos(a).mean()))
    dev = np.array([wrap_deg(math.degrees(v - mean)) for v in a])
    med = math.degrees(mean) + float(np.median(dev))
    spread = float(np.median(np.abs([wrap_deg(v - med) for v in np.degrees(a)])))
    return med % 360.0, spread


_TRUSTED_AGL = ("relative altitude", "ground altitude")


class Prior:
    """Height above ground and heading of frames whose tags lack them, learned as frames register.

    Parameters
    ----------
    params : PriorParams
    """

    def __init__(self, params: PriorParams = PriorParams()) -> None:
        self.params = params
        self.ground_msl_m: float | None = params.ground_msl_m
        self._ground_source = "given" if params.ground_msl_m is not None else ""
        self._ground_samples: collections.deque[float] = collections.deque(maxlen=params.history)
        self._offsets: collections.deque[float] = collections.deque(maxlen=params.history)
        self.last_agl_m: float | None = None
        self.last_image_yaw_deg: float | None = None
        self._last_pos: tuple[float, float, float | None] | None = None  # (E, N, time) of the previous frame
        self._last_chord: tuple[float, float] | None = None  # grid bearing and time span of the step before it

    # -- height -----------------------------------------------------------------------
    def agl(self, tag: GeoTag) -> tuple[float, str]:
        """Height above ground of a frame and its source (see the module docstring)."""
        if tag.alt_rel_m is not None:
            if tag.alt_msl_m is not None and self._ground_source in ("", "estimated"):
                self.ground_msl_m, self._ground_source = tag.alt_msl_m - tag.alt_rel_m, "tagged"
            return tag.alt_rel_m, "relative altitude"
        if tag.alt_msl_m is not None and self.ground_msl_m is not None:
            h = tag.alt_msl_m - self.ground_msl_m
            if h > 1.0:
                src = "ground altitude" if self._ground_source != "estimated" else "estimated ground"
                if self.last_agl_m is not None and src == "estimated ground":
                    h = float(np.clip(h, 0.5 * self.last_agl_m, 2.0 * self.last_agl_m))
                return h, src
        if self.last_agl_m is not None:
            return self.last_agl_m, "previous frame's image scale"
        return self.params.default_agl_m, "assumed"

    def reset_heights(self) -> None:
        """Forget measured heights (the mosaic's scale was corrected; they were relative to the old one)."""
        self._ground_samples.clear()
        self.last_agl_m = None
        if self._ground_source == "estimated":
            self.ground_msl_m, self._ground_source = None, ""

    def observe_agl(self, tag: GeoTag, agl_m: float) -> None:
        """Record a registered frame's measured height (image scale x mosaic resolution x focal length)."""
        if not (math.isfinite(agl_m) and agl_m > 0.5):
            return
        self.last_agl_m = agl_m
        if tag.alt_msl_m is not None and self._ground_source in ("", "estimated"):
            self._ground_samples.append(tag.alt_msl_m - agl_m)
            if len(self._ground_samples) >= 2:
                self.ground_msl_m, self._ground_source = float(np.median(self._ground_samples)), "estimated"

    # -- heading ----------------------------------------------------------------------
    def track_deg(self, tag: GeoTag, en_m: tuple[float, float], convergence_deg: float) -> tuple[float | None, str]:
        """Grid direction of motion: EXIF GPSTrack, else the bearing from the previous frame."""
        if tag.track_deg is not None:
            return (tag.track_deg + convergence_deg) % 360.0, "GPSTrack"
        if self._last_pos is None:
            return None, ""
        e0, n0, t0 = self._last_pos
        de, dn = en_m[0] - e0, en_m[1] - n0
        if math.hypot(de, dn) < self.params.min_track_baseline_m:
            return None, ""
        if t0 is not None and tag.time_s is not None and abs(tag.time_s - t0) > self.params.max_track_gap_s:
            return None, ""
        return math.degrees(math.atan2(de, dn)) % 360.0, "GPS track"

    def _chord(self, tag: GeoTag, en_m: tuple[float, float]) -> tuple[float, float, float] | None:
        """The step from the previous frame's fix to this one: (grid bearing deg, length m, seconds)."""
        if self._last_pos is None or tag.time_s is None or self._last_pos[2] is None:
            return None
        e0, n0, t0 = self._last_pos
        de, dn, dt = en_m[0] - e0, en_m[1] - n0, tag.time_s - t0
        if math.hypot(de, dn) < self.params.min_track_baseline_m or not 0.0 < dt <= self.params.max_track_gap_s:
            return None
        return math.degrees(math.atan2(de, dn)) % 360.0, math.hypot(de, dn), dt

    def bank_deg(self, tag: GeoTag, en_m: tuple[float, float]) -> tuple[float, float] | None:
        """The bank of a coordinated turn the GPS track shows here, ``atan(v·ω / g)`` (positive: a
        right turn), and the turn's heading change from the last step's bearing to the frame (deg);
        None on a straight line (under ``min_bank_deg``) or without two timed steps."""
        now = self._chord(tag, en_m)
        if now is None or self._last_chord is None:
            return None
        bearing, length, dt = now
        prev, dt_prev = self._last_chord
        omega = math.radians(wrap_deg(bearing - prev)) / (0.5 * (dt + dt_prev))  # rad/s between the steps' middles
        bank = math.degrees(math.atan(length / dt * omega / 9.80665))
        if abs(bank) < self.params.min_bank_deg:
            return None
        return max(-45.0, min(45.0, bank)), math.degrees(omega) * 0.5 * dt  # the heading runs on half a step

    def mount_offset_deg(self) -> float | None:
        """Learned image-yaw minus track angle, when the registered frames agree on it."""
        if len(self._offsets) < 3:
            return None
        med, spread = circular_median_deg(list(self._offsets)[-5:])  # the recent ones: crab angle drifts
        return med if spread <= self.params.max_offset_spread_deg else None

    def headings(self, tag: GeoTag, en_m: tuple[float, float], convergence_deg: float) -> tuple[list[HeadingHyp], float | None]:
        """Heading hypotheses (grid yaw) for a frame without attitude, best first, and the track angle."""
        track, tsrc = self.track_deg(tag, en_m, convergence_deg)
        hyps: list[HeadingHyp] = []
        if tag.img_direction_deg is not None:
            hyps.append(HeadingHyp((tag.img_direction_deg + convergence_deg) % 360.0, "GPSImgDirection"))
        off = self.mount_offset_deg()
        # the previous frame's measured yaw first (the heading changes little between shots), then the track
        # with the learned mounting offset, and its 180 degree twin (the line flown the other way)
        if self.last_image_yaw_deg is not None:
            hyps.append(HeadingHyp(self.last_image_yaw_deg, "previous frame"))
        if track is not None and off is not None:
            hyps += [HeadingHyp((track + off) % 360.0, f"{tsrc} + learned offset"),
                     HeadingHyp((track + off + 180.0) % 360.0, f"{tsrc} + learned offset + 180")]
        if track is not None and off is None:
            hyps += [HeadingHyp(track, tsrc), HeadingHyp((track + 180.0) % 360.0, f"{tsrc} + 180")]
        if not hyps:
            hyps.append(HeadingHyp(0.0, "none (north assumed)"))
        out: list[HeadingHyp] = []
        for h in hyps:  # drop near-duplicates, keep the order
            if all(abs(wrap_deg(h.yaw_deg - o.yaw_deg)) > 5.0 for o in out):
                out.append(h)
        return out[:4], track

    def observe_frame(self, tag: GeoTag, en_m: tuple[float, float], *, image_yaw_deg: float | None,
                      track_deg: float | None) -> None:
        """After a frame is placed: remember its position, and its measured yaw when registered."""
        chord = self._chord(tag, en_m)
        self._last_chord = None if chord is None else (chord[0], chord[2])
        self._last_pos = (en_m[0], en_m[1], tag.time_s)
        if image_yaw_deg is None:
            return
        self.last_image_yaw_deg = image_yaw_deg % 360.0
        if track_deg is not None:
            self._offsets.append(wrap_deg(image_yaw_deg - track_deg) % 360.0)


def banked_heading(prior: Prior, tag: GeoTag, en_m: tuple[float, float], track_deg: float | None,
                   K: npt.ArrayLike) -> tuple[float, str, Mat] | None:
    """The heading hypothesis of a frame without attitude in a turn the GPS track shows: its grid yaw,
    source and the raw -> nadir homography of the bank (:meth:`Prior.bank_deg`), or None on a
    straight line. Tried second, after the untilted best guess; the bank about the track splits
    into the camera's roll and pitch by its learnt mounting offset."""
    if track_deg is None:
        return None
    turn = prior.bank_deg(tag, en_m)
    if turn is None:
        return None
    bank, ahead = turn
    off = prior.mount_offset_deg() or 0.0
    d = math.radians(off)
    h_tilt = nadir_homography(K, bank * math.cos(d), -bank * math.sin(d))
    return (track_deg + ahead + off) % 360.0, f"GPS track, banked {bank:.0f} deg in the turn", h_tilt
