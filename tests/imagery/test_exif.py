"""Geotag parsing: real DJI files, files written like sitl's camera, and every bad-input case."""

from __future__ import annotations

import csv
import io

import cv2
import numpy as np
import piexif
import pytest

from gcs.imagery.exif import GeotagError, GeotagLimits, parse_geotag, parse_xmp
from tests.conftest import shared_path
from tests.imagery import synth


def _jpeg(*, exif: bytes | None = None, xmp: bytes | None = None) -> bytes:
    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    data = cv2.imencode(".jpg", img)[1].tobytes()
    if xmp is not None:
        data = synth.insert_app1(data, xmp)
    if exif is not None:
        out = io.BytesIO()
        piexif.insert(exif, data, out)
        data = out.getvalue()
    return data


def _good(**kw) -> bytes:
    args = {"lat": 46.8426, "lon": -91.994, "alt_msl": 260.0}
    args.update({k: kw.pop(k) for k in list(kw) if k in args})
    return _jpeg(exif=synth.exif_bytes(args["lat"], args["lon"], args["alt_msl"], img_idx=7),
                 xmp=kw.get("xmp", synth.xmp_packet(args["alt_msl"], 60.0, 1.5, -2.0, 123.0)))


def test_brighton_geotags_match_the_exifread_metadata() -> None:
    folder = shared_path("aerial_brighton_beach")
    with open(folder / "metadata.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 18
    for row in rows:
        tag = parse_geotag((folder / "images" / row["file"]).read_bytes(), source=row["file"])
        assert tag.lat_deg == pytest.approx(float(row["lat"]), abs=1e-7)
        assert tag.lon_deg == pytest.approx(float(row["lon"]), abs=1e-7)
        assert tag.alt_msl_m == pytest.approx(float(row["xmp_AbsoluteAltitude"]), abs=1e-6)
        assert tag.alt_rel_m == pytest.approx(float(row["xmp_RelativeAltitude"]), abs=1e-6)
        assert tag.gimbal_rpy_deg == pytest.approx(
            (float(row["xmp_GimbalRollDegree"]), float(row["xmp_GimbalPitchDegree"]), float(row["xmp_GimbalYawDegree"])))
        assert tag.flight_rpy_deg[2] == pytest.approx(float(row["xmp_FlightYawDegree"]))
        assert tag.model == row["model"] and tag.focal_mm == pytest.approx(float(row["focal_mm"]))
        # the stabilised gimbal at pitch -89.9 is within 0.1 deg of nadir
        roll, pitch, _ = tag.camera_attitude_deg
        assert abs(roll) < 0.2 and abs(pitch) < 0.2


def test_sitl_style_file_roundtrips_every_field() -> None:
    tag = parse_geotag(_good())
    assert tag.lat_deg == pytest.approx(46.8426, abs=1e-8) and tag.lon_deg == pytest.approx(-91.994, abs=1e-8)
    assert tag.alt_msl_m == pytest.approx(260.0) and tag.alt_rel_m == pytest.approx(60.0)
    assert tag.camera_attitude_deg == pytest.approx((1.5, -2.0, 123.0))  # GimbalPitch = pitch - 90
    assert tag.img_idx == 7 and tag.make == "ArduSim" and tag.model == "SimCam 640"
    assert tag.focal_mm == pytest.approx(4.0) and tag.focal_plane_px_per_mm == pytest.approx((125.0, 125.0))
    assert tag.time_s == pytest.approx(1_700_000_000.0)


def test_missing_xmp_still_gives_a_position_but_no_attitude() -> None:
    data = _jpeg(exif=synth.exif_bytes(46.8, -92.0, 250.0))
    tag = parse_geotag(data)
    assert tag.has_position and tag.camera_attitude_deg is None and tag.alt_rel_m is None and not tag.has_xmp


def test_no_gps_is_an_error_naming_the_field() -> None:
    exif = piexif.dump({"0th": {piexif.ImageIFD.Make: b"X"}, "Exif": {}, "GPS": {}})
    with pytest.raises(GeotagError) as ei:
        parse_geotag(_jpeg(exif=exif), source="a.jpg")
    assert ei.value.field.startswith("GPSLatitude") and "a.jpg" in str(ei.value)
    # without requiring a position (CAMERA_FEEDBACK may bring it) it parses
    assert not parse_geotag(_jpeg(exif=exif), require_position=False).has_position


def test_truncated_and_non_jpeg_files_are_errors() -> None:
    data = _good()
    with pytest.raises(GeotagError, match="truncated"):
        parse_geotag(data[: len(data) * 2 // 3], source="t.jpg")
    with pytest.raises(GeotagError, match="not a JPEG"):
        parse_geotag(b"PNG\x00" + data, source="x.jpg")


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"lat": 95.0}, "GPSLatitude"),
        ({"alt_msl": 25000.0}, "GPSAltitude"),
        ({"lat": 0.0, "lon": 0.0}, "GPSLatitude/GPSLongitude"),
        ({"xmp": synth.xmp_packet(260.0, -30.0, 0.0, 0.0, 0.0)}, "RelativeAltitude"),
        ({"xmp": synth.xmp_packet(260.0, 60.0, 70.0, 0.0, 0.0)}, "Gimbal/FlightRollDegree,PitchDegree"),
    ],
)
def test_absurd_values_are_rejected(kw: dict, field: str) -> None:
    with pytest.raises(GeotagError) as ei:
        parse_geotag(_good(**kw), source="bad.jpg")
    assert ei.value.field == field


def test_limits_are_tunable() -> None:
    data = _good(alt_msl=9500.0)
    assert parse_geotag(data, limits=GeotagLimits(alt_msl_max_m=10000.0)).alt_msl_m == pytest.approx(9500.0)


def test_xmp_element_form_is_read() -> None:
    xmp = b'<x:xmpmeta><drone-dji:RelativeAltitude>+12.5</drone-dji:RelativeAltitude></x:xmpmeta>'
    assert parse_xmp(xmp) == {"RelativeAltitude": 12.5}
