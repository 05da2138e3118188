"""EXIF (piexif) and DJI-style XMP geotags for the simulated camera (INTERFACES.md §3).

EXIF carries what real drones write: GPS latitude/longitude (deg/min/sec rationals), altitude
AMSL, GPS time/date, DateTimeOriginal + SubSecTimeOriginal, Make/Model, FocalLength,
FocalPlaneX/YResolution in pixels per mm (unit 4 = mm), PixelX/YDimension and
``ImageDescription = "img_idx=<n>"``. The XMP packet follows the DJI form (see the Phantom 3
files in ``shared/data/aerial_brighton_beach``): ``drone-dji:AbsoluteAltitude="+123.45"``,
``RelativeAltitude``, ``Flight{Roll,Pitch,Yaw}Degree`` (body attitude) and
``Gimbal{Roll,Pitch,Yaw}Degree`` with ``GimbalPitch = pitch − 90`` (camera strapped to the body).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import io
import struct

import piexif

from sitl.camera.model import CameraModel

__all__ = ["XMP_NS", "GeoTag", "build_exif", "build_xmp", "write_geotags"]

XMP_NS = b"http://ns.adobe.com/xap/1.0/\x00"


@dataclasses.dataclass(frozen=True)
class GeoTag:
    """Everything written into one image's EXIF/XMP."""

    img_idx: int
    time_utc: dt.datetime
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    alt_rel_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    camera: CameraModel = CameraModel()


def _rat(x: float, den: int) -> tuple[int, int]:
    return int(round(x * den)), den


def _dms(value_deg: float) -> tuple[tuple[int, int], ...]:
    v = abs(value_deg)
    d = int(v)
    m = int((v - d) * 60)
    s = (v - d - m / 60) * 3600
    sec = _rat(s, 10000)
    if sec[0] >= 60 * 10000:  # rounding carried into the next minute
        m, sec = m + 1, (sec[0] - 60 * 10000, 10000)
    if m >= 60:
        d, m = d + 1, m - 60
    return (d, 1), (m, 1), sec


def build_exif(tag: GeoTag) -> bytes:
    """Return the EXIF APP1 payload (``Exif\\0\\0`` + TIFF) for a geotag."""
    cam = tag.camera
    t = tag.time_utc.astimezone(dt.UTC)
    stamp = t.strftime("%Y:%m:%d %H:%M:%S")
    ppx, ppy = cam.pixels_per_mm
    zeroth = {
        piexif.ImageIFD.Make: cam.make, piexif.ImageIFD.Model: cam.model,
        piexif.ImageIFD.ImageDescription: f"img_idx={int(tag.img_idx)}",
        piexif.ImageIFD.Orientation: 1, piexif.ImageIFD.Software: "ardusim sitl camera",
        piexif.ImageIFD.DateTime: stamp,
        piexif.ImageIFD.XResolution: (72, 1), piexif.ImageIFD.YResolution: (72, 1),
        piexif.ImageIFD.ResolutionUnit: 2,
    }
    exif = {
        piexif.ExifIFD.ExifVersion: b"0230",
        piexif.ExifIFD.DateTimeOriginal: stamp, piexif.ExifIFD.DateTimeDigitized: stamp,
        piexif.ExifIFD.SubSecTimeOriginal: f"{t.microsecond // 1000:03d}",
        piexif.ExifIFD.OffsetTimeOriginal: "+00:00",
        piexif.ExifIFD.FocalLength: _rat(cam.focal_mm, 1000),
        piexif.ExifIFD.FocalLengthIn35mmFilm: cam.focal_35mm,
        piexif.ExifIFD.FocalPlaneXResolution: _rat(ppx, 1000),
        piexif.ExifIFD.FocalPlaneYResolution: _rat(ppy, 1000),
        piexif.ExifIFD.FocalPlaneResolutionUnit: 4,
        piexif.ExifIFD.PixelXDimension: cam.width_px, piexif.ExifIFD.PixelYDimension: cam.height_px,
        piexif.ExifIFD.ColorSpace: 1,
    }
    gps = {
        piexif.GPSIFD.GPSVersionID: (2, 3, 0, 0),
        piexif.GPSIFD.GPSLatitudeRef: "N" if tag.lat_deg >= 0 else "S",
        piexif.GPSIFD.GPSLatitude: _dms(tag.lat_deg),
        piexif.GPSIFD.GPSLongitudeRef: "E" if tag.lon_deg >= 0 else "W",
        piexif.GPSIFD.GPSLongitude: _dms(tag.lon_deg),
        piexif.GPSIFD.GPSAltitudeRef: 0 if tag.alt_msl_m >= 0 else 1,
        piexif.GPSIFD.GPSAltitude: _rat(abs(tag.alt_msl_m), 1000),
        piexif.GPSIFD.GPSTimeStamp: ((t.hour, 1), (t.minute, 1), _rat(t.second + t.microsecond / 1e6, 1000)),
        piexif.GPSIFD.GPSDateStamp: t.strftime("%Y:%m:%d"),
        piexif.GPSIFD.GPSMapDatum: "WGS-84",
    }
    return piexif.dump({"0th": zeroth, "Exif": exif, "GPS": gps, "1st": {}, "thumbnail": None})


