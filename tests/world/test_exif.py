"""EXIF written by piexif, read back with exifread; DJI-style XMP parsed back like the real DJI files."""

from __future__ import annotations

import datetime as dt
import json
import math
import struct
import xml.etree.ElementTree as ET

import exifread
import pytest
from PIL import Image
from pyproj import Geod

from sitl.camera import CaptureEvent, TriggeredCamera, load_route, render_sequence
from sitl.tools import main
from tests.conftest import shared_path

DJI = "{http://www.dji.com/drone-dji/1.0/}"
RDF = "{http://www.w3.org/1999/02/22-rdf-syntax-ns#}"
T0 = dt.datetime(2026, 3, 4, 5, 6, 7, 890000, tzinfo=dt.UTC)


def _deg(tag, ref):
    d, m, s = (float(v.num) / float(v.den) for v in tag.values)
    v = d + m / 60 + s / 3600
    return -v if str(ref) in ("S", "W") else v


def _xmp(path):
    """The XMP packet of a JPEG, found by walking its APPn segments."""
    data = path.read_bytes()
    pos = 2
    while data[pos] == 0xFF and 0xE0 <= data[pos + 1] <= 0xEF:
        (n,) = struct.unpack(">H", data[pos + 2:pos + 4])
        body = data[pos + 4:pos + 2 + n]
        if data[pos + 1] == 0xE1 and body.startswith(b"http://ns.adobe.com/xap/1.0/\x00"):
            root = ET.fromstring(body[29:].decode("utf-8"))
            desc = root.find(f"{RDF}RDF/{RDF}Description")
            return {k[len(DJI):]: v for k, v in desc.attrib.items() if k.startswith(DJI)}
        pos += 2 + n
    raise AssertionError(f"no XMP in {path}")


def _capture(world, tmp_path, lat, lon, **kw):
    ev = dict(img_idx=42, time_usec=int(T0.timestamp() * 1e6), lat_deg=lat, lon_deg=lon,
              alt_msl_m=634.5, alt_rel_m=50.5, roll_deg=2.25, pitch_deg=-3.5, yaw_deg=271.0)
    ev.update(kw)
    return TriggeredCamera(world, tmp_path / "images", seed=0).capture(CaptureEvent(**ev))


def test_exif_reads_back_with_exifread(small_world, tmp_path):
    lat, lon = small_world.meta["origin_lat_deg"] + 0.00012345, small_world.meta["origin_lon_deg"] - 0.0003
    path = _capture(small_world, tmp_path, lat, lon)
    assert path.name == "IMG_00042.jpg"
    with path.open("rb") as f:
        t = exifread.process_file(f, details=False)
    assert _deg(t["GPS GPSLatitude"], t["GPS GPSLatitudeRef"]) == pytest.approx(lat, abs=2e-8)
    assert _deg(t["GPS GPSLongitude"], t["GPS GPSLongitudeRef"]) == pytest.approx(lon, abs=2e-8)
    assert str(t["GPS GPSLatitudeRef"]) == "S" and str(t["GPS GPSLongitudeRef"]) == "E"
    alt = t["GPS GPSAltitude"].values[0]
    assert float(alt.num) / float(alt.den) == pytest.approx(634.5) and t["GPS GPSAltitudeRef"].values[0] == 0
    fl = t["EXIF FocalLength"].values[0]
    assert float(fl.num) / float(fl.den) == pytest.approx(4.5)
    fx = t["EXIF FocalPlaneXResolution"].values[0]
    fy = t["EXIF FocalPlaneYResolution"].values[0]
    assert float(fx.num) / float(fx.den) == pytest.approx(640 / 6.17, abs=1e-3)  # pixels per mm
    assert float(fy.num) / float(fy.den) == pytest.approx(480 / 4.6275, abs=1e-3)
    assert t["EXIF FocalPlaneResolutionUnit"].values[0] == 4
    assert (t["EXIF ExifImageWidth"].values[0], t["EXIF ExifImageLength"].values[0]) == (640, 480)
    assert str(t["EXIF DateTimeOriginal"]) == "2026:03:04 05:06:07" and str(t["EXIF SubSecTimeOriginal"]) == "890"
    assert str(t["GPS GPSDate"]) == "2026:03:04"
    assert [float(v.num) / float(v.den) for v in t["GPS GPSTimeStamp"].values] == [5, 6, pytest.approx(7.89)]
    assert (str(t["Image Make"]), str(t["Image Model"])) == ("ArduSim", "SimCam 640")
    assert str(t["Image ImageDescription"]) == "img_idx=42"
    with Image.open(path) as im:  # a valid JPEG for another decoder too
        assert im.size == (640, 480) and im.format == "JPEG"


def test_western_hemisphere_and_below_sea_level(small_world, tmp_path):
    path = _capture(small_world, tmp_path, 46.8426, -91.994, alt_msl_m=-12.25)
    with path.open("rb") as f:
        t = exifread.process_file(f, details=False)
    assert _deg(t["GPS GPSLongitude"], t["GPS GPSLongitudeRef"]) == pytest.approx(-91.994, abs=2e-8)
    assert str(t["GPS GPSLatitudeRef"]) == "N" and t["GPS GPSAltitudeRef"].values[0] == 1
    assert _xmp(path)["AbsoluteAltitude"] == "-12.25"


