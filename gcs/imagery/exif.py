"""Geotags of aerial JPEGs: EXIF GPS + camera fields and DJI-style XMP attitude.

Pure: :func:`parse_geotag` takes the file's bytes and returns a :class:`GeoTag`
or raises :class:`GeotagError` naming the field that is missing or wrong. The
XMP packet is read with a regular expression (``drone-dji:Name="+1.23"``, as
DJI writes it and as ``sitl`` copies it); EXIF is read with ``piexif``.

Attitude convention (INTERFACES.md §3): the camera is strapped to the body;
``Flight*Degree`` is the body attitude (ZYX, NED, yaw from north) and the
gimbal tags are ``GimbalRoll = roll``, ``GimbalPitch = pitch - 90``,
``GimbalYaw = yaw``. :attr:`GeoTag.camera_attitude_deg` returns the camera's
``(roll, pitch, yaw)`` in that body convention, preferring the gimbal tags.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import logging
import math
import re
from typing import Any

import piexif

__all__ = ["GeoTag", "GeotagError", "GeotagLimits", "check_jpeg", "parse_geotag"]

logger = logging.getLogger(__name__)

_XMP_RE = re.compile(rb'drone-dji:(\w+)\s*=\s*"([^"]*)"')
_XMP_ELEM_RE = re.compile(rb"<drone-dji:(\w+)>([^<]*)</drone-dji:\w+>")
_IDX_RE = re.compile(r"img_idx\s*=\s*(\d+)")


class GeotagError(ValueError):
    """An image's geotag is missing or invalid.

    Parameters
    ----------
    field : str
        The EXIF/XMP field (or ``"jpeg"``) that is wrong.
    message : str
        What is wrong with it.
    source : str
        The file (or other source id) the bytes came from.
    """

    def __init__(self, field: str, message: str, source: str = "") -> None:
        self.field = field
        self.message = message
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: {message}")


@dataclasses.dataclass(frozen=True)
class GeotagLimits:
    """Plausibility limits; values outside them are rejected as absurd."""

    alt_msl_min_m: float = -500.0
    alt_msl_max_m: float = 9000.0
    alt_rel_min_m: float = 1.0
    alt_rel_max_m: float = 3000.0
    tilt_max_deg: float = 45.0


@dataclasses.dataclass(frozen=True)
class GeoTag:
    """What a geotagged frame says about where it was taken.

    Angles are degrees; altitudes metres; ``time_s`` is UTC seconds since the
    epoch (GPS stamp when present, else ``DateTimeOriginal`` read as UTC).
    Fields that the file does not carry are ``None``. ``track_deg`` (EXIF
    GPSTrack, the direction of motion) and ``img_direction_deg`` (GPSImgDirection,
    where the camera points) are from north, clockwise.
    """

    lat_deg: float | None
    lon_deg: float | None
    alt_msl_m: float | None = None
    alt_rel_m: float | None = None
    flight_rpy_deg: tuple[float, float, float] | None = None
    gimbal_rpy_deg: tuple[float, float, float] | None = None
    time_s: float | None = None
    img_idx: int | None = None
    make: str = ""
    model: str = ""
    focal_mm: float | None = None
    focal35_mm: float | None = None
    focal_plane_px_per_mm: tuple[float, float] | None = None
    width_px: int | None = None
    height_px: int | None = None
    has_xmp: bool = False
    track_deg: float | None = None
    img_direction_deg: float | None = None

    @property
    def has_position(self) -> bool:
        """Whether lat/lon are present."""
        return self.lat_deg is not None and self.lon_deg is not None

    @property
    def camera_attitude_deg(self) -> tuple[float, float, float] | None:
        """Camera ``(roll, pitch, yaw)`` in the body convention of INTERFACES.md §3.

        From the gimbal tags when present (``pitch = GimbalPitch + 90``), else
        the flight tags, else ``None``.
        """
        if self.gimbal_rpy_deg is not None:
            r, p, y = self.gimbal_rpy_deg
            return (r, p + 90.0, y)
        return self.flight_rpy_deg

    def with_updates(self, **changes: Any) -> GeoTag:
        """Return a copy with some fields replaced."""
        return dataclasses.replace(self, **changes)


def check_jpeg(data: bytes, source: str = "") -> None:
    """Raise :class:`GeotagError` unless ``data`` looks like a complete JPEG.

    Checks the SOI marker at the start and the EOI marker at the end (trailing
    padding allowed), so a truncated transfer is caught before decoding.
    """
    if len(data) < 4 or data[:2] != b"\xff\xd8":
        raise GeotagError("jpeg", "not a JPEG file (no SOI marker)", source)
    if not data.rstrip(b"\x00\r\n ").endswith(b"\xff\xd9"):
        raise GeotagError("jpeg", "truncated JPEG (no EOI marker at the end)", source)


def _rat(v: Any) -> float:
    if isinstance(v, tuple) and len(v) == 2:
        num, den = v
        if den == 0:
            raise ZeroDivisionError("rational with zero denominator")
        return float(num) / float(den)
    return float(v)


def _dms(v: Any) -> float:
    d, m, s = (_rat(x) for x in v)
    return d + m / 60.0 + s / 3600.0


def _text(v: Any) -> str:
    if isinstance(v, bytes):
        return v.split(b"\x00")[0].decode("utf-8", "replace").strip()
    return str(v).strip()


def _latlon(gps: dict[int, Any], source: str) -> tuple[float, float]:
    g = piexif.GPSIFD
    if g.GPSLatitude not in gps or g.GPSLongitude not in gps:
        raise GeotagError("GPSLatitude/GPSLongitude", "no GPS position in EXIF", source)
    try:
        lat = _dms(gps[g.GPSLatitude])
        lon = _dms(gps[g.GPSLongitude])
    except (TypeError, ValueError, ZeroDivisionError) as exc:
        raise GeotagError("GPSLatitude/GPSLongitude", f"unreadable rationals ({exc})", source) from exc
    if _text(gps.get(g.GPSLatitudeRef, b"N")).upper().startswith("S"):
        lat = -lat
    if _text(gps.get(g.GPSLongitudeRef, b"E")).upper().startswith("W"):
        lon = -lon
    if not (-90.0 <= lat <= 90.0) or not math.isfinite(lat):
        raise GeotagError("GPSLatitude", f"latitude {lat} out of range [-90, 90]", source)
    if not (-180.0 <= lon <= 180.0) or not math.isfinite(lon):
        raise GeotagError("GPSLongitude", f"longitude {lon} out of range [-180, 180]", source)
    if lat == 0.0 and lon == 0.0:
        raise GeotagError("GPSLatitude/GPSLongitude", "position is (0, 0): no GPS fix", source)
    return lat, lon


def _gps_alt(gps: dict[int, Any]) -> float | None:
    g = piexif.GPSIFD
    if g.GPSAltitude not in gps:
        return None
    try:
        alt = _rat(gps[g.GPSAltitude])
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return -alt if gps.get(g.GPSAltitudeRef, 0) == 1 else alt


def _gps_angle(gps: dict[int, Any], key: int) -> float | None:
    """A GPS direction tag (GPSTrack, GPSImgDirection) in degrees, ``None`` if absent or unreadable."""
    try:
        v = _rat(gps[key])
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return None
    return v % 360.0 if math.isfinite(v) else None


def _gps_time(gps: dict[int, Any]) -> float | None:
    g = piexif.GPSIFD
    if g.GPSTimeStamp not in gps or g.GPSDateStamp not in gps:
        return None
    try:
        h, m, s = (_rat(x) for x in gps[g.GPSTimeStamp])
        day = _dt.datetime.strptime(_text(gps[g.GPSDateStamp]), "%Y:%m:%d").replace(tzinfo=_dt.UTC)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return day.timestamp() + h * 3600.0 + m * 60.0 + s


def _exif_time(exif: dict[int, Any]) -> float | None:
    e = piexif.ExifIFD
    if e.DateTimeOriginal not in exif:
        return None
    try:
        t = _dt.datetime.strptime(_text(exif[e.DateTimeOriginal]), "%Y:%m:%d %H:%M:%S")
    except ValueError:
        return None
    sub = _text(exif.get(e.SubSecTimeOriginal, b""))
    frac = float("0." + sub) if sub.isdigit() else 0.0
    return t.replace(tzinfo=_dt.UTC).timestamp() + frac


def _opt_rat(d: dict[int, Any], key: int) -> float | None:
    try:
        v = _rat(d[key])
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return None
    return v if math.isfinite(v) and v > 0 else None


def parse_xmp(data: bytes) -> dict[str, float]:
    """Return the numeric ``drone-dji:*`` XMP values found in ``data``.

    Examples
    --------
    >>> parse_xmp(b'<x drone-dji:RelativeAltitude="+39.80" drone-dji:GimbalYawDegree="-45.0"/>')
    {'RelativeAltitude': 39.8, 'GimbalYawDegree': -45.0}
    """
    out: dict[str, float] = {}
    start = data.find(b"<x:xmpmeta")
    if start < 0:
        start = data.find(b"drone-dji:")
        if start < 0:
            return out
    end = data.find(b"</x:xmpmeta>", start)
    chunk = data[start : end if end > 0 else start + 65536]
    for rx in (_XMP_RE, _XMP_ELEM_RE):
        for name, val in rx.findall(chunk):
            try:
                v = float(val.decode("ascii", "replace").strip())
            except ValueError:
                continue
            if math.isfinite(v):
                out[name.decode("ascii", "replace")] = v
    return out


def _rpy(xmp: dict[str, float], prefix: str) -> tuple[float, float, float] | None:
    keys = [f"{prefix}RollDegree", f"{prefix}PitchDegree", f"{prefix}YawDegree"]
    if not all(k in xmp for k in keys):
        return None
    r, p, y = (xmp[k] for k in keys)
    return (r, p, y)


def _img_idx(zeroth: dict[int, Any]) -> int | None:
    m = _IDX_RE.search(_text(zeroth.get(piexif.ImageIFD.ImageDescription, b"")))
    return int(m.group(1)) if m else None


def _check_limits(tag: GeoTag, limits: GeotagLimits, source: str) -> None:
    if tag.alt_msl_m is not None and not (limits.alt_msl_min_m <= tag.alt_msl_m <= limits.alt_msl_max_m):
        raise GeotagError(
            "GPSAltitude",
            f"altitude {tag.alt_msl_m:.1f} m AMSL outside [{limits.alt_msl_min_m}, {limits.alt_msl_max_m}]",
            source,
        )
    if tag.alt_rel_m is not None and not (limits.alt_rel_min_m <= tag.alt_rel_m <= limits.alt_rel_max_m):
        raise GeotagError(
            "RelativeAltitude",
            f"height {tag.alt_rel_m:.1f} m above take-off outside [{limits.alt_rel_min_m}, {limits.alt_rel_max_m}]",
            source,
        )
    att = tag.camera_attitude_deg
    if att is not None and max(abs(att[0]), abs(att[1])) > limits.tilt_max_deg:
        raise GeotagError(
            "Gimbal/FlightRollDegree,PitchDegree",
            f"camera tilt (roll {att[0]:.1f}, pitch {att[1]:.1f}) deg is more than {limits.tilt_max_deg} from nadir",
            source,
        )


def _load_exif(data: bytes, source: str) -> dict[str, Any]:
    try:
        return piexif.load(data)
    except Exception as exc:  # piexif raises bare ValueError/struct.error/InvalidImageDataError
        raise GeotagError("EXIF", f"unreadable EXIF block ({type(exc).__name__}: {exc})", source) from exc


def parse_geotag(
    data: bytes,
    *,
    source: str = "",
    require_position: bool = True,
    limits: GeotagLimits = GeotagLimits(),
) -> GeoTag:
    """Parse a JPEG's geotag from its bytes.

    Parameters
    ----------
    data : bytes
        The whole JPEG file.
    source : str
        Name used in error messages (the file name).
    require_position : bool
        Raise when there is no GPS lat/lon (set ``False`` when CAMERA_FEEDBACK
        may fill it in later).
    limits : GeotagLimits
        Plausibility limits for altitude and tilt.

    Returns
    -------
    GeoTag

    Raises
    ------
    GeotagError
        Not a complete JPEG, unreadable EXIF, no GPS position (when required),
        or values out of range; the message names the field.
    """
    check_jpeg(data, source)
    ex = _load_exif(data, source)
    gps, exif, zeroth = ex.get("GPS") or {}, ex.get("Exif") or {}, ex.get("0th") or {}
    lat: float | None
    lon: float | None
    if require_position or (piexif.GPSIFD.GPSLatitude in gps):
        lat, lon = _latlon(gps, source)
    else:
        lat = lon = None
    xmp = parse_xmp(data)
    fpx, fpy = _opt_rat(exif, piexif.ExifIFD.FocalPlaneXResolution), _opt_rat(exif, piexif.ExifIFD.FocalPlaneYResolution)
    unit = exif.get(piexif.ExifIFD.FocalPlaneResolutionUnit, 2)
    per_mm = {2: 1.0 / 25.4, 3: 0.1, 4: 1.0, 5: 1000.0}.get(int(unit) if isinstance(unit, int) else 2, 1.0 / 25.4)
    f35 = exif.get(piexif.ExifIFD.FocalLengthIn35mmFilm)
    tag = GeoTag(
        lat_deg=lat,
        lon_deg=lon,
        alt_msl_m=xmp.get("AbsoluteAltitude", _gps_alt(gps)),
        alt_rel_m=xmp.get("RelativeAltitude"),
        flight_rpy_deg=_rpy(xmp, "Flight"),
        gimbal_rpy_deg=_rpy(xmp, "Gimbal"),
        time_s=_gps_time(gps) or _exif_time(exif),
        img_idx=_img_idx(zeroth),
        make=_text(zeroth.get(piexif.ImageIFD.Make, b"")),
        model=_text(zeroth.get(piexif.ImageIFD.Model, b"")),
        focal_mm=_opt_rat(exif, piexif.ExifIFD.FocalLength),
        focal35_mm=float(f35) if isinstance(f35, int) and f35 > 0 else None,
        focal_plane_px_per_mm=(fpx * per_mm, fpy * per_mm) if fpx and fpy else None,
        width_px=_opt_int(exif.get(piexif.ExifIFD.PixelXDimension)),
        height_px=_opt_int(exif.get(piexif.ExifIFD.PixelYDimension)),
        has_xmp=bool(xmp),
        track_deg=_gps_angle(gps, piexif.GPSIFD.GPSTrack),
        img_direction_deg=_gps_angle(gps, piexif.GPSIFD.GPSImgDirection),
    )
    _check_limits(tag, limits, source)
    return tag


def _opt_int(v: Any) -> int | None:
    return int(v) if isinstance(v, int) and v > 0 else None