def build_xmp(tag: GeoTag) -> bytes:
    """Return a DJI-style XMP packet (UTF-8, without the APP1 header)."""
    cam = tag.camera
    day = tag.time_utc.astimezone(dt.UTC).strftime("%Y-%m-%d")

    def f(v: float) -> str:
        return f"{v:+.2f}"

    attrs = [
        ("xmp:ModifyDate", day), ("xmp:CreateDate", day), ("tiff:Make", cam.make),
        ("tiff:Model", cam.model), ("dc:format", "image/jpeg"),
        ("drone-dji:AbsoluteAltitude", f(tag.alt_msl_m)), ("drone-dji:RelativeAltitude", f(tag.alt_rel_m)),
        ("drone-dji:GimbalRollDegree", f(tag.roll_deg)), ("drone-dji:GimbalYawDegree", f(tag.yaw_deg)),
        ("drone-dji:GimbalPitchDegree", f(tag.pitch_deg - 90.0)),
        ("drone-dji:FlightRollDegree", f(tag.roll_deg)), ("drone-dji:FlightYawDegree", f(tag.yaw_deg)),
        ("drone-dji:FlightPitchDegree", f(tag.pitch_deg)),
    ]
    body = "\n".join(f'   {k}="{v}"' for k, v in attrs)
    text = (
        '<?xpacket begin="\ufeff" id="W5M0MpCehiHzreSzNTczkc9d"?>\n'
        '<x:xmpmeta xmlns:x="adobe:ns:meta/">\n'
        ' <rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">\n'
        '  <rdf:Description rdf:about="DJI Meta Data"\n'
        '    xmlns:tiff="http://ns.adobe.com/tiff/1.0/"\n'
        '    xmlns:exif="http://ns.adobe.com/exif/1.0/"\n'
        '    xmlns:xmp="http://ns.adobe.com/xap/1.0/"\n'
        '    xmlns:dc="http://purl.org/dc/elements/1.1/"\n'
        '    xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/"\n'
        f"{body}>\n"
        "  </rdf:Description>\n"
        " </rdf:RDF>\n"
        "</x:xmpmeta>\n"
        '<?xpacket end="w"?>'
    )
    return text.encode("utf-8")


def _segments_end(jpeg: bytes) -> int:
    """Offset just after SOI and the leading APP0/APP1 segments."""
    if jpeg[:2] != b"\xff\xd8":
        raise ValueError("not a JPEG (no SOI marker)")
    pos = 2
    while pos + 4 <= len(jpeg) and jpeg[pos] == 0xFF and jpeg[pos + 1] in (0xE0, 0xE1):
        (n,) = struct.unpack(">H", jpeg[pos + 2:pos + 4])
        pos += 2 + n
    return pos


def write_geotags(jpeg: bytes, tag: GeoTag) -> bytes:
    """Return ``jpeg`` with the EXIF APP1 and the XMP APP1 segments of ``tag`` inserted."""
    out = io.BytesIO()
    piexif.insert(build_exif(tag), jpeg, out)
    data = out.getvalue()
    xmp = XMP_NS + build_xmp(tag)
    if len(xmp) + 2 > 0xFFFF:
        raise ValueError("XMP packet too large for one APP1 segment")
    seg = b"\xff\xe1" + struct.pack(">H", len(xmp) + 2) + xmp
    pos = _segments_end(data)
    return data[:pos] + seg + data[pos:]