def test_xmp_has_dji_fields_in_dji_format(small_world, tmp_path):
    path = _capture(small_world, tmp_path, small_world.meta["origin_lat_deg"], small_world.meta["origin_lon_deg"])
    x = _xmp(path)
    assert x == {
        "AbsoluteAltitude": "+634.50", "RelativeAltitude": "+50.50",
        "GimbalRollDegree": "+2.25", "GimbalYawDegree": "+271.00", "GimbalPitchDegree": "-93.50",
        "FlightRollDegree": "+2.25", "FlightYawDegree": "+271.00", "FlightPitchDegree": "-3.50",
    }


def test_xmp_parser_reads_the_real_dji_files_the_same_way():
    """The same parser works on a real DJI Phantom 3 file: our packet has the same shape."""
    x = _xmp(shared_path("aerial_brighton_beach", "images", "DJI_0018.JPG"))
    assert x["GimbalPitchDegree"] == "-89.90" and x["RelativeAltitude"] == "+39.80"
    assert set(x) >= {"AbsoluteAltitude", "RelativeAltitude", "FlightRollDegree", "FlightPitchDegree",
                      "FlightYawDegree", "GimbalRollDegree", "GimbalPitchDegree", "GimbalYawDegree"}


def _write_route(path, pts):
    lines = ["QGC WPL 110", "0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584.0\t1",
             "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t50\t1"]
    for k, (lat, lon) in enumerate(pts, start=2):
        lines.append(f"{k}\t0\t3\t16\t0\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t50\t1")
    path.write_text("\n".join(lines) + "\n")


def test_render_cli_samples_the_route_with_yaw_along_track(small_world_dir, tmp_path, capsys):
    route = tmp_path / "r.waypoints"
    pts = [(-35.36300, 149.16420), (-35.36300, 149.16620), (-35.36350, 149.16620)]
    _write_route(route, pts)
    out = tmp_path / "seq"
    assert main(["render", "--world", str(small_world_dir), "--route", str(route), "--out", str(out),
                 "--spacing-m", "20", "--altitude-m", "55", "--seed", "4"]) == 0
    assert json.loads(capsys.readouterr().out)["images"] > 0
    geod = Geod(ellps="WGS84")
    legs = [geod.inv(a[1], a[0], b[1], b[0]) for a, b in zip(pts[:-1], pts[1:])]
    total = sum(leg[2] for leg in legs)
    images = sorted((out / "images").glob("IMG_*.jpg"))
    assert len(images) == math.floor(total / 20.0) + 1
    assert [p.name for p in images] == [f"IMG_{i:05d}.jpg" for i in range(1, len(images) + 1)]
    first = json.loads((out / "truth" / "IMG_00001.json").read_text())
    last = json.loads((out / "truth" / images[-1].with_suffix(".json").name).read_text())
    assert abs((first["yaw_deg"] - legs[0][0] + 180) % 360 - 180) < 8  # 2 deg noise, 4 sigma
    assert abs((last["yaw_deg"] - legs[1][0] + 180) % 360 - 180) < 8
    assert first["alt_agl_m"] == 55.0 and first["alt_msl_m"] == pytest.approx(584.0 + 55.0)
    assert geod.inv(pts[0][1], pts[0][0], first["lon_deg"], first["lat_deg"])[2] < 0.01


def test_gps_noise_moves_only_the_exif_position(small_world_dir, tmp_path):
    pts = [(-35.36300, 149.16420), (-35.36300, 149.16620)]
    paths = render_sequence(small_world_dir, pts, tmp_path / "s", spacing_m=15.0, gps_noise_m=3.0, seed=9)
    geod = Geod(ellps="WGS84")
    errs = []
    for p in paths:
        truth = json.loads((tmp_path / "s" / "truth" / p.with_suffix(".json").name).read_text())
        with p.open("rb") as f:
            t = exifread.process_file(f, details=False)
        lat = _deg(t["GPS GPSLatitude"], t["GPS GPSLatitudeRef"])
        lon = _deg(t["GPS GPSLongitude"], t["GPS GPSLongitudeRef"])
        assert (lat, lon) == pytest.approx((truth["exif_lat_deg"], truth["exif_lon_deg"]), abs=2e-8)
        assert abs(truth["lat_deg"] - pts[0][0]) < 1e-6  # truth stays on the flown line
        errs.append(geod.inv(truth["lon_deg"], truth["lat_deg"], lon, lat)[2])
    rms = math.sqrt(sum(e * e for e in errs) / len(errs))
    assert 2.0 < rms < 7.0  # radial error of a 2-D Gaussian with sigma 3 m per axis: RMS 4.2 m


def test_route_files_with_errors_name_file_and_line(tmp_path):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("hello\n")
    with pytest.raises(ValueError, match="bad.waypoints: line 1"):
        load_route(bad)
    bad.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n1\t0\t3\t16\t0\t0\n")
    with pytest.raises(ValueError, match="line 3"):
        load_route(bad)
    gj = tmp_path / "r.geojson"
    gj.write_text(json.dumps({"type": "Feature", "geometry": {"type": "LineString",
                                                              "coordinates": [[149.1, -35.3], [149.2, -35.4]]}}))
    assert load_route(gj) == [(-35.3, 149.1), (-35.4, 149.2)]
